#!/usr/bin/env bash
# The Slurm path of `peerrl sweep`, for real: starts a single-node cluster on localhost
# (scripts/slurm_cluster.sh), emits the job-array script of a 2-run plan, submits it with
# `sbatch`, waits for both array tasks, and checks that each ran its own run to a summary and
# that `peerrl report` tabulates both. The cluster is stopped again at the end, pass or fail.
# BIN names the peerrl binary [default: target/release/peerrl, built by `make test`].
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
bin=$(realpath "${BIN:-target/release/peerrl}")
[ -x "$bin" ] || { echo "slurm_sweep_test: $bin is not built (run make test first)" >&2; exit 1; }

work=$(mktemp -d)
cleanup() {
  bash "$root/scripts/slurm_cluster.sh" stop || true
  rm -rf "$work"
}
trap cleanup EXIT
bash scripts/slurm_cluster.sh start

cd "$work"
cat >plan.toml <<'PLAN'
name = "slurm-check"
algos = ["td3-bc", "pic-td3"]
datasets = ["lineworld-easy"]
seeds = [0]
steps = 200
set = ["batch_size=32", "eval_every=100", "eval_episodes=2", "td3.hidden=[16,16]"]
PLAN
script=$("$bin" sweep plan.toml --emit slurm --binary "$bin" --sbatch=--time=00:10:00)
grep -qx '#SBATCH --array=0-1' "$script" || { echo "slurm_sweep_test: $script is not a 2-task array" >&2; cat "$script" >&2; exit 1; }
job=$(sbatch --parsable "$script")
echo "slurm_sweep_test: submitted job $job" >&2

# `sbatch --wait` checks back at widening intervals (a 1 s job takes 10 s); polling squeue
# returns about a second after the array ends.
deadline=$((SECONDS + 300))
while [ -n "$(squeue -h -j "$job" 2>/dev/null)" ]; do
  [ $SECONDS -ge $deadline ] && { echo "slurm_sweep_test: job $job still queued after 300 s" >&2; squeue >&2; exit 1; }
  sleep 1
done

failed=0
for task in 0 1; do
  log="runs/sweeps/slurm-check/slurm/${job}_${task}.out"
  state=$(scontrol show job "${job}_${task}" 2>/dev/null | grep -o 'JobState=[A-Z]*' | head -n1)
  echo "slurm_sweep_test: task $task: ${state:-no state}" >&2
  [ "$state" = "JobState=COMPLETED" ] || failed=1
  [ -f "$log" ] && sed 's/^/    /' "$log" >&2
done
for run in td3-bc pic-td3; do
  summary="runs/sweeps/slurm-check/lineworld-easy/$run/s0/summary.json"
  [ -f "$summary" ] || { echo "slurm_sweep_test: $summary is missing" >&2; failed=1; }
done
[ $failed = 0 ] || exit 1

"$bin" report runs/sweeps/slurm-check | tee report.md
grep -q '^| lineworld-easy (return) | .*(1 seed) | .*(1 seed) |$' report.md \
  || { echo "slurm_sweep_test: the report lacks a cell" >&2; exit 1; }
echo "slurm_sweep_test: both array tasks ran their runs through sbatch" >&2
