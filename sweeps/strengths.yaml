# The residual on bases of several strengths (the paper's residual-against-base figure), on Pick and Door:
# BC from 25, 50 and 100 demos per seed (sweeps/bc_demos.yaml's bases), three seeds, and the residual with the
# paper's inputs on each base, compared with its own base. The residual on the 100-demo bases is
# sweeps/seven_tasks.yaml's: `--out` the same directory and every shared cell runs once.
#   rrlfd sweep sweeps/strengths.yaml --out runs/seven && rrlfd results runs/seven --spec sweeps/strengths.yaml --claims-on td3-fast
name: strengths
tasks: [pick, door]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
bc_grid: {bc.data.max-episodes: [25, 50]}
methods:
  td3-fast:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    bases: all
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
per_task:
  door:  # 25 expert demos already give BC 100 % (seed 0), 25 human demos 0 %: fewer expert demos
    collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/door-v0.pickle}
    bc_grid: {bc.data.max-episodes: [5, 10, 25]}
