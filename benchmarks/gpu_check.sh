#!/usr/bin/env bash
# The GPU path end to end, where a GPU exists (a few minutes): the CUDA tests, DMPO updates on the GPU, and
# short residual runs (DMPO and TD3) with the learner (bf16) and the BC inference on the GPU against the CPU's.
# Usage: benchmarks/gpu_check.sh [OUT_DIR]   (from the repository root, after `make install-dev`: it runs pytest)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
RRLFD=${RRLFD:-.venv/bin/rrlfd}
OUT=${1:-/tmp/rrlfd_gpu_check}
export MUJOCO_GL=${MUJOCO_GL:-egl}

if ! $PY -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)"; then
  echo "no CUDA device: nothing to check here (the CPU suite covers the device-agnostic code)."
  exit 0
fi
$PY -c "import torch; print('GPU:', torch.cuda.get_device_name(0), '| torch', torch.__version__)"
nproc | xargs echo "CPU cores:"

echo "== CUDA tests"
$PY -m pytest -q tests/rl/test_gpu.py

echo "== DMPO learner updates (batch 256)"
$PY benchmarks/dmpo_update_speed.py --device cuda --updates 20 --repeats 3

echo "== a small BC base (Pick, 64 px) and a residual run on it, CPU learner vs GPU learner"
mkdir -p "$OUT"
[ -f "$OUT/demos.h5" ] || $RRLFD collect --task pick --episodes 4 --out "$OUT/demos.h5" --image-size 64 --camera workspace
[ -d "$OUT/bc" ] || $RRLFD train-bc --data "$OUT/demos.h5" --out "$OUT/bc" --preset tiny --no-progress
for learner in dmpo td3; do
  for device in cpu cuda; do
    run="$OUT/residual_${learner}_$device"
    rm -rf "$run"
    $RRLFD train-residual --bc "$OUT/bc" --out "$run" --preset fast --learner "$learner" --frames 4000 \
      --num-envs 8 --device "$device" --residual.eval-every 1000000 --residual.eval-episodes 8 \
      --residual.no-eval-at-start --no-progress $([ "$device" = cuda ] && echo "--$learner.use-bf16") \
      | $PY -c "import json, sys; s = json.loads(sys.stdin.read().splitlines()[-1]); print('$learner $device', {k: s[k] for k in ('train_frames_per_s', 'learner_steps', 'final_success', 'num_envs')})"
  done
done
