# The residual's learners on the quickstart's bases (benchmarks/residual_learners.md): DMPO and TD3 at the
# `fast` preset, and DMPO at the `cpu` preset (the paper's networks), each at 12.5k and 25k frames.
# The data and BC cells are the quickstart spec's: `--out` the same directory and they are reused.
#   rrlfd sweep sweeps/learners.yaml --out runs/pick && rrlfd results runs/pick
name: learners
tasks: [pick]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  residual:
    method: residual
    preset: fast
    budgets: [12500, 25000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
  residual-td3:
    method: residual
    preset: fast
    budgets: [12500, 25000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
  residual-paper-nets:
    method: residual
    preset: cpu
    budgets: [12500, 25000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
