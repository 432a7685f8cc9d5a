#!/usr/bin/env bash
# The quickstart's residual with more frames: a copy of each seed's finished residual run (from
# benchmarks/quickstart_seeds.sh) resumed to FRAMES on its own BC base and evaluated there on the same 200
# held-out states, then the table against BC. Two seeds at a time, one thread each.
# Usage: benchmarks/quickstart_frames.sh QUICKSTART_ROOT OUT_ROOT [FRAMES] [SEEDS...]  (default 100000, 0 1 2)
# A copy whose final evaluation exists is not run again; an interrupted one resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
QS=$1; ROOT=$2; FRAMES=${3:-100000}; shift 3 || shift $#
SEEDS=("${@:-0 1 2}")
mkdir -p "$ROOT"
grep -m1 "model name" /proc/cpuinfo | tee "$ROOT/machine.txt"
resume() {
  local seed=$1 run="$ROOT/seed$1"
  [ -f "$run/eval/residual_$(printf %09d "$FRAMES")/episodes.csv" ] && return
  [ -d "$run" ] || cp -r "$QS/seed$seed/runs/quickstart/residual" "$run"
  OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "$REPO/.venv/bin/rrlfd" train-residual --config "$run/config.yaml" \
    --out "$run" --frames "$FRAMES" --residual.eval-frames "$FRAMES" --residual.eval-workers 1 \
    --no-progress > "$ROOT/seed$seed.log" 2>&1
}
running=0
for seed in ${SEEDS[@]}; do
  resume "$seed" &
  running=$((running + 1))
  if [ "$running" -ge 2 ]; then wait -n; running=$((running - 1)); fi
done
wait
"$REPO/.venv/bin/python" - "$QS" "$ROOT" "$FRAMES" <<'PY'
import csv, sys
from pathlib import Path
from rrlfd.eval.stats import paired_sign_test
qs, root, frames = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
def successes(path):
    return {int(row["seed"]): row["success"] == "1" for row in csv.DictReader(path.open())}
print(f"| seed | BC | residual at {frames} frames | gained / lost, p |")
print("|---|---|---|---|")
for run in sorted(p for p in root.glob("seed*") if p.is_dir()):
    seed = run.name.removeprefix("seed")
    episodes = run / "eval" / f"residual_{frames:09d}" / "episodes.csv"
    if not episodes.is_file():
        continue
    bc = successes(next((qs / f"seed{seed}/runs/quickstart/bc/eval").glob("*/episodes.csv")))
    res = successes(episodes)
    t = paired_sign_test(bc, res)
    print(f"| {seed} | {sum(bc.values()) / len(bc):.3f} | {sum(res.values()) / len(res):.3f} | "
          f"{t.gained} / {t.lost}, p = {t.p_value:.2g} |")
PY
