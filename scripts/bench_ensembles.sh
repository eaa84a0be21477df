#!/usr/bin/env bash
# Update steps/s of the SAC-N family at N = 2, 5, 10, 20 beside TD3+BC, PIC-TD3, IQL and CQL, on
# `peerrl bench`'s synthetic 1M-transition dataset (obs 17, act 6, batch 256), for the table in
# docs/benchmarks.md. One bench invocation per N, run one after another; JSON and markdown land
# in runs/bench/. STEPS and WARMUP override the timed and warm-up steps per algorithm.
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${BIN:-./target/release/peerrl}"
steps="${STEPS:-100}"
warmup="${WARMUP:-10}"
mkdir -p runs/bench
$bin bench --steps "$steps" --warmup "$warmup" --algo td3-bc --algo pic-td3 --algo iql --algo cql \
  --json runs/bench/single.json | tee runs/bench/single.md
for n in 2 5 10 20; do
  $bin bench --steps "$steps" --warmup "$warmup" --algo sac-n --algo edac --algo epic \
    --set sac_n.num_critics="$n" --json "runs/bench/ensemble-n$n.json" | tee "runs/bench/ensemble-n$n.md"
done
