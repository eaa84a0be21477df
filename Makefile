# peerrl: `make demo` sets up and trains the embedded default; `make test` runs the whole suite.
# MuJoCo support is on by default; `make test FEATURES=` builds and tests without it.
# `make python` builds the `peerrl` Python module and installs it into .venv (docs/python.md).
.PHONY: demo test test-slurm setup python lint bench bench-reference results env-speed

CARGO ?= cargo
FEATURES ?= --features mujoco

setup:
	bash scripts/setup.sh

# The set-up, then the `peerrl` Python module (crates/peerrl-py) as a wheel installed into .venv.
python:
	bash scripts/setup.sh python

demo: setup
	./target/release/peerrl train

test: python
	$(CARGO) test --release --locked --workspace $(FEATURES)
	.venv/bin/python -m pytest -q python/tests
	bash scripts/records_test.sh
	bash scripts/slurm_sweep_test.sh

# A sweep through sbatch on a single-node Slurm cluster started on localhost (root or sudo).
test-slurm:
	$(CARGO) build --release --locked $(FEATURES)
	bash scripts/slurm_sweep_test.sh

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --workspace --all-targets $(FEATURES) -- -D warnings

# PyTorch for bench/reference/ (large; no test needs it).
bench-reference:
	bash scripts/setup.sh bench-reference

# peerrl against the PyTorch reference, alternating, ratios into docs/benchmarks.md.
bench: bench-reference
	.venv/bin/python scripts/bench_compare.py

env-speed: setup
	$(CARGO) run --release --locked -p peerrl $(FEATURES) --example env_speed

results: setup
	bash scripts/toy_results.sh
