# Which BC checkpoint is the base: the lowest validation loss (the original's, every other spec's) against
# the most successes in 20 rollouts after each epoch (`bc.select-by: success`, seeds 9000 on, apart from
# the 200 held-out states), on the seven tasks' own demos and training runs: the default bases are
# sweeps/seven_tasks.yaml's cells (`--out` the same directory and they are shared), and with the same seed
# a base of this spec trains the same networks epoch by epoch, choosing among them otherwise. Hammer's
# 100-demo seed-1 base of seven_tasks.yaml fits its demos best of any and succeeds on none of the 200
# states, while its own epoch 1 solved 16 of 20 rollouts (docs/results.md).
#   rrlfd sweep sweeps/bc_select.yaml --out runs/seven && rrlfd results runs/seven --spec sweeps/bc_select.yaml
name: bc-select
tasks: [pick, bowl, push, door, hammer, pen, relocate]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
bc_grid: {bc.select-by: [success]}
methods: {}
per_task:
  bowl: {collect: {image-size: 84}}
  push: {collect: {image-size: 84}}
  door: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/door-v0.pickle}}
  hammer: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/hammer-v0.pickle}}
  pen: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/pen-v0.pickle}}
  relocate: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/relocate-v0.pickle}}
