# Records of finished runs, sourced by scripts/table1.sh and scripts/reference_check.sh. A record
# is what `peerrl report` and bench/reference/compare_runs.py read of a run: its settings, summary,
# logs and saved evaluations, not its checkpoints. Records live in results/, which is committed,
# so a run with a record is done on whatever machine trained it, and a new machine that has
# lost runs/ skips it.

# record_of RUN: the record's directory for the run directory RUN (runs/X → results/X).
record_of() {
  printf 'results/%s\n' "${1#runs/}"
}

# has_record RUN: whether RUN finished and its record was kept.
has_record() {
  [ -f "$(record_of "$1")/summary.json" ]
}

# write_record RUN FILE...: RUN's settings, logs and saved evaluations, and FILE... (paths below
# RUN), copied into its record in place of any before, whole or not at all.
write_record() {
  local run="$1" record file
  record="$(record_of "$1")"
  shift
  rm -rf "$record.partial"
  mkdir -p "$record.partial"
  for file in config.toml train.csv eval.csv "$@"; do
    mkdir -p "$record.partial/$(dirname "$file")"
    cp "$run/$file" "$record.partial/$file"
  done
  if [ -d "$run/evaluations" ]; then cp -r "$run/evaluations" "$record.partial/"; fi
  rm -rf "$record"
  mv "$record.partial" "$record"
}

# keep_record RUN: the finished RUN's record, with its summary.
keep_record() {
  [ -f "$1/summary.json" ] || return 0
  write_record "$1" summary.json
}

# carry RUN: a run under way (checkpointed, not finished) copied into results/ with its newest
# checkpoint alone, so that a new machine goes on from there (restore) instead of from step 0.
# The metric rows it logged past that checkpoint are dropped when it resumes. A run that finished
# but whose record was not kept yet (scripts/table1.sh keeps it after the 100-episode evaluation)
# is carried with its summary and final checkpoint, so that the evaluation can still be run. A
# checkpoint above CARRY_MAX_MB (default 10; an EPIC or EDAC run at N = 10 holds about 23 MB)
# stays in runs/ only, as a PyTorch reference's does, so results/ does not grow by that much at
# every stop.
carry() {
  local run="$1" newest bytes summary=""
  has_record "$run" && [ ! -d "$(record_of "$run")/checkpoints" ] && return 0
  # A run that has just started has no checkpoints directory yet, and `find` on it would fail
  # the caller's `set -e` and stop it before the runs after this one.
  [ -d "$run/checkpoints" ] || return 0
  [ -f "$run/summary.json" ] && summary=summary.json
  newest="$(find "$run/checkpoints" -maxdepth 1 -name 'step_*.json' | sort | tail -n 1)"
  [ -n "$newest" ] || return 0
  bytes="$(stat -c %s "${newest%.json}.safetensors")"
  if [ "$bytes" -gt $((${CARRY_MAX_MB:-10} * 1024 * 1024)) ]; then
    echo "carry: $run not carried: its checkpoint is $((bytes / 1024 / 1024)) MB (CARRY_MAX_MB=${CARRY_MAX_MB:-10})" >&2
    return 0
  fi
  newest="checkpoints/$(basename "$newest" .json)"
  write_record "$run" metrics.jsonl "$newest.json" "$newest.safetensors" $summary
}

# copy_whole SRC DEST: the directory SRC copied to DEST in place of what is there, whole or not at
# all.
copy_whole() {
  rm -rf "$2" "$2.partial"
  mkdir -p "$(dirname "$2")"
  cp -r "$1" "$2.partial"
  mv "$2.partial" "$2"
}

# copy_back DIR: DIR's record copied back to DIR.
copy_back() {
  copy_whole "$(record_of "$1")" "$1"
}

# restore RUN: a run carried into results/ copied back to RUN, when RUN has no checkpoints.
restore() {
  [ -d "$(record_of "$1")/checkpoints" ] && [ ! -d "$1/checkpoints" ] || return 0
  copy_back "$1"
}

# carry_sweep SWEEP_DIR: a sweep under way copied into results/: its manifest, the records of its
# finished runs and its unfinished runs carried as carry does, so that a new machine goes on
# with the runs it has not finished (restore_sweep) instead of starting all of them again.
carry_sweep() {
  local sweep="$1" record config
  [ -f "$sweep/manifest.json" ] || return 0
  record="$(record_of "$sweep")"
  mkdir -p "$record"
  cp "$sweep/manifest.json" "$record/manifest.json.partial"
  mv "$record/manifest.json.partial" "$record/manifest.json"
  find "$sweep" -name config.toml | while read -r config; do
    keep_record "$(dirname "$config")"
    carry "$(dirname "$config")"
  done
}

# restore_sweep SWEEP_DIR: a sweep carried into results/ copied back to SWEEP_DIR, when SWEEP_DIR
# has no manifest; `peerrl sweep` then skips the runs with a summary and resumes the carried ones.
restore_sweep() {
  [ -f "$(record_of "$1")/manifest.json" ] && [ ! -f "$1/manifest.json" ] || return 0
  copy_back "$1"
}

# claimed CLAIM CMD...: CMD run while this process holds the lock on the file CLAIM, and skipped
# while another process holds it, so that lanes running the same list of work (two lanes of
# scripts/table1.sh, or two of its processes) never run one item twice. The lock is the kernel's
# (flock): it ends with the processes holding it, so a lane that is killed leaves no stale claim.
claimed() {
  local claim="$1"
  shift
  mkdir -p "$(dirname "$claim")"
  (
    flock -n 9 || exit 0
    "$@"
  ) 9> "$claim"
}
