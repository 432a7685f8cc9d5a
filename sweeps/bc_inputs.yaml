# The BC input ablation on Pick and Door (the paper: proprioception helps BC on the UR5 tasks, not on
# Adroit): beside each task and seed's default base (images + robot state), BC from images only
# (`bc.data.inputs: none`) and from images + the full state (`full`: the robot state with the cube's
# position on Pick, Adroit's `full_state` on Door), on the same demos. The demos and default bases are
# sweeps/seven_tasks.yaml's: `--out` the same directory and they are shared. Door's from 5 demos (BC 73.5 %
# on seed 0; from 100 it is 99.5 %, where no input can show a difference): its images + robot state base is
# sweeps/bc_demos.yaml's 5-demo cell.
#   rrlfd sweep sweeps/bc_inputs.yaml --out runs/seven && rrlfd results runs/seven
name: bc-inputs
tasks: [pick, door]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
bc_grid: {bc.data.inputs: [none, full]}
methods: {}
per_task:
  door:
    collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/door-v0.pickle}
    bc_grid: {bc.data.max-episodes: [5], bc.data.inputs: [none, full]}
