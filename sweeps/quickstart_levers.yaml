# The levers on the quickstart (the issue on a fast residual loop: it must beat its base on three seeds):
# the paper's grid, the residual scale c and TD3's exploration σ around the quickstart's (c = 1, σ = 0.1), and
# TD3+BC's pull toward the base (α = 0.1 there; a larger α lets the residual move further). On the quickstart's
# own bases (quickstart.yaml's demos and BC), TD3 `fast` at its 50k frames, the paper's inputs. `--slots 1`
# gives every cell `rrlfd quickstart`'s two threads, so the bases and the (1.0, 0.1) cell are the quickstart's
# own; `--seeds 1` first (the strong base, where it gained nothing). Beside them the quickstart's other option,
# the original's full-state residual (the objects' positions, no BC features) with the same learner.
#   rrlfd sweep sweeps/quickstart_levers.yaml --out runs/qs --slots 1 && rrlfd results runs/qs
name: quickstart-levers
tasks: [pick]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  residual-td3-levers:
    method: residual
    preset: fast
    budgets: [50000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
    grid:
      c: [0.33, 1.0]
      td3.exploration-std: [0.1, 0.03]
  residual-td3-alpha:
    method: residual
    preset: fast
    budgets: [50000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
    grid:
      td3.bc-alpha: [0.3, 1.0]
  residual-td3-full-state:
    method: residual
    preset: fast
    budgets: [50000]
    options: {learner: td3, residual.visible-state: full, residual.base-features: false, num-envs: 8}
