# BC against the number of demos on all seven tasks (the paper's BC figure; the issue on all seven tasks asks
# for at least three demo counts per task): 25, 50 and the default 100 demos per seed, three seeds, on the
# demos and default bases of sweeps/seven_tasks.yaml (`--out` the same directory and they are shared).
#   rrlfd sweep sweeps/bc_demos.yaml --out runs/seven && rrlfd results runs/seven
name: bc-demos
tasks: [pick, bowl, push, door, hammer, pen, relocate]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
bc_grid: {bc.data.max-episodes: [25, 50]}
methods: {}
per_task:
  bowl: {collect: {image-size: 84}}  # BC 15 % at 64 px with 100 demos (seed 0)
  push: {collect: {image-size: 84}}  # BC 8 % at 64 px with 100 demos (seed 0, twice), 42 % at 84 px
  door:  # 25 expert demos already give BC 100 % (seed 0), 25 human demos 0 %: fewer expert demos
    collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/door-v0.pickle}
    bc_grid: {bc.data.max-episodes: [5, 10, 25, 50]}
  hammer:  # 100 demos give BC 100 % (seed 0): Door's counts
    collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/hammer-v0.pickle}
    bc_grid: {bc.data.max-episodes: [5, 10, 25]}
  pen: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/pen-v0.pickle}}
  relocate: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/relocate-v0.pickle}}
