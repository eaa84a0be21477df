#!/usr/bin/env bash
# Every algorithm on every toy dataset (lineworld ×4, gridworld) over five seeds, for the
# all-algorithm table of docs/results.md. Each run is the dataset's preset (Table 4, 64-64
# networks, δ = 1, K = 10) with the algorithm swapped in and its networks set to 64-64 too
# (BEAR's behaviour VAE as well).
# Runs land in runs/toy-all/: finished runs are skipped and interrupted ones continue from their
# last checkpoint (`peerrl train --resume`), so the sweep can be stopped and restarted at will;
# the table is printed at the end. ALGOS, DATASETS, SEEDS, STEPS and PARALLEL override the
# defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
# One thread per run: several runs share the cores, and a run's parallel critic passes then
# wait on one another (a 64-64 SAC-N run took 2.8x as long with two threads as with one on a
# loaded 2-core machine). RAYON_NUM_THREADS overrides it.
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"
bin="${BIN:-./target/release/peerrl}"
algos="${ALGOS:-td3-bc pic-td3 sac-n edac epic pic-sac iql pic-iql cql prdc bc bear}"
datasets="${DATASETS:-lineworld-easy lineworld-random lineworld-medium lineworld-hard gridworld}"
seeds="${SEEDS:-0 1 2 3 4}"
steps="${STEPS:-30000}"
section() {
  case "$1" in
    td3-bc | pic-td3) echo td3 ;;
    sac-n | edac | epic | pic-sac) echo sac_n ;;
    iql | pic-iql) echo iql ;;
    *) echo "$1" ;;
  esac
}
jobs=()
for d in $datasets; do
  for a in $algos; do
    for s in $seeds; do
      out="runs/toy-all/$d/$a-s$s"
      [ -f "$out/summary.json" ] && continue
      if [ -d "$out/checkpoints" ]; then
        jobs+=("$bin train --resume $out --quiet > /dev/null")
        continue
      fi
      extra=""
      [ "$a" = bear ] && extra="--set bear.vae_hidden=[64,64]"
      jobs+=("$bin train --preset presets/$d.toml --algo $a --seed $s --steps $steps --set eval_every=$steps --checkpoint-every 5000 --set $(section "$a").hidden=[64,64] $extra --out $out --quiet > /dev/null")
    done
  done
done
if [ ${#jobs[@]} -gt 0 ]; then
  printf '%s\n' "${jobs[@]}" | xargs -P "${PARALLEL:-2}" -I{} bash -c '{}'
fi
$bin report runs/toy-all/*/*
