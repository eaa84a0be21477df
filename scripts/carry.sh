#!/usr/bin/env bash
# Before giving up the machine: every Table 1, long and fidelity run under way (checkpointed, its
# record not kept yet) copied into results/ with its newest checkpoint (scripts/records.sh), and the
# N-corner sweeps of scripts/reference_check.sh with their finished runs' records, to be committed.
# scripts/table1.sh and scripts/reference_check.sh go on from there on a new machine, where runs/ is
# empty. The PyTorch references' checkpoints are not carried, nor a checkpoint above CARRY_MAX_MB
# (default 10).
#   bash scripts/carry.sh && git add results
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/records.sh
for config in runs/d4rl/*/*/config.toml runs/d4rl-long/*/*/config.toml runs/check/*/config.toml; do
  [ -f "$config" ] || continue
  carry "$(dirname "$config")"
done
for manifest in runs/sweeps/n-epic-10k-*/manifest.json; do
  [ -f "$manifest" ] || continue
  carry_sweep "$(dirname "$manifest")"
done
