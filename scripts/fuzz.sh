#!/usr/bin/env bash
# Fuzzes peerrl's HDF5 dataset loaders and its preset parser with cargo-fuzz (nightly Rust).
#   bash scripts/fuzz.sh [SECONDS_PER_TARGET]      (default 600)
# The seed corpora come from the test files: the HDF5 files the reader tests write with h5py
# (scripts/make_h5_fixtures.py, valid and malformed) and the shipped presets. Inputs that crash
# land in fuzz/artifacts/TARGET/; copy each into fuzz/regressions/TARGET/ once fixed, where
# `make test` replays it (tests/cli.rs). cargo-fuzz is installed on first use.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"
command -v cargo-fuzz > /dev/null || cargo +nightly install cargo-fuzz --version 0.13.2 --locked

corpus=fuzz/corpus
mkdir -p "$corpus/hdf5_dataset" "$corpus/preset"
fixtures=$(mktemp -d)
.venv/bin/python scripts/make_h5_fixtures.py write "$fixtures"
find "$fixtures" -name '*.hdf5' -exec cp {} "$corpus/hdf5_dataset/" \;
rm -rf "$fixtures"
find presets -name '*.toml' | while read -r preset; do
  cp "$preset" "$corpus/preset/$(echo "$preset" | tr / _)"
done
cp fuzz/regressions/hdf5_dataset/* "$corpus/hdf5_dataset/" 2> /dev/null || true
cp fuzz/regressions/preset/* "$corpus/preset/" 2> /dev/null || true

# A fallible allocation (Vec::try_reserve) of a size read from a corrupt header must fail the way
# it does outside the sanitizer, returning an error, instead of aborting the run; and a large
# reservation that is never touched is not an out-of-memory (libFuzzer's malloc limit would say
# it is): what counts is resident memory, -rss_limit_mb.
export ASAN_OPTIONS=allocator_may_return_null=1
for target in hdf5_dataset preset; do
  echo "fuzzing $target for $seconds s"
  # Fork mode keeps fuzzing past a crash, timeout or out-of-memory for the whole time, leaving
  # each input that caused one in fuzz/artifacts/TARGET/.
  (cd fuzz && cargo +nightly fuzz run --release "$target" "corpus/$target" -- \
    -fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 \
    -max_total_time="$seconds" -rss_limit_mb=4096 -malloc_limit_mb=1048576 -timeout=30 2>&1 | tail -n 15) || true
  echo "artifacts of $target: $(ls "fuzz/artifacts/$target" 2> /dev/null | wc -l)"
done
