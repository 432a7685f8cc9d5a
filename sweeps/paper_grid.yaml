# The paper's grid over the residual scale c and DMPO's initial std σ, each over {0.01, 0.033, 0.1, 0.33, 1}
# (25 variants), on the quickstart's Pick bases; `rrlfd results` draws the c × σ heat map.
# 25 variants x 3 seeds x 25k frames: about 3 days on a 2-core machine; fewer seeds or `--slots` on more cores.
#   rrlfd sweep sweeps/paper_grid.yaml --out runs/pick && rrlfd results runs/pick
name: paper_grid
tasks: [pick]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  residual-grid:
    method: residual
    preset: fast
    budgets: [25000]
    options: {residual.visible-state: robot, residual.base-features: true, num-envs: 8}
    grid:
      c: [0.01, 0.033, 0.1, 0.33, 1.0]
      dmpo.policy-init-std: [0.01, 0.033, 0.1, 0.33, 1.0]
