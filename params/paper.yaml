# Paper scale: the budgets of Rana et al. (CoRL 2022); meant for a Ray cluster (RAY_ADDRESS).
# Overlay over params.yaml: only keys that params.yaml has.
run:
  seed: 0
collect:
  datasets:
    block:
      episodes: 40000   # the paper: 40k trajectories per data set
    hook:
      episodes: 40000
skills:
  epochs: 200           # the paper / reference code
  lr: 1.0e-4            # the paper (Adam, batch 128)
  prior_lr: 1.0e-4
  windows_per_trajectory: 1     # reference: one random window per trajectory per epoch
  exploration:
    steps: 20000        # the paper counts the first 20k steps
