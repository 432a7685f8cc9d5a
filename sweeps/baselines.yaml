# The paper's baselines beside BC and the residual, on Pick at three seeds: RL from scratch from the full
# state and from images, and fine-tuning the BC policy with its encoder frozen and in full (the dense reward
# and the input ablations: sweeps/ablations.yaml). The demos and BC bases are
# the quickstart spec's (the same `collect` and `bc` flags): `--out` the same directory and they are reused,
# so the table has the residual of sweeps/quickstart.yaml beside these.
#   rrlfd sweep sweeps/baselines.yaml --out runs/pick && rrlfd results runs/pick
# Budgets are what the 2-core machine affords (benchmarks/baselines.md): the residual's 25k frames for the
# methods on flat inputs, 10k for those whose learner runs a conv net.
name: baselines
tasks: [pick]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  scratch-state:
    method: scratch-state
    preset: fast
    budgets: [12500, 25000]
    options: {num-envs: 8}
  finetune-frozen:
    method: finetune-frozen
    preset: fast
    budgets: [12500, 25000]
    options: {num-envs: 8}
  # A conv net runs on every learner batch (0.25 s at 64 frames of 64 px, 0.96 s at 256; AMD, 2 threads):
  # batches of 64 and one learner step per 8 frames, for 10k frames.
  scratch-image:
    method: scratch-image
    preset: fast
    budgets: [10000]
    options: {num-envs: 8, dmpo.batch-size: 64, dmpo.samples-per-insert: 8.0}
  finetune-full:
    method: finetune-full
    preset: fast
    budgets: [10000]
    options: {num-envs: 8, dmpo.batch-size: 64, dmpo.samples-per-insert: 8.0}
