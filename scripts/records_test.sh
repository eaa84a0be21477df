#!/usr/bin/env bash
# The records of scripts/records.sh, for real: a lineworld run is stopped by SIGTERM, carried
# into results/, its runs/ directory deleted (a new machine), restored and resumed; it must end
# with the weights and evaluations of the same run never stopped, and its record, once kept,
# must hold no checkpoint and read back in `peerrl report`. Then a sweep stopped in its second run
# is carried, deleted and restored: run again, it must skip its finished run and end the second
# with the weights of that run never stopped. Last, a finished run whose record was not kept yet is
# carried with its final checkpoint, restored, evaluated and recorded. And an item claimed by one
# process (scripts/table1.sh's lanes) is skipped by another until the first is done. A run that
# has no checkpoint yet is not carried, and does not stop the carrying.
# BIN names the peerrl binary [default: target/release/peerrl, built by `make test`].
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
bin=$(realpath "${BIN:-target/release/peerrl}")
[ -x "$bin" ] || { echo "records_test: $bin is not built (run make test first)" >&2; exit 1; }
fail() { echo "records_test: $*" >&2; exit 1; }

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
source "$root/scripts/records.sh"
args=(--algo td3-bc --dataset lineworld-hard --steps 30000 --set "td3.hidden=[32,32]"
  --set eval_every=2000 --checkpoint-every 2000 --quiet)
"$bin" train "${args[@]}" --out runs/d4rl/lw/whole >/dev/null 2>&1
run=runs/d4rl/lw/td3-bc-s0
"$bin" train "${args[@]}" --out "$run" >/dev/null 2>&1 &
pid=$!
until [ -n "$(find "$run/checkpoints" -name 'step_*.json' 2>/dev/null)" ]; do sleep 0.2; done
kill -TERM "$pid"
status=0
wait "$pid" || status=$?
[ "$status" -eq 143 ] || fail "the stopped run exited with $status, not 143"

carry "$run"
[ "$(find results/d4rl/lw/td3-bc-s0/checkpoints -name 'step_*.json' | wc -l)" -eq 1 ] ||
  fail "the carried run does not hold exactly its newest checkpoint"
! has_record "$run" || fail "a carried run counts as finished"
mkdir -p runs/d4rl/lw/just-started
cp "$run/config.toml" runs/d4rl/lw/just-started/
went_on=$(bash -c 'set -euo pipefail; source "$1"; carry "$2"; echo went-on' _ \
  "$root/scripts/records.sh" runs/d4rl/lw/just-started 2>&1) || true
[ "$went_on" = went-on ] || fail "carry stopped scripts/carry.sh at a run with no checkpoints yet"
[ ! -e results/d4rl/lw/just-started ] || fail "a run with no checkpoint was carried"
rm -rf runs/d4rl/lw/just-started
rm -rf runs/d4rl/lw/td3-bc-s0
restore "$run"
[ -d "$run/checkpoints" ] || fail "nothing restored"
"$bin" train --resume "$run" --quiet >/dev/null 2>&1 || fail "the restored run does not resume"
cmp -s runs/d4rl/lw/whole/checkpoints/step_000030000.safetensors \
  "$run/checkpoints/step_000030000.safetensors" || fail "the restored run ended with other weights"
diff -q <(cut -d, -f1-3 runs/d4rl/lw/whole/eval.csv) <(cut -d, -f1-3 "$run/eval.csv") >/dev/null ||
  fail "the restored run logged other evaluations"

keep_record "$run"
has_record "$run" || fail "no record kept for the finished run"
[ ! -e results/d4rl/lw/td3-bc-s0/checkpoints ] || fail "the record still holds checkpoints"
"$bin" report results/d4rl/lw/td3-bc-s0 | grep -q "td3-bc" || fail "report does not read the record"

cat > plan.toml <<'PLAN'
algos = ["td3-bc"]
datasets = ["lineworld-hard"]
seeds = [0, 1]
steps = 30000
set = ["td3.hidden=[32,32]", "eval_every=2000", "checkpoint_every=2000"]
PLAN
"$bin" train "${args[@]}" --seed 1 --out runs/d4rl/lw/whole-s1 >/dev/null 2>&1
sweep=runs/sweeps/lw
"$bin" sweep plan.toml --parallel 1 --out "$sweep" >/dev/null 2>&1 &
pid=$!
second() { find "$sweep" -path '*s1/checkpoints/step_*.json' 2>/dev/null; }
until [ -n "$(second)" ]; do sleep 0.2; done
kill -TERM "$pid"
wait "$pid" || true
first_summary="$(find "$sweep" -path '*s0/summary.json')"
[ -n "$first_summary" ] || fail "the sweep's first run did not finish before its second began"
cp "$first_summary" first-summary.json

carry_sweep "$sweep"
[ -f "results/sweeps/lw/manifest.json" ] || fail "the carried sweep has no manifest"
[ "$(find results/sweeps/lw -name summary.json | wc -l)" -eq 1 ] ||
  fail "the carried sweep does not hold exactly its finished run's record"
rm -rf "$sweep"
restore_sweep "$sweep"
[ -n "$(second)" ] || fail "the sweep's stopped run was not restored with its checkpoint"
"$bin" sweep plan.toml --parallel 1 --out "$sweep" >/dev/null 2>sweep.log ||
  fail "the restored sweep fails"
[ "$(grep -c resuming sweep.log)" -eq 1 ] && ! grep -q starting sweep.log ||
  fail "the restored sweep did not resume its stopped run alone: $(cat sweep.log)"
cmp -s first-summary.json "$first_summary" || fail "the restored sweep ran its finished run again"
cmp -s runs/d4rl/lw/whole-s1/checkpoints/step_000030000.safetensors \
  "$(dirname "$(second | head -n 1)")/step_000030000.safetensors" ||
  fail "the sweep's restored run ended with other weights"

finished=runs/d4rl/lw/whole
carry "$finished"
[ -f results/d4rl/lw/whole/summary.json ] &&
  [ -f results/d4rl/lw/whole/checkpoints/step_000030000.safetensors ] ||
  fail "a finished run without a record was not carried with its summary and final checkpoint"
rm -rf "$finished"
restore "$finished"
"$bin" eval "$finished" --episodes 3 --save >/dev/null 2>&1 ||
  fail "the restored finished run cannot be evaluated"
keep_record "$finished"
[ -f results/d4rl/lw/whole/evaluations/step_000030000-3-episodes.json ] &&
  [ ! -e results/d4rl/lw/whole/checkpoints ] ||
  fail "the evaluated run's record is not its summary and evaluation alone"
claimed runs/claims/item bash -c 'touch first; sleep 3' &
holder=$!
until [ -f first ]; do sleep 0.1; done
claimed runs/claims/item touch second
[ ! -e second ] || fail "a claimed item ran while another process held its claim"
wait "$holder"
claimed runs/claims/item touch second
[ -e second ] || fail "a claimed item did not run once its claim was free"
echo "records_test: carried, restored, resumed to the same weights, recorded; a sweep and a finished run too; claims"
