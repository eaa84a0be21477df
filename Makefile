# peerrl: `make demo` sets up and trains the embedded default; `make test` runs the whole suite.
# MuJoCo support is on by default; `make test FEATURES=` builds and tests without it.
.PHONY: demo test setup lint bench results env-speed

CARGO ?= cargo
FEATURES ?= --features mujoco

setup:
	bash scripts/setup.sh

demo: setup
	./target/release/peerrl train

test: setup
	$(CARGO) test --release --locked --workspace $(FEATURES)

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --workspace --all-targets $(FEATURES) -- -D warnings

bench: setup
	./target/release/peerrl bench --json docs/bench.json

env-speed: setup
	$(CARGO) run --release --locked -p peerrl $(FEATURES) --example env_speed

results: setup
	bash scripts/toy_results.sh
