# Bowl, the one task of sweeps/seven_tasks.yaml where the residual with the paper's inputs has not beaten its
# base over seeds 0-2 (69 / 51 states pooled, p = 0.12: seed 1 gained 43 / 20, seed 2 lost 8 / 20): two more
# seeds with exactly that spec's Bowl settings (its cells' commands, so the two specs share a directory and
# `rrlfd results DIR --spec sweeps/seven_tasks.yaml sweeps/bowl_seeds.yaml` pools five seeds).
#   rrlfd sweep sweeps/bowl_seeds.yaml --out runs/seven --max-frames 50000
name: bowl-seeds
tasks: [bowl]
seeds: [3, 4]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 84, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  td3-fast:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
