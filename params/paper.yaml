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
  action_target:                # paper and reference: the executed (noisy) action
    block: executed
    hook: executed
  exploration:
    steps: 20000        # the paper counts the first 20k steps
rl:
  tasks:                    # every method on every task at the same budget (the paper's grid)
    block_collect:
      method_budgets:
        reskill_no_residual: {env_steps_factor: 1, checkpoint_every: null}
    slippery_push:
      method_budgets:
        reskill: {env_steps_factor: 1, checkpoint_every: null}
        reskill_no_residual: {env_steps_factor: 1, checkpoint_every: null}
    table_cleanup:
      methods: null
      method_budgets:
        reskill: {env_steps_factor: 1, checkpoint_every: null}
    pyramid_stack:
      methods: null
    complex_hook:
      method_budgets:
        reskill: {env_steps_factor: 1, checkpoint_every: null}
        parrot: {env_steps_factor: 1, checkpoint_every: null}
  seeds: [0, 1, 2, 3, 4]    # the paper's 5 seeds
  method_seeds:             # every method at the paper's 5 seeds (the default scale: 1 for these)
    ppo: [0, 1, 2, 3, 4]
    sac: [0, 1, 2, 3, 4]
    bc_finetune: [0, 1, 2, 3, 4]
    reskill_no_prior: [0, 1, 2, 3, 4]
    reskill_sac: [0, 1, 2, 3, 4]
    spirl: [0, 1, 2, 3, 4]
    parrot: [0, 1, 2, 3, 4]
    hac: [0, 1, 2, 3, 4]
  env_steps: 3000000        # the reference runs ~24M; meant for a cluster (RAY_ADDRESS)
  task_steps_per_iteration: 30000   # the reference: 15 workers x 200 skills x 10 steps
  num_env_runners: 3
  time_aware: false         # the paper's and reference's inputs: the state alone
  hac:
    updates_per_step: 0.36  # HAC: 40 updates per level per episode (100 task steps + 10 decisions)
report:
  baseline_episodes: 500
