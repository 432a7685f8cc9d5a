# The test grid: 2 tasks x 2 methods (BC, the residual) x 2 seeds at the tiny presets; minutes on 2 cores.
#   rrlfd sweep sweeps/tiny.yaml --out runs/sweep-tiny && rrlfd results runs/sweep-tiny
name: tiny
tasks: [pick, push]
seeds: [0, 1]
# Held-out episodes of every evaluation (seeds 5000, 5001, ...: the evaluation protocol's).
eval_episodes: 2
# `rrlfd collect` flags: one dataset per task, shared by every seed.
collect: {episodes: 2, image-size: 32, viewpoints: 2, camera: workspace}
# `rrlfd train-bc` flags: one BC base per task and seed (the demos' image size unless given).
bc: {preset: tiny, bc.epochs: 1}
# Optional, not used here: `bc_grid: {bc.data.max-episodes: [10, 25, 50]}` adds one BC base per point on the
# same demos beside the default one (BC against the number of demos; bases of several strengths).
# Methods beside BC, each on the BC base of its task and seed: `method` (what runs), `preset`, `budgets`
# (frames it is evaluated at; it trains to the largest), `options` (flags of every variant), `grid`
# (flag -> values: one variant per combination, e.g. the paper's `c` x `dmpo.policy-init-std`) and `bases`
# (`default`; `all`: on every `bc_grid` base too, each compared with its own base; `grid`: on those alone).
methods:
  residual:
    method: residual
    preset: tiny
    budgets: [100, 200]
# Per-task additions: `collect` / `bc` flags, `data: FILE.h5` (an existing dataset, e.g. ingested demos), or
# a `bc_grid` of its own in place of the common one (e.g. fewer demos where the task has only 25), and
# `bases` (as a method's) for every method on that task (`grid`: where the default base leaves no room).
# per_task:
#   door: {collect: {expert: ../shared/data/adroit/door-v0.pickle}}
