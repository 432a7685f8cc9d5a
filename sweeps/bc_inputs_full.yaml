# BC input ablation on Pick: BC from images + full state (robot state and the cube's position), three BC seeds on one set of demos
# (the quickstart spec's seed-0 demos; the paper: proprioception helps BC on the UR5 tasks, not on Adroit).
# The three specs bc_inputs_{robot,none,full}.yaml differ only in `bc.data.inputs`; each has its own --out.
#   rrlfd sweep sweeps/bc_inputs_full.yaml --out runs/bc-inputs-full && rrlfd results runs/bc-inputs-full
name: bc-inputs-full
tasks: [pick]
seeds: [0, 1, 2]
eval_episodes: 200
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100, bc.image-size: 64, bc.data.inputs: full}
methods: {}
per_task:
  pick: {data: runs/pick/data/pick/seed0/demos.h5}
