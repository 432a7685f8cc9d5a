# `rrlfd quickstart` (preset cpu) on Pick at three seeds: the README's and docs/results.md's quickstart table.
# Each seed records its own demos (reset seeds 100000·seed on), trains its BC base and the residual on it:
# `residual-td3-full-state` is the quickstart since late 2026-12-20 (TD3 `fast`, 50k frames, the original's
# full-state residual), `residual-td3` the one before it (the paper's inputs), `residual` the one before that
# (DMPO `fast`, 25k frames); learners.yaml's td3-fast is residual-td3's learner and inputs, evaluated 10k-100k.
#   rrlfd sweep sweeps/quickstart.yaml --out runs/pick && rrlfd results runs/pick
name: quickstart
tasks: [pick]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  residual-td3-full-state:
    method: residual
    preset: fast
    budgets: [50000]
    options: {learner: td3, residual.visible-state: full, residual.base-features: false, num-envs: 8}
  residual-td3:
    method: residual
    preset: fast
    budgets: [50000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
  residual:
    method: residual
    preset: fast
    budgets: [12500, 25000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
