# Smoke scale: the whole pipeline end to end in minutes; used by the tests and CI.
# Overlay over params.yaml: only keys that params.yaml has.
run:
  seed: 0
collect:
  datasets:
    block:
      episodes: 200
    hook:
      episodes: 100
  episodes_per_shard: 50
skills:
  epochs: 10
  flow_hidden: 128
  val_windows: 1000
  torch_threads: 1   # the tests may run other work beside the smoke pipeline
  exploration:
    steps: 300
  figure:
    method: pca
    points: 200
bc:
  epochs: 2
rl:
  tasks:               # the default's longer method budgets at 2x the task's, not 10x
    block_collect:
      method_budgets:
        reskill_no_residual: {env_steps_factor: 2}
    slippery_push:
      method_budgets:
        reskill: {env_steps_factor: 2}
        reskill_no_residual: {env_steps_factor: 2}
    table_cleanup:
      method_budgets:
        reskill: {env_steps_factor: 2}
    complex_hook:
      method_budgets:
        reskill: {env_steps_factor: 2}
        parrot: {env_steps_factor: 2}
  seeds: [0]
  env_steps: 600
  task_steps_per_iteration: 300
  checkpoint_every: 1
  reuse_trial_processes: true  # two-iteration trials: start-up is most of their time
  high:
    minibatch_size: 16
    num_epochs: 2
  residual:
    minibatch_size: 100
    num_epochs: 2
  ppo:
    minibatch_size: 100
    num_epochs: 2
  bc_finetune:
    minibatch_size: 100
    num_epochs: 2
  sac:
    batch_size: 32
    hidden: [32, 32]
    learning_starts: 100
  reskill_sac:
    batch_size: 32
    hidden: [32, 32]
    learning_starts: 100
  spirl:
    batch_size: 32
    hidden: [32, 32]
    learning_starts: 100
  parrot:
    batch_size: 32
    hidden: [32, 32]
    learning_starts: 100
  hac:
    batch_size: 32
    hidden: [32, 32]
    learning_starts: 200
  evaluation:
    episodes: 2
    drift_states: 2
exploration:
  steps: 200
  seeds: [0, 1]
  figure_episodes: 1
report:
  baseline_episodes: 10
