#!/usr/bin/env bash
# Offline algorithms on one D4RL-layout dataset file over several seeds, for the MuJoCo tables
# of docs/results.md. A baseline (td3-bc, iql, cql, sac-n, edac) runs at CORL's settings for the
# task when presets/baselines/ALGO/TASK.toml exists (TASK without its -v2); every other run is
# Table 4's preset (presets/table4.toml) with the algorithm swapped in, and EPIC, EDAC and SAC-N
# without a baseline preset take N (and EPIC K, η, δ) from the task's Table 5 preset when
# presets/epic/TASK.toml (or TASK-v2.toml) exists. PRESET_TASK names the task whose presets are
# used instead when TASK is a variant of it (antmaze-umaze-100k: antmaze-umaze's settings on a
# smaller dataset).
# Runs land in runs/d4rl/TASK/ALGO-sSEED: finished runs are skipped and interrupted ones
# continue from their last checkpoint (`peerrl train --resume`); the table is printed at the end.
#   DATASET=runs/datasets/hopper-medium.hdf5 TASK=hopper-medium-v2 bash scripts/d4rl_compare.sh
# ALGOS, SEEDS, STEPS and PARALLEL override the defaults; BIN names the peerrl binary; SET adds
# settings to every run (AntMaze: SET="--set reward_shift=-1", the convention of the
# presets/epic/ and presets/baselines/ AntMaze presets, for the algorithms that take
# presets/table4.toml). STEPS also shortens a baseline preset's run, whose other settings (IQL's
# cosine schedule over CORL's 1M steps among them) stay CORL's. The PIC runs keep their
# peer lists in PEER_CACHE (default runs/peer-cache), so only the first run over a dataset
# searches them; the others, at any seed and any K up to the first one's, read them.
set -euo pipefail
cd "$(dirname "$0")/.."
# One thread per run: several runs share the cores, and a run's parallel critic passes then
# wait on one another (a 64-64 SAC-N run took 2.8x as long with two threads as with one on a
# loaded 2-core machine). RAYON_NUM_THREADS overrides it.
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"
bin="${BIN:-./target/release/peerrl}"
dataset="${DATASET:?DATASET=path/to/file.hdf5}"
task="${TASK:?TASK=name, e.g. hopper-medium-v2}"
preset_task="${PRESET_TASK:-$task}"
algos="${ALGOS:-td3-bc pic-td3}"
seeds="${SEEDS:-0 1 2}"
steps="${STEPS:-50000}"
set_extra="${SET:-}"
peer_cache="${PEER_CACHE:-runs/peer-cache}"
jobs=()
for a in $algos; do
  for s in $seeds; do
    out="runs/d4rl/$task/$a-s$s"
    [ -f "$out/summary.json" ] && continue
    if [ -d "$out/checkpoints" ]; then
      jobs+=("$bin train --resume $out --peer-cache $peer_cache --quiet >> $out.log 2>&1")
      continue
    fi
    preset=presets/table4.toml
    baseline=""
    case "$a" in
      td3-bc | iql | cql | sac-n | edac)
        p="presets/baselines/$a/${preset_task%-v2}.toml"
        [ -f "$p" ] && baseline="$p"
        ;;
    esac
    if [ -n "$baseline" ]; then
      preset="$baseline"
    else
      case "$a" in
        epic | edac | sac-n)
          for p in "presets/epic/$preset_task.toml" "presets/epic/$preset_task-v2.toml"; do
            [ -f "$p" ] && preset="$p" && break
          done
          ;;
      esac
    fi
    jobs+=("$bin train --preset $preset --algo $a --dataset $dataset --seed $s --steps $steps --checkpoint-every 5000 $set_extra --peer-cache $peer_cache --out $out --quiet > $out.log 2>&1")
  done
done
mkdir -p "runs/d4rl/$task"
if [ ${#jobs[@]} -gt 0 ]; then
  printf '%s\n' "${jobs[@]}" | xargs -P "${PARALLEL:-1}" -I{} bash -c '{}'
fi
$bin report runs/d4rl/"$task"/*/
