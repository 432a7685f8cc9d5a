# The residual learners' series (benchmarks/residual_learners.md): every base × learner, run stage by stage.
# Bases are BC runs under BASES_ROOT (benchmarks/quickstart_seeds.sh ROOT 0 1 2 makes the Pick ones).
# Lines: `base NAME PATH` (relative to BASES_ROOT), `learner NAME FLAGS...`, `stages FRAMES...`, `common FLAGS...`.
stages 25000 100000
common --num-envs 8 --residual.eval-frames 10000 25000 50000 100000 --residual.no-eval-at-start --residual.checkpoint-every 5000 --no-progress
base pick-s0 seed0/runs/quickstart/bc
base pick-s1 seed1/runs/quickstart/bc
base pick-s2 seed2/runs/quickstart/bc
# Push and Door: in BASES_ROOT/push-s0, `rrlfd quickstart --task push --seed 0`; in BASES_ROOT/door-s0,
# `rrlfd quickstart --task door --expert PATH/door-v0.pickle --seed 0` (a base missing is skipped).
base push-s0 push-s0/runs/quickstart/bc
base door-s0 door-s0/runs/quickstart/bc
learner td3-fast --preset fast --learner td3
learner dmpo-fast --preset fast --learner dmpo
learner dmpo-paper --preset cpu --learner dmpo
