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

# keep_record RUN: copies the finished RUN's record into results/, whole or not at all.
keep_record() {
  local run="$1" record
  record="$(record_of "$1")"
  [ -f "$run/summary.json" ] || return 0
  rm -rf "$record.partial"
  mkdir -p "$record.partial"
  cp "$run"/config.toml "$run"/summary.json "$run"/train.csv "$run"/eval.csv "$record.partial/"
  [ -d "$run/evaluations" ] && cp -r "$run/evaluations" "$record.partial/"
  rm -rf "$record"
  mv "$record.partial" "$record"
}

# carry RUN: a run under way (checkpointed, not finished) copied into results/ with its newest
# checkpoint alone, so that a new machine goes on from there (restore) instead of from step 0.
# The metric rows it logged past that checkpoint are dropped when it resumes.
carry() {
  local run="$1" record newest
  record="$(record_of "$1")"
  [ -f "$run/summary.json" ] && return 0
  newest="$(find "$run/checkpoints" -maxdepth 1 -name 'step_*.json' 2>/dev/null | sort | tail -n 1)"
  [ -n "$newest" ] || return 0
  rm -rf "$record.partial"
  mkdir -p "$record.partial/checkpoints"
  cp "$run"/config.toml "$run"/train.csv "$run"/eval.csv "$run"/metrics.jsonl "$record.partial/"
  if [ -d "$run/evaluations" ]; then cp -r "$run/evaluations" "$record.partial/"; fi
  cp "$newest" "${newest%.json}.safetensors" "$record.partial/checkpoints/"
  rm -rf "$record"
  mv "$record.partial" "$record"
}

# restore RUN: a run carried into results/ copied back to RUN, when RUN has no checkpoints.
restore() {
  local run="$1" record
  record="$(record_of "$1")"
  [ -d "$record/checkpoints" ] && [ ! -d "$run/checkpoints" ] || return 0
  rm -rf "$run" "$run.partial"
  mkdir -p "$(dirname "$run")"
  cp -r "$record" "$run.partial"
  mv "$run.partial" "$run"
}
