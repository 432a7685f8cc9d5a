# Where the residual lost to its base (one Push run: 42 % -> 22 %, the issue on all seven tasks), the levers
# of the paper's grid: the residual scale c and DMPO's initial std σ around the `fast` preset's (c = 1,
# σ = 0.1), with the paper's inputs, on sweeps/seven_tasks.yaml's Push bases (`--out` the same directory).
#   rrlfd sweep sweeps/push_levers.yaml --out runs/seven && rrlfd results runs/seven
name: push-levers
tasks: [push]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  residual-levers:
    method: residual
    preset: fast
    budgets: [12500, 25000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
    grid:
      c: [0.1, 0.33, 1.0]
      dmpo.policy-init-std: [0.01, 0.1]
per_task:
  push: {collect: {image-size: 84}}  # BC 8 % at 64 px with 100 demos (seed 0, twice), 42 % at 84 px
