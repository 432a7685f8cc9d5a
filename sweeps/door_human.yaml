# Door from the 25 human demos of hand_dapg, as the paper trained its Door base (`rrlfd ingest hand-dapg`
# makes the dataset once, rendered at 84 px, for every seed): BC and the residual with the paper's inputs
# (TD3 as in sweeps/seven_tasks.yaml, and DMPO), three seeds. From the DAPG expert's demos BC solves
# 99.5-100 % of the states with 25 or 100 demos (seed 0), leaving a residual nothing to gain. Its own
# directory: its Door cells are named as sweeps/door.yaml's, which use the DAPG expert.
#   rrlfd sweep sweeps/door_human.yaml --out runs/door-human && rrlfd results runs/door-human
name: door-human
tasks: [door]
seeds: [0, 1, 2]
eval_episodes: 200
bc: {preset: cpu, bc.epochs: 12}
methods:
  td3-fast:  # as sweeps/seven_tasks.yaml's residual
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
  residual:
    method: residual
    preset: fast
    budgets: [12500, 25000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
per_task:
  door: {ingest: {ingester: hand-dapg, source: ../shared/data/adroit/door-v0_demos.pickle, image-size: 84}}
