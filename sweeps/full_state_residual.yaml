# The full-state residual beside the paper's inputs on the UR5 tasks (the issue on all seven tasks): the
# residual that also sees the object positions (privileged, `residual.visible-state: full`), on the demos
# and BC bases of sweeps/seven_tasks.yaml (`--out` the same directory and they are shared), with its learner
# and budgets.
#   rrlfd sweep sweeps/full_state_residual.yaml --out runs/seven && rrlfd results runs/seven
name: full-state-residual
tasks: [pick, bowl, push]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  residual-full-state:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, residual.visible-state: full, residual.base-features: true, num-envs: 8}
per_task:
  bowl: {collect: {image-size: 84}}  # BC 15 % at 64 px with 100 demos (seed 0)
  push: {collect: {image-size: 84}}  # BC 8 % at 64 px with 100 demos (seed 0, twice), 42 % at 84 px
