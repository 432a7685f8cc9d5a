# The residual's learners of sweeps/learners.yaml on one Push and one Door base (seed 1: seed 0's runs were
# lost with a machine), the bases of sweeps/seven_tasks.yaml (`--out` the same directory and they are
# shared, td3-fast's cells too); Door on its 5-demo base (BC 73.5 % on seed 0; 99.5 % from 100 demos).
#   rrlfd sweep sweeps/learners_push_door.yaml --out runs/seven && rrlfd results runs/seven --against dmpo-fast
name: learners-push-door
tasks: [push, door]
seeds: [1]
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
per_task:
  push: {collect: {image-size: 84}}  # BC 8 % at 64 px with 100 demos (seed 0, twice), 42 % at 84 px
  door:
    collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/door-v0.pickle}
    bc_grid: {bc.data.max-episodes: [5]}
    bases: grid
