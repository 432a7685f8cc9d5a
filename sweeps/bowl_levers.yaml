# Where the residual lost to its base (Bowl seed 2: BC 16.5 % -> 9.5 % at 25k, 10.5 % at 50k, more episodes
# never grasping the object; the issue on all seven tasks), one lever at a time around sweeps/seven_tasks.yaml's
# td3-fast (c = 1, exploration σ = 0.1): the paper's two, a smaller residual scale c and less exploration
# noise, on the same Bowl bases (`--out` the same directory, so the bases are shared). The third lever, the
# critic's fit (its mean Q fell below 0 on 0/1 rewards), is sweeps/value_bounds.yaml's td3-fast-bounded.
#   rrlfd sweep sweeps/bowl_levers.yaml --out runs/seven && rrlfd results runs/seven --spec sweeps/bowl_levers.yaml
name: bowl-levers
tasks: [bowl]
seeds: [2]  # the seed it lost on
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 84, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  td3-fast-c:
    method: residual
    preset: fast
    budgets: [25000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
    grid:
      c: [0.1, 0.33]
  td3-fast-sigma:
    method: residual
    preset: fast
    budgets: [25000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
    grid:
      td3.exploration-std: [0.03]
