#!/usr/bin/env bash
# The AntMaze and Adroit rows of docs/results.md from nothing, resumably, as two chains that run
# side by side (one core each): pen — train the pen policy online, collect pen-expert-v1, then
# TD3+BC, IQL, PIC-TD3 and EPIC on it; AntMaze — train the AntGoal controller online, collect
# antmaze-umaze-v2, search its peers once, then TD3+BC, IQL, BC, PIC-TD3 and EPIC on it and the
# four algorithms on its first 100 000 transitions (scripts/d4rl_compare.sh, 3 seeds). Every stage
# skips what is already done and resumes what was interrupted, so rerunning the script continues
# where it stopped. BIN names the peerrl binary; STEPS the offline steps per run (default 20000,
# the horizon of the hopper comparison: EPIC's N = 10 critics score 11 candidate actions per state
# at every step, about 40 minutes per 20k-step run on one core); PEN_STEPS and ANTGOAL_STEPS the
# online steps; PEN_TRANSITIONS and ANTMAZE_TRANSITIONS the size of each dataset (defaults: D4RL's
# pen-expert-v1 holds about 500 000 transitions, its antmaze-umaze-v2 1 000 000); PEN_POLICY and
# ANTGOAL_POLICY the checkpoints that collect pen-expert-v1 and antmaze-umaze-v2 (defaults: the pen
# run's newest, the AntGoal run's 300k-step checkpoint, those of docs/results.md); ANTMAZE_EPIC_STEPS
# EPIC's steps on antmaze-umaze (default 10000: at K = 20 it runs about 5 steps/s on one core).
set -euo pipefail
cd "$(dirname "$0")/.."
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"
bin="${BIN:-./target/release/peerrl}"
steps="${STEPS:-20000}"
algos="td3-bc iql pic-td3 epic"

# Trains (or resumes) an online SAC run into $2 on environment $1 for $3 steps; the rest are
# settings of a fresh run.
online() {
  local env="$1" out="$2" total="$3"
  shift 3
  if [ -f "$out/summary.json" ]; then
    return
  fi
  if [ -d "$out/resume" ]; then
    "$bin" online --resume "$out" --quiet
  else
    "$bin" online --env "$env" --algo sac --steps "$total" --seed 0 --set save_replay=none \
      --set resume_every=20000 "$@" --out "$out" --quiet
  fi
}

pen() {
  online AdroitHandPen-v1 runs/sac-pen/s0 "${PEN_STEPS:-400000}" --set eval_every=10000 \
    --set 'checkpoint_steps=[50000,100000,150000,200000,250000,300000,350000]'
  [ -f runs/datasets/pen-expert-v1.hdf5 ] ||
    "$bin" datasets collect --env AdroitHandPen-v1 --kind expert --policy "${PEN_POLICY:-runs/sac-pen/s0}" \
      --transitions "${PEN_TRANSITIONS:-500000}" --out runs/datasets/pen-expert-v1.hdf5
  BIN="$bin" DATASET=runs/datasets/pen-expert-v1.hdf5 TASK=pen-expert-v1 ALGOS="$algos" \
    STEPS="$steps" bash scripts/d4rl_compare.sh
}

# Collects antmaze-umaze data of $1 transitions into $2 with the AntGoal controller, unless done.
umaze_data() {
  [ -f "$2" ] ||
    "$bin" datasets collect --env antmaze-umaze --kind goal \
      --policy "${ANTGOAL_POLICY:-runs/sac-antgoal/s0/checkpoints/step_000300000.json}" \
      --transitions "$1" --out "$2"
}

# Runs algorithms $3 for $4 steps on AntMaze dataset $1 as task $2, with antmaze-umaze's presets.
umaze_compare() {
  BIN="$bin" DATASET="$1" TASK="$2" PRESET_TASK=antmaze-umaze SET="--set reward_shift=-1" \
    ALGOS="$3" STEPS="$4" bash scripts/d4rl_compare.sh
}

antmaze() {
  online AntGoal runs/sac-antgoal/s0 "${ANTGOAL_STEPS:-400000}" --set eval_every=20000 \
    --set 'checkpoint_steps=[100000,200000,300000]'
  umaze_data "${ANTMAZE_TRANSITIONS:-1000000}" runs/datasets/antmaze-umaze-v2.hdf5
  # The peer search over a million 29-value states is long (26 minutes on two threads), so it
  # runs once, on every core, into the cache that all PIC-TD3 and EPIC runs then read.
  env -u RAYON_NUM_THREADS "$bin" train --preset presets/epic/antmaze-umaze-v2.toml \
    --dataset runs/datasets/antmaze-umaze-v2.hdf5 --peer-cache runs/peer-cache --search-peers-only
  umaze_compare runs/datasets/antmaze-umaze-v2.hdf5 antmaze-umaze "td3-bc iql bc pic-td3" "$steps"
  umaze_compare runs/datasets/antmaze-umaze-v2.hdf5 antmaze-umaze epic \
    "${ANTMAZE_EPIC_STEPS:-10000}"
  # The same four on the collection's first 100 000 transitions, the comparison made before the
  # peer cache existed.
  umaze_data 100000 runs/datasets/antmaze-umaze-100k.hdf5
  umaze_compare runs/datasets/antmaze-umaze-100k.hdf5 antmaze-umaze-100k "${algos% epic}" "$steps"
  umaze_compare runs/datasets/antmaze-umaze-100k.hdf5 antmaze-umaze-100k epic \
    "${ANTMAZE_EPIC_STEPS:-10000}"
}

mkdir -p runs/datasets
pen > runs/antmaze-adroit-pen.out 2>&1 &
antmaze > runs/antmaze-adroit-antmaze.out 2>&1 &
status=0
wait -n || status=$?
wait -n || status=$?
exit "$status"
