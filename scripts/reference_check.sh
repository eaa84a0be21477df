#!/usr/bin/env bash
# The fidelity runs of docs/results.md on the hopper-medium made here, what is left first: EDAC at
# EPIC's N for its temperature (1 seed) and, when BEFORE_BIN names a binary built from the
# commit before the temperature fix (46a52a5~1), EPIC with the old temperature (N = 10, 3 seeds,
# 20k steps), for the before/after table; the δ ∈ {0, 1} × N ∈ {1, 2, 5} corner of the N study
# (3 seeds, 10k steps), after and before; EPIC after the fix beside its PyTorch reference, seed
# by seed; then, for their records, the runs that finished before records were kept: EPIC with
# random_double_q, and PIC-TD3 against its PyTorch reference (3 seeds, 50k steps).
# Finished runs are skipped; a stopped run, peerrl's or a reference's, goes on from its last
# checkpoint. A finished run's record (scripts/records.sh: a peerrl run's settings and logs, a
# reference's CSV) is kept in results/, which is committed, so a new machine skips what finished
# on another.
#   bash scripts/reference_check.sh
#   BEFORE_BIN=../peerrl-before/target/release/peerrl bash scripts/reference_check.sh
#   bash scripts/reference_check.sh epic-references   # the EPIC references first, two at once
set -euo pipefail
cd "$(dirname "$0")/.."
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"
bin="${BIN:-./target/release/peerrl}"
python="${PYTHON:-.venv/bin/python}"
data=runs/datasets/hopper-medium.hdf5
out=runs/check
[ -f "$data" ] || {
  echo "reference_check: $data is missing; scripts/table1.sh makes it (from policies/hopper-medium)" >&2
  exit 1
}
mkdir -p "$out"
source scripts/records.sh

# peerrl_run RUN_DIR BIN ARGS...: train into RUN_DIR unless it is done; resume it if stopped.
peerrl_run() {
  local dir="$1" runner="$2"
  shift 2
  has_record "$dir" && return
  restore "$dir"
  if [ -f "$dir/summary.json" ]; then
    keep_record "$dir"
    return
  fi
  if [ -d "$dir/checkpoints" ]; then
    "$runner" train --resume "$dir" --quiet >> "$dir.log" 2>&1
  else
    "$runner" train "$@" --checkpoint-every 5000 --out "$dir" --quiet > "$dir.log" 2>&1
  fi
  keep_record "$dir"
}

# reference_run CSV SCRIPT ARGS...: run a PyTorch reference unless its CSV exists, going on from
# its checkpoint (CSV.ckpt) if it was stopped.
reference_run() {
  local csv="$1" script="$2" record
  shift 2
  record="$(record_of "$csv")"
  [ -f "$record" ] && return
  if [ ! -f "$csv" ]; then
    "$python" "bench/reference/$script" "$data" "$@" --csv "$csv.partial" \
      --checkpoint "$csv.ckpt" --checkpoint-every 500 >> "${csv%.csv}.log" 2>&1
    mv "$csv.partial" "$csv"
    rm -f "$csv.ckpt"
  fi
  mkdir -p "$(dirname "$record")"
  cp "$csv" "$record.partial"
  mv "$record.partial" "$record"
}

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

# n_corner BIN SWEEP_DIR: N ∈ {1, 2, 5} × δ ∈ {0, 1}, 3 seeds, 10k steps (the sweep resumes itself,
# and goes on from what scripts/carry.sh carried). Once the sweep has finished, its manifest, which
# `peerrl report` reads, and its 18 runs' records are kept (carry_sweep, which finds nothing
# unfinished to carry then).
n_corner() {
  local kept
  kept="$({ find "$(record_of "$2")" -name summary.json 2>/dev/null || true; } | wc -l)"
  [ "$kept" -ge 18 ] && return
  restore_sweep "$2"
  "$1" sweep presets/studies/n.toml \
    --plan 'grid={ "sac_n.num_critics" = [1, 2, 5], "pic.delta" = [0.0, 1.0] }' \
    --set steps=10000 --set checkpoint_every=2500 --set eval_every=2500 --parallel 1 --out "$2"
  carry_sweep "$2"
}

# `reference_check.sh epic-references`: the three EPIC references alone, two at once, then the
# third beside EPIC in peerrl on two lanes (seeds 0 and 1 on one, seed 2 on the other), so the
# third reference and peerrl's three runs end at about the same time. A reference keeps its
# checkpoint in runs/ only, and at EPIC's N it finishes within a session (about three hours) only
# with a core to itself (docs/results.md): so the peerrl lanes run at nice 10 beside it, and this
# is what a session starts with when both cores are free for it.
if [ "${1:-}" = epic-references ]; then
  epic_reference 0 &
  first=$!
  epic_reference 1 &
  second=$!
  wait "$first"
  wait "$second"
  epic_reference 2 &
  third=$!
  (
    renice -n 10 -p "$BASHPID" > /dev/null || true
    epic 2 &
    seed_2=$!
    epic 0
    epic 1
    wait "$seed_2"
  )
  wait "$third"
  exit 0
fi

# What is left, in order of priority: EDAC at EPIC's N and η (EPIC without PIC), for its
# temperature beside EPIC's before and after the fix; EPIC before the fix; the N corner.
peerrl_run "$out/edac-s0" "$bin" --preset presets/epic/hopper-medium-v2.toml --algo edac \
  --dataset "$data" --seed 0 --steps 20000
for s in 0 1 2; do epic_before "$s"; done
n_corner "$bin" runs/sweeps/n-epic-10k-after
[ -z "${BEFORE_BIN:-}" ] || n_corner "$BEFORE_BIN" runs/sweeps/n-epic-10k-before

# EPIC after the fix and its PyTorch reference. The three EPIC runs finished on a machine whose
# runs/ was lost before records were kept (their scores are in docs/results.md); they run again
# for the comparison figure, beside the references.
for s in 0 1 2; do
  epic "$s"
  epic_reference "$s"
done

# EPIC with random_double_q (Fig. 15: two critics drawn from the N score the candidates), the
# faster a* rule, beside the default's runs above.
for s in 0 1 2; do
  peerrl_run "$out/epic-rdq-s$s" "$bin" --preset presets/epic/hopper-medium-v2.toml \
    --dataset "$data" --seed "$s" --steps 20000 --set pic.aggregation=random_double_q
done

# The PIC-TD3 comparison, finished on that machine too (docs/results.md): again, for its records.
for s in 0 1 2; do
  peerrl_run "$out/pic-td3-s$s" "$bin" --preset presets/table4.toml --algo pic-td3 \
    --dataset "$data" --seed "$s" --steps 50000
  reference_run "$out/ref-pic-td3-s$s.csv" pic_td3_train.py --steps 50000 --seed "$s"
done
