#!/usr/bin/env bash
# The fidelity runs of docs/results.md on the hopper-medium made here, in order of priority:
# PIC-TD3 against its PyTorch reference (3 seeds, 50k steps); EPIC after the temperature fix
# (N = 10, 3 seeds, 20k steps), EDAC at EPIC's N for its temperature (1 seed) and, when
# BEFORE_BIN names a binary built from the commit before the fix (46a52a5~1), EPIC with the old
# temperature, for the before/after table; EPIC's PyTorch reference, interleaved; the
# δ ∈ {0, 1} × N ∈ {1, 2, 5} corner of the N study (3 seeds, 10k steps), after and before; and
# EPIC with random_double_q. Finished runs are skipped; a stopped run, peerrl's or a
# reference's, goes on from its last checkpoint.
#   bash scripts/reference_check.sh
#   BEFORE_BIN=../peerrl-before/target/release/peerrl bash scripts/reference_check.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"
bin="${BIN:-./target/release/peerrl}"
python="${PYTHON:-.venv/bin/python}"
data=runs/datasets/hopper-medium.hdf5
out=runs/check
mkdir -p "$out"

# peerrl_run RUN_DIR BIN ARGS...: train into RUN_DIR unless it is done; resume it if stopped.
peerrl_run() {
  local dir="$1" runner="$2"
  shift 2
  [ -f "$dir/summary.json" ] && return
  if [ -d "$dir/checkpoints" ]; then
    "$runner" train --resume "$dir" --quiet >> "$dir.log" 2>&1
  else
    "$runner" train "$@" --checkpoint-every 5000 --out "$dir" --quiet > "$dir.log" 2>&1
  fi
}

# reference_run CSV SCRIPT ARGS...: run a PyTorch reference unless its CSV exists, going on from
# its checkpoint (CSV.ckpt) if it was stopped.
reference_run() {
  local csv="$1" script="$2"
  shift 2
  [ -f "$csv" ] && return
  "$python" "bench/reference/$script" "$data" "$@" --csv "$csv.partial" \
    --checkpoint "$csv.ckpt" --checkpoint-every 500 >> "${csv%.csv}.log" 2>&1
  mv "$csv.partial" "$csv"
  rm -f "$csv.ckpt"
}

for s in 0 1 2; do
  peerrl_run "$out/pic-td3-s$s" "$bin" --preset presets/table4.toml --algo pic-td3 \
    --dataset "$data" --seed "$s" --steps 50000
  reference_run "$out/ref-pic-td3-s$s.csv" pic_td3_train.py --steps 50000 --seed "$s"
done
epic() {
  peerrl_run "$out/epic-s$1" "$bin" --preset presets/epic/hopper-medium-v2.toml \
    --dataset "$data" --seed "$1" --steps 20000
}
epic_before() {
  [ -n "${BEFORE_BIN:-}" ] || return 0
  peerrl_run "$out/epic-before-s$1" "$BEFORE_BIN" --preset presets/epic/hopper-medium-v2.toml \
    --dataset "$data" --seed "$1" --steps 20000
}
epic_reference() {
  reference_run "$out/ref-epic-s$1.csv" epic_train.py --steps 20000 --seed "$1" --num-critics 10
}

epic 1
epic 2
epic_reference 0
# EDAC at EPIC's N and η (EPIC without PIC), for its temperature beside EPIC's before and after
# the fix.
peerrl_run "$out/edac-s0" "$bin" --preset presets/epic/hopper-medium-v2.toml --algo edac \
  --dataset "$data" --seed 0 --steps 20000
for s in 0 1 2; do epic_before "$s"; done
epic_reference 1
epic_reference 2

# n_corner BIN SWEEP_DIR: N ∈ {1, 2, 5} × δ ∈ {0, 1}, 3 seeds, 10k steps (the sweep resumes itself).
n_corner() {
  "$1" sweep presets/studies/n.toml \
    --plan 'grid={ "sac_n.num_critics" = [1, 2, 5], "pic.delta" = [0.0, 1.0] }' \
    --set steps=10000 --set checkpoint_every=2500 --set eval_every=2500 --parallel 1 --out "$2"
}
n_corner "$bin" runs/sweeps/n-epic-10k-after
[ -z "${BEFORE_BIN:-}" ] || n_corner "$BEFORE_BIN" runs/sweeps/n-epic-10k-before

# EPIC with random_double_q (Fig. 15: two critics drawn from the N score the candidates), the
# faster a* rule, beside the default's runs above.
for s in 0 1 2; do
  peerrl_run "$out/epic-rdq-s$s" "$bin" --preset presets/epic/hopper-medium-v2.toml \
    --dataset "$data" --seed "$s" --steps 20000 --set pic.aggregation=random_double_q
done
