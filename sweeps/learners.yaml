# The residual's learners side by side (the issue on a second residual learner; benchmarks/residual_learners.md):
# DMPO and TD3 at the `fast` preset and DMPO with the paper's networks (the `cpu` preset), the paper's inputs
# (BC features + robot state), evaluated at 10k, 25k, 50k and 100k frames on the quickstart spec's three
# Pick bases (`--out` the same directory and its demos and bases are reused), and TD3 `fast` again with its
# update in bf16 (td3-fast-bf16). Push and Door: sweeps/learners_push_door.yaml. About 5 hours with two slots
# on a 2-core machine; resumable.
#   rrlfd sweep sweeps/learners.yaml --out runs/pick && rrlfd results runs/pick --against dmpo-fast
# (`--methods dmpo-fast td3-fast --max-frames 50000` first: the two learners to 50k; the rest resumes them.)
name: learners
tasks: [pick]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  dmpo-fast:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
  td3-fast:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
  dmpo-paper-nets:
    method: residual
    preset: cpu
    budgets: [10000, 25000, 50000, 100000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
  # TD3 `fast` with its update's network passes in bf16 (`--td3.use-bf16`: for CPUs with AVX512-BF16 or AMX,
  # and GPUs), beside td3-fast on the same bases: the same learner up to rounding, faster updates.
  td3-fast-bf16:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, td3.use-bf16: true, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
