#!/usr/bin/env bash
# Table 1 on locomotion datasets made here (docs/results.md, "Table 1 at 300k steps"): the three
# medium datasets made the D4RL way (an online SAC, its checkpoint at about a third of expert
# return, 1M transitions collected from it), then the offline runs in the issue's order of
# priority, then a 100-episode evaluation of every finished run, kept in its directory. Every
# step is resumable: finished steps are skipped, an interrupted online run or offline run
# continues from its last resume point or checkpoint, so rerunning this script is the one
# command that resumes it all.
#   bash scripts/table1.sh            # everything, in order
#   LEVEL=1 bash scripts/table1.sh    # datasets and level-1 runs only
# The three medium policies, the SAC checkpoints the datasets come from, are shipped in
# policies/TASK/ (policies/README.md), so a fresh machine collects each dataset from them without
# training its SAC again; REMAKE_POLICIES=1 trains the SAC runs and collects from their own
# checkpoints instead (the same policies, bit for bit, from the build policies/README.md names).
# Level 3 ends with the long runs: EDAC seed 0 on to 300k, TD3+BC and PIC-TD3 seed 0 on
# hopper-medium on to 1M (copies in runs/d4rl-long/), and EPIC at Table 5's N = 10 on
# hopper-medium, one seed, towards 300k.
# The table, from the records of the finished runs:
#   peerrl report --table --timing --q --eval-episodes 100 --plots docs/img/table1 results/d4rl/*-medium/*/
# BIN names the peerrl binary. PARALLEL=N runs N lanes (default 1), each walking the list of
# offline runs in order and taking the next one that is neither done nor taken by another lane;
# a second table1.sh started beside a first shares the list the same way.
set -euo pipefail
cd "$(dirname "$0")/.."
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"
bin="${BIN:-./target/release/peerrl}"
level="${LEVEL:-3}"
mkdir -p runs/datasets
source scripts/records.sh

# online_sac ENV RUN_DIR STEPS THRESHOLDS MEDIUM MAX_STEPS: an online SAC run of STEPS steps,
# keeping a checkpoint at the first evaluation reaching each of THRESHOLDS; while none has
# reached MEDIUM yet, the finished run is extended by 50k steps at a time, up to MAX_STEPS
# (`online --resume RUN --steps N` gives the run of N steps from the start).
online_sac() {
  local env="$1" dir="$2" steps="$3" thresholds="$4" medium="$5" max_steps="$6"
  if [ ! -f "$dir/summary.json" ]; then
    if [ -d "$dir/resume" ] || [ -d "$dir/checkpoints" ]; then
      "$bin" online --resume "$dir" --quiet >> "$dir.log" 2>&1
    else
      mkdir -p "$(dirname "$dir")"
      "$bin" online --env "$env" --algo sac --steps "$steps" --seed 0 \
        --set "checkpoint_returns=$thresholds" --set save_replay=checkpoints --set resume_every=10000 \
        --out "$dir" --quiet > "$dir.log" 2>&1
    fi
  fi
  local configured
  configured="$(sed -n 's/^steps = //p' "$dir/config.toml")"
  while [ ! -d "$dir/checkpoints/return-$medium" ] && [ "$configured" -lt "$max_steps" ]; do
    configured=$((configured + 50000))
    "$bin" online --resume "$dir" --steps "$configured" --quiet >> "$dir.log" 2>&1
  done
}

# medium_dataset TASK ENV RUN_DIR STEPS THRESHOLDS MEDIUM MAX_STEPS: runs/datasets/TASK.hdf5, 1M
# transitions of the medium policy, shipped in policies/TASK or, without it or with
# REMAKE_POLICIES=1, the `return-MEDIUM` checkpoint of the online SAC run (online_sac's arguments).
medium_dataset() {
  local task="$1" env="$2" dir="$3" medium="$6" out="runs/datasets/$1.hdf5"
  [ -f "$out" ] && return
  local policy="policies/$task"
  if [ -n "${REMAKE_POLICIES:-}" ] || [ ! -d "$policy" ]; then
    online_sac "$env" "$dir" "$4" "$5" "$medium" "$7"
    policy="$dir/checkpoints/return-$medium"
  fi
  "$bin" datasets collect --env "$env" --kind medium --policy "$policy" \
    --seed 0 --out "${out%.hdf5}.partial.hdf5" --force
  mv "${out%.hdf5}.partial.hdf5" "$out"
  "$bin" datasets info "$out" > "$out.info.txt"
}

medium_dataset hopper-medium Hopper-v5 runs/sac-hopper/s0 150000 '[1000,2000,3000]' 1000 500000
medium_dataset halfcheetah-medium HalfCheetah-v5 runs/sac-halfcheetah/s0 150000 '[4000,5000]' 4000 500000
medium_dataset walker2d-medium Walker2d-v5 runs/sac-walker2d/s0 200000 '[1500,2000,3000]' 1500 500000

# saved_eval STEPS: the 100-episode evaluation of a run's final policy, inside its directory.
saved_eval() {
  printf 'evaluations/step_%09d-100-episodes.json\n' "$1"
}

# evaluated_record RUN STEPS: whether RUN's record holds its 100-episode evaluation (it is done).
evaluated_record() {
  has_record "$1" && [ -f "$(record_of "$1")/$(saved_eval "$2")" ]
}

# evaluated_and_kept RUN STEPS: the finished RUN's final policy evaluated over 100 episodes (unless
# it was), then its record kept.
evaluated_and_kept() {
  [ -f "$1/$(saved_eval "$2")" ] || "$bin" eval "$1" --episodes 100 --save >> "$1.log" 2>&1
  keep_record "$1"
}

# offline TASK ALGOS STEPS [SEEDS]: 3 seeds by default, each run on its own (offline_run) while
# this lane holds its claim (records.sh `claimed`), so the lanes of PARALLEL, or a second
# table1.sh, share the list without running one run twice.
offline() {
  local task="$1" algos="$2" steps="$3" seeds="${4:-0 1 2}" a s
  for a in $algos; do
    for s in $seeds; do
      claimed "runs/claims/d4rl/$task/$a-s$s" offline_run "$task" "$a" "$steps" "$s"
    done
  done
}

# offline_run TASK ALGO STEPS SEED: the run runs/d4rl/TASK/ALGO-sSEED, evaluated every 5k steps over
# 10 episodes (Table 4's preset), then its final policy over 100 episodes
# (RUN/evaluations/step_<STEPS>-100-episodes.json, what `report --eval-episodes 100` counts).
# Its record (scripts/records.sh) lands in results/d4rl/TASK/ALGO-sSEED, which is committed; a run
# with a record and its 100-episode evaluation there is done, on whatever machine trained it, and
# a run that scripts/carry.sh carried there goes on from its checkpoint (a finished one only to
# its 100-episode evaluation).
offline_run() {
  local task="$1" a="$2" steps="$3" s="$4" run="runs/d4rl/$1/$2-s$4"
  evaluated_record "$run" "$steps" && return 0
  restore "$run"
  DATASET="runs/datasets/$task.hdf5" TASK="$task" ALGOS="$a" STEPS="$steps" SEEDS="$s" \
    BIN="$bin" bash scripts/d4rl_compare.sh
  evaluated_and_kept "$run" "$steps"
}

# extended TASK RUN STEPS: a copy of the finished run runs/d4rl/TASK/RUN in runs/d4rl-long/TASK/,
# trained on to STEPS (so the Table 1 cell keeps its own run), then its final policy evaluated
# over 100 episodes as the others are, and its record kept in results/d4rl-long/. The copy is
# carried between machines as the other runs are; where neither it nor the finished run's
# checkpoints are left (a new machine: a record holds no checkpoint), it trains from step 0 with
# the settings of RUN's record. It waits for RUN: it starts only once RUN has finished.
extended() {
  claimed "runs/claims/d4rl-long/$1/$2" extended_run "$@"
}

extended_run() {
  local task="$1" run="$2" steps="$3"
  local src="runs/d4rl/$task/$run" dest="runs/d4rl-long/$task/$run"
  local settings
  settings="$(record_of "$src")/config.toml"
  evaluated_record "$dest" "$steps" && return 0
  restore "$dest"
  if ! grep -q "\"steps\": $steps," "$dest/summary.json" 2>/dev/null; then
    if [ ! -d "$dest/checkpoints" ]; then
      [ -f "$src/summary.json" ] || has_record "$src" || return 0
      if [ -f "$src/summary.json" ] && [ -d "$src/checkpoints" ]; then copy_whole "$src" "$dest"; fi
    fi
    if [ -d "$dest/checkpoints" ]; then
      "$bin" train --resume "$dest" --steps "$steps" --peer-cache runs/peer-cache --quiet \
        >> "$dest.log" 2>&1
    elif [ -f "$settings" ]; then
      rm -rf "$dest"
      mkdir -p "$(dirname "$dest")"
      "$bin" train --preset "$settings" --steps "$steps" --peer-cache runs/peer-cache \
        --out "$dest" --quiet > "$dest.log" 2>&1
    else
      return 0
    fi
  fi
  evaluated_and_kept "$dest" "$steps"
}

# lane: every offline run in the issue's order of priority, each skipped once done or while another
# lane holds it.
lane() {
  offline hopper-medium "td3-bc pic-td3" 300000
  offline halfcheetah-medium epic 300000
  [ "$level" -ge 2 ] || return 0
  offline walker2d-medium "td3-bc pic-td3" 300000
  offline halfcheetah-medium iql 300000
  offline hopper-medium iql 300000
  # Level 1's halfcheetah-medium TD3+BC and PIC-TD3 finished on a machine whose runs/ was lost
  # before records were kept (their scores are in docs/results.md): run again for their records.
  offline halfcheetah-medium "td3-bc pic-td3" 300000
  [ "$level" -ge 3 ] || return 0
  offline halfcheetah-medium edac 100000
  extended halfcheetah-medium edac-s0 300000
  extended hopper-medium td3-bc-s0 1000000
  extended hopper-medium pic-td3-s0 1000000
  offline hopper-medium epic 300000 0
}

lanes=()
for _ in $(seq "${PARALLEL:-1}"); do
  lane &
  lanes+=("$!")
done
status=0
for pid in "${lanes[@]}"; do wait "$pid" || status=$?; done
exit "$status"
