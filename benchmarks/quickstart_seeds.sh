#!/usr/bin/env bash
# The quickstart as a new user runs it, on three seeds: each in a fresh clone of this checkout's HEAD
# (install included), one after the other, then one table of stage times and BC -> residual success.
# Usage: benchmarks/quickstart_seeds.sh [OUT_ROOT] [SEEDS...]   (default /tmp/rrlfd_quickstart_seeds, 0 1 2)
# A seed whose summary exists is not run again, so an interrupted series resumes where it stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
ROOT=${1:-/tmp/rrlfd_quickstart_seeds}; shift || true
SEEDS=("${@:-0 1 2}")
mkdir -p "$ROOT"
grep -m1 "model name" /proc/cpuinfo | tee "$ROOT/machine.txt"
for seed in ${SEEDS[@]}; do
  clone="$ROOT/seed$seed"
  [ -f "$clone/runs/quickstart/summary.json" ] && continue
  started=$SECONDS; fresh=$([ -d "$clone" ] && echo 0 || echo 1)
  [ -d "$clone" ] || git clone -q "$REPO" "$clone"
  (cd "$clone" && make install > "$ROOT/seed$seed.install.log" 2>&1 \
    && .venv/bin/rrlfd quickstart --seed "$seed" --no-progress > "$ROOT/seed$seed.log" 2>&1)
  # A new user's minutes: clone, install and pipeline in one go (a resumed seed has none).
  [ "$fresh" = 1 ] && echo $((SECONDS - started)) > "$ROOT/seed$seed.fresh_clone_s"
done
"$REPO/.venv/bin/python" - "$ROOT" <<'PY'
import json, sys
from pathlib import Path
root = Path(sys.argv[1])
print("| seed | minutes (stages) | minutes (fresh clone) | BC | residual | gained / lost, p |")
print("|---|---|---|---|---|---|")
for summary in sorted(root.glob("seed*/runs/quickstart/summary.json")):
    s = json.loads(summary.read_text())
    stages = json.loads((summary.parent / "stages.json").read_text())
    minutes = sum(v["seconds"] for v in stages.values()) / 60
    p = s.get("paired", {})
    seed = summary.parents[2].name.removeprefix("seed")
    fresh = root / f"seed{seed}.fresh_clone_s"
    fresh_min = f"{int(fresh.read_text()) / 60:.1f}" if fresh.is_file() else "–"
    print(f"| {seed} | {minutes:.1f} | {fresh_min} | {s['bc_success']:.3f} | {s['residual_success']:.3f} | "
          f"{p.get('gained')} / {p.get('lost')}, p = {p.get('p_value', float('nan')):.2g} |")
PY
