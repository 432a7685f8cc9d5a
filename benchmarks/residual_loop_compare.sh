#!/usr/bin/env bash
# Today's loop against the fast one, end to end: the same BC base, learner settings and frames; each run's
# training frames/s (evaluations excluded) and its final success on 200 held-out states, paired.
# Usage: benchmarks/residual_loop_compare.sh BC_RUN OLD_CHECKOUT [FRAMES] [OUT]
#   OLD_CHECKOUT: a checkout of the commit before the fast loop (git worktree add /tmp/oldloop e0ef6a7).
# Runs resume from OUT when interrupted.
set -euo pipefail
cd "$(dirname "$0")/.."
BC=$1; OLD=$2; FRAMES=${3:-25000}; OUT=${4:-runs/loop_compare}
COMMON=(--bc "$BC" --preset fast --frames "$FRAMES" --residual.eval-every 1000000
        --residual.eval-episodes 200 --residual.no-eval-at-start --no-progress)
mkdir -p "$OUT"
[ -f "$OUT/old/summary.json" ] || PYTHONPATH="$OLD/src" .venv/bin/python -m rrlfd.cli train-residual \
  "${COMMON[@]}" --out "$OUT/old" > "$OUT/old.log" 2>&1
[ -f "$OUT/new/summary.json" ] || .venv/bin/rrlfd train-residual "${COMMON[@]}" --num-envs 8 \
  --out "$OUT/new" > "$OUT/new.log" 2>&1
.venv/bin/python benchmarks/residual_loop_compare.py "$BC" "$OUT/old" "$OUT/new"
