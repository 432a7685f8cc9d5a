# The paper's claim on all seven tasks (issue: all seven tasks measured): BC and the residual with the
# paper's inputs (BC features + robot state) on Pick, Bowl, Push, Door, Hammer, Pen and Relocate, three
# seeds each, at the quickstart's settings: 100 expert demos per seed (Adroit: the DAPG experts of
# hand_dapg, `../shared/data/adroit/`; Door and Hammer also 5: from 100 BC leaves no room), 64 px UR5
# depth (Bowl and Push 84 px: at 64 px their BC fell below the band) / 84 px Adroit RGB, 12 BC epochs, the quickstart's
# TD3 `fast` learner on 8 envs, evaluated at 10k-100k frames (the cells of sweeps/learners_push_door.yaml's
# td3-fast on seed 0), 200 held-out states. Estimated 20 hours to 50k on a 2-core machine, 25 to 100k;
# resumable, so the table to 50k first, then the whole spec resumes each run to 100k:
#   rrlfd sweep sweeps/seven_tasks.yaml --out runs/seven --max-frames 50000 && rrlfd results runs/seven --spec sweeps/seven_tasks.yaml --claims-on td3-fast
name: seven-tasks
tasks: [pick, bowl, push, door, hammer, pen, relocate]
seeds: [0, 1, 2]
eval_episodes: 200
demos_per_seed: true
collect: {episodes: 100, image-size: 64, viewpoints: 5, camera: workspace}
bc: {preset: cpu, bc.epochs: 12, bc.data.max-episodes: 100}
methods:
  td3-fast:
    method: residual
    preset: fast
    budgets: [10000, 25000, 50000, 100000]
    options: {learner: td3, residual.visible-state: robot, residual.base-features: true, num-envs: 8}
# Adroit: its own camera (`vil_camera`) at 84 px, one view, the DAPG expert (a task's null drops a flag).
per_task:
  bowl: {collect: {image-size: 84}}  # BC 15 % at 64 px with 100 demos (seed 0)
  push: {collect: {image-size: 84}}  # BC 8 % at 64 px with 100 demos (seed 0, twice), 42 % at 84 px
  door:  # BC 99.5 % from 100 demos, 73.5 % from 5 (seed 0): the residual on both (sweeps/strengths.yaml's cells)
    collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/door-v0.pickle}
    bc_grid: {bc.data.max-episodes: [5]}
    bases: all
  hammer:  # BC 100 % from 100 demos (seed 0): the residual on the 5-demo base alone
    collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/hammer-v0.pickle}
    bc_grid: {bc.data.max-episodes: [5]}
    bases: grid
  pen: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/pen-v0.pickle}}
  relocate: {collect: {image-size: 84, viewpoints: null, camera: null, expert: ../shared/data/adroit/relocate-v0.pickle}}
