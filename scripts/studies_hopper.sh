#!/usr/bin/env bash
# The parameter studies of docs/results.md at the horizon a 2-core machine affords: the shipped
# plans of presets/studies/ cut to 20 000 steps (K, δ and peer metric with PIC-TD3 on our
# hopper-medium, 3 seeds), the Coupling-Effect grid (EPIC on our hopper-medium-expert, one
# seed, N ∈ {2, 5} × δ ∈ {0, 1, 3}, 10 000 steps, a checkpoint every 2 500) and the N study
# (EPIC on our hopper-medium, N ∈ {1, 2, 5} × δ ∈ {0, 1}, 3 seeds, 10 000 steps). Finished runs
# are skipped and stopped ones resumed, so rerunning the script continues where it stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${BIN:-./target/release/peerrl}"
parallel="${PARALLEL:-2}"
short=(--set steps=20000 --set checkpoint_every=5000 --set eval_every=5000 --parallel "$parallel")

"$bin" sweep presets/studies/k.toml --plan 'algos=["pic-td3"]' "${short[@]}" \
  --out runs/sweeps/k-pic-td3-20k
"$bin" sweep presets/studies/delta.toml "${short[@]}" --out runs/sweeps/delta-pic-td3-20k
"$bin" sweep presets/studies/peer-metric.toml --plan 'algos=["pic-td3"]' "${short[@]}" \
  --out runs/sweeps/peer-metric-pic-td3-20k
"$bin" sweep presets/studies/coupling.toml --plan 'seeds=[0]' \
  --plan 'grid={ "sac_n.num_critics" = [2, 5], "pic.delta" = [0.0, 1.0, 3.0] }' \
  --set steps=10000 --set checkpoint_every=2500 --set eval_every=2500 --parallel "$parallel" \
  --out runs/sweeps/coupling-epic-10k
"$bin" sweep presets/studies/n.toml \
  --plan 'grid={ "sac_n.num_critics" = [1, 2, 5], "pic.delta" = [0.0, 1.0] }' \
  --set steps=10000 --set checkpoint_every=2500 --set eval_every=2500 --parallel "$parallel" \
  --out runs/sweeps/n-epic-10k
