#!/usr/bin/env bash
# Runs the series of benchmarks/residual_learners.spec: for each stage's frame budget, each learner, each base,
# `rrlfd train-residual` into OUT_ROOT/<base>/<learner> (a run already at the stage's frames is skipped; an
# interrupted one resumes), then prints the table (benchmarks/residual_learners.py table).
# Usage: benchmarks/residual_learners.sh BASES_ROOT OUT_ROOT [SPEC]
set -euo pipefail
cd "$(dirname "$0")/.."
BASES=${1:?BASES_ROOT}; OUT=${2:?OUT_ROOT}; SPEC=${3:-benchmarks/residual_learners.spec}
RRLFD=${RRLFD:-.venv/bin/rrlfd}
mkdir -p "$OUT"; grep -m1 "model name" /proc/cpuinfo > "$OUT/machine.txt"
read -r -a STAGES <<< "$(awk '$1 == "stages" {$1 = ""; print}' "$SPEC")"
read -r -a COMMON <<< "$(awk '$1 == "common" {$1 = ""; print}' "$SPEC")"
frames_done() { .venv/bin/python -c 'import json,sys; print(json.load(open(sys.argv[1]))["frames"])' "$1" 2>/dev/null || echo 0; }
for stage in "${STAGES[@]}"; do
  while read -r _ learner flags; do
    while read -r _ base path; do
      run="$OUT/$base/$learner"
      [ "$(frames_done "$run/summary.json")" -ge "$stage" ] && continue
      [ -d "$BASES/$path" ] || { echo "skip $base: no BC run at $BASES/$path" >&2; continue; }
      mkdir -p "$OUT/$base"
      echo "$(date -u +%FT%TZ) $base $learner -> $stage frames" | tee -a "$OUT/series.log"
      # shellcheck disable=SC2086
      "$RRLFD" train-residual --bc "$BASES/$path" --out "$run" $flags "${COMMON[@]}" --frames "$stage" \
        > "$run.log" 2>&1 && cp "$run/summary.json" "$run.summary.json" || echo "failed: $run.log" >&2
    done < <(grep '^base ' "$SPEC")
  done < <(grep '^learner ' "$SPEC")
done
.venv/bin/python benchmarks/residual_learners.py table "$OUT" | tee "$OUT/table.md"
