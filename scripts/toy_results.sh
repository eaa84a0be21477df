#!/usr/bin/env bash
# The lineworld and gridworld results of docs/results.md: TD3+BC and PIC-TD3 on every toy
# dataset over five seeds, and PIC-TD3 with δ = 3 on gridworld, with the presets in presets/, two runs at a time. Runs land in
# runs/toy/ (finished runs are skipped, so an interrupted sweep resumes); the table is printed
# and the pictures go to docs/img/.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=./target/release/peerrl
seeds="${SEEDS:-0 1 2 3 4}"
datasets="${DATASETS:-lineworld-easy lineworld-random lineworld-medium lineworld-hard gridworld}"
jobs=()
for d in $datasets; do
  for a in td3-bc pic-td3; do
    for s in $seeds; do
      out="runs/toy/$d/$a-s$s"
      [ -f "$out/summary.json" ] || jobs+=("$bin train --preset presets/$d.toml --algo $a --seed $s --out $out --quiet > /dev/null")
    done
  done
done
# The parameter-study rows: PIC strength δ = 3 on gridworld.
for s in $seeds; do
  out="runs/toy-delta3/gridworld/pic-td3-s$s"
  [ -f "$out/summary.json" ] || jobs+=("$bin train --preset presets/gridworld.toml --seed $s --set pic.delta=3 --out $out --quiet > /dev/null")
done
if [ ${#jobs[@]} -gt 0 ]; then
  printf '%s\n' "${jobs[@]}" | xargs -P "${PARALLEL:-2}" -I{} bash -c '{}'
fi
mkdir -p docs/img
for d in $datasets; do
  case "$d" in
    lineworld-*) $bin plot runs/toy/$d/td3-bc-s0 runs/toy/$d/pic-td3-s0 --compare "docs/img/$d.png" > /dev/null ;;
    gridworld)
      for a in td3-bc pic-td3; do
        $bin plot runs/toy/$d/$a-s0 > /dev/null
        cp runs/toy/$d/$a-s0/plots/gridworld.png "docs/img/gridworld-$a.png"
      done ;;
  esac
done
$bin plot runs/toy-delta3/gridworld/pic-td3-s3 > /dev/null
cp runs/toy-delta3/gridworld/pic-td3-s3/plots/gridworld.png docs/img/gridworld-pic-td3-delta3-s3.png
$bin report runs/toy/*/*
$bin report runs/toy-delta3/*/*
