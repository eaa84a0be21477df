#!/usr/bin/env bash
# The AntMaze and Adroit rows of docs/results.md from nothing, resumably: train the pen policy
# and the AntGoal controller online (or resume them), collect pen-expert-v1 and
# antmaze-umaze-v2 once they are trained, then TD3+BC, IQL, PIC-TD3 and EPIC on both
# (scripts/d4rl_compare.sh, 3 seeds). Every stage skips what is already done, so rerunning the
# script after an interruption continues where it stopped. BIN names the peerrl binary; STEPS
# the offline steps per run (default 50000); PEN_STEPS and ANTGOAL_STEPS the online steps;
# TRANSITIONS the size of each dataset (default 1000000).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${BIN:-./target/release/peerrl}"
steps="${STEPS:-50000}"
transitions="${TRANSITIONS:-1000000}"

# Trains (or resumes) an online SAC run into $2 on environment $1 for $3 steps.
online() {
  local env="$1" out="$2" total="$3"
  if [ -f "$out/summary.json" ]; then
    return
  fi
  if [ -d "$out/resume" ]; then
    "$bin" online --resume "$out" --quiet
  else
    "$bin" online --env "$env" --algo sac --steps "$total" --seed 0 \
      --set save_replay=none --set eval_every=10000 --set resume_every=20000 \
      --out "$out" --quiet
  fi
}

online AdroitHandPen-v1 runs/sac-pen/s0 "${PEN_STEPS:-400000}"
online AntGoal runs/sac-antgoal/s0 "${ANTGOAL_STEPS:-1000000}"

mkdir -p runs/datasets
[ -f runs/datasets/pen-expert-v1.hdf5 ] ||
  "$bin" datasets collect --env AdroitHandPen-v1 --kind expert --policy runs/sac-pen/s0 \
    --transitions "$transitions" --out runs/datasets/pen-expert-v1.hdf5
[ -f runs/datasets/antmaze-umaze-v2.hdf5 ] ||
  "$bin" datasets collect --env antmaze-umaze --kind goal --policy runs/sac-antgoal/s0 \
    --transitions "$transitions" --out runs/datasets/antmaze-umaze-v2.hdf5

algos="td3-bc iql pic-td3 epic"
BIN="$bin" DATASET=runs/datasets/pen-expert-v1.hdf5 TASK=pen-expert-v1 ALGOS="$algos" \
  STEPS="$steps" bash scripts/d4rl_compare.sh
BIN="$bin" DATASET=runs/datasets/antmaze-umaze-v2.hdf5 TASK=antmaze-umaze \
  SET="--set reward_shift=-1" ALGOS="$algos" STEPS="$steps" bash scripts/d4rl_compare.sh
