# peerrl: `make demo` sets up and trains the embedded default; `make test` runs the whole suite.
.PHONY: demo test setup lint bench results

CARGO ?= cargo

setup:
	bash scripts/setup.sh

demo: setup
	./target/release/peerrl train

test: setup
	$(CARGO) test --release --locked --workspace

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --workspace --all-targets -- -D warnings

bench: setup
	./target/release/peerrl bench --json docs/bench.json

results: setup
	bash scripts/toy_results.sh
