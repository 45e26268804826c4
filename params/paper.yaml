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
