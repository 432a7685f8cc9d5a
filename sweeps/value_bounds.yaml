# TD3 `fast` with its TD target clipped to [0, 1] (`--td3.vmin 0 --td3.vmax 1`: the values DMPO's critic can
# hold; on sparse 0/1 success rewards with the episode ending at success every return lies there) beside
# sweeps/seven_tasks.yaml's td3-fast on the same UR5 bases (`--out` the same directory, so the bases are
# shared). On Bowl seed 2 td3-fast's mean Q fell below 0 and it lost to its base; clipped, it gained at 25k
# (21.5 %) and fell back at 50k (13.0 %; sweeps/bowl_levers.yaml, docs/results.md). With Q near 0, TD3+BC's
# α/mean|Q| grows large and the early residual with it (Push seed 2: 1.5 % at 10k against td3-fast's 16.5 %),
# so td3-fast-bounded-floor also takes that normaliser as at least 0.1 (`--td3.bc-q-floor`; α/0.1 = 1).
# Head to head, state by state:
#   rrlfd sweep sweeps/value_bounds.yaml --out runs/seven --max-frames 50000
#   rrlfd results runs/seven --spec sweeps/seven_tasks.yaml sweeps/value_bounds.yaml --against td3-fast
name: value-bounds
tasks: [push, bowl, pick]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  td3-fast-bounded:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8, td3.vmin: 0.0, td3.vmax: 1.0}
  td3-fast-bounded-floor:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8, td3.vmin: 0.0, td3.vmax: 1.0, td3.bc-q-floor: 0.1}
per_task:
  bowl: {collect: {image-size: 84}}  # as sweeps/seven_tasks.yaml
  push: {collect: {image-size: 84}}
