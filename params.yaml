# Every tunable number of the pipeline, at the default (laptop) scale: `make run` finishes on a
# 2-core machine. params/smoke.yaml and params/paper.yaml are overlays over this file; `scale`
# picks one (`make run SCALE=smoke` sets it). Validated by pipeline/config.py: an unknown key or
# an out-of-range value stops the stage before any work starts.
scale: default

run:
  seed: 0
  num_cpus: null        # embedded Ray cluster size; null = every CPU of this machine

envs:                   # the six MuJoCo Fetch tasks (pipeline/envs); defaults: REFERENCE.md
  block_collect:        # push + pick-and-place data: one 5 cm cube, random block and goal
    max_episode_steps: 50
    n_substeps: 20      # x 0.002 s = 25 Hz
    distance_threshold: 0.03      # success: block xy within 3 cm of the goal
    block_half_size: 0.025
    block_mass: 2.0
    obj_range: 0.15     # block xy within this of the gripper start (Fetch)
    target_range: 0.15  # goal xy within this of the gripper start, on the table
    min_block_gripper_distance: 0.1
    min_goal_block_distance: 0.05 # no episodes solved at reset (the reference allows them)
  slippery_push:        # fixed goal, every geom's friction lowered, fingers locked
    max_episode_steps: 100        # paper and reference registration: 100; reference RL config: 50
    goal_offset: [0.0, 0.0]       # fixed goal = gripper start xy + this
    sliding_friction: 0.25        # MuJoCo default 1.0
    torsional_friction: 0.005
    rolling_friction: 0.0001
  table_cleanup:        # put the block into a rigid tray (binary reward; the reference shapes it)
    tray_offset: [0.0, 0.12]      # tray centre = gripper start xy + this
    tray_base_half_size: 0.12     # base 0.24 x 0.24 x 0.016 m
    tray_base_half_height: 0.008
    wall_distance: 0.14           # side boards' centres from the tray centre
    wall_half_length: 0.035
    wall_tilt: 0.84               # outward lean of the boards (rad): rim ~6 cm above the table
    height_tolerance: 0.01
  pyramid_stack:        # red 5 cm cube (mass 2) onto a blue 7 cm cube (mass 10)
    n_substeps: 50      # reference: 50 substeps (10 Hz) for this task; 20 elsewhere
    distance_threshold: 0.04
    blue_half_size: 0.035
    blue_mass: 10.0
    height_tolerance: 0.01
    min_blocks_distance: 0.12
  hook_collect:         # hook data (Silver et al. 2018 scene): pull an out-of-reach block
    max_episode_steps: 100
    distance_threshold: 0.05
    goal_xy: [1.65, 0.75]
    goal_noise: 0.05
    object_x_range: [1.75, 1.9]
    object_y_range: [0.7, 0.8]
    min_object_goal_distance: 0.1
    block_mass: 2.0
  complex_hook:         # unseen procedural objects + rigid bumps (generated, seeded)
    max_episode_steps: 100
    distance_threshold: 0.05
    object_set: train             # train | held_out (disjoint sets from scene_seed): RL trains on train,
                                  # rl.tasks.complex_hook.evaluate_on adds held_out
    n_objects: 24                 # scenes (object + its bumps) per set
    scene_seed: 0
    object_size_range: [0.02, 0.04]   # half-extent of each primitive (m)
    object_mass_range: [0.5, 10.0]    # kg
    object_friction_range: [0.4, 1.2]
    bumps_range: [8, 9]               # bumps per scene (reference: 8-9)
    bump_half_height_range: [0.002, 0.005]   # reference: half-heights up to 5 mm
    bump_half_size_range: [0.01, 0.03]

noise:                  # Perlin noise on the controllers' actions (pipeline/noise.py)
  octaves: 2
  period: 20.0          # env steps per period of the slowest octave
  amplitude: 0.2        # peak |noise| in action units (chosen by benchmarks/noise_diversity.py)
  persistence: 0.5
  random_phase: true
  channels: [true, true, true, false]   # x, y, z noisy; gripper not
  # reference code: octaves 3, period 1000, amplitude 0.5, random_phase false (a tiny drift)

collect:                # collection stage (pipeline/collect.py, dvc stage collect@<dataset>)
  datasets:
    block:
      env: ReSkill/BlockCollect-v0
      controllers: {push: 1.0, pick_and_place: 1.0}   # relative weights per episode
      episodes: 4000
      carry_height: [0.03, 0.03]  # pick_and_place's carry above the table (m), drawn per
                                  # episode; paper: <= 3 cm; reference: 10 cm above the goal
    hook:
      env: ReSkill/HookCollect-v0
      controllers: {hook: 1.0}
      episodes: 2000
  horizon: 10           # keep a trajectory only if it is longer than this (skill horizon H)
  keep_failed: true     # keep unsuccessful trajectories (flagged success = false)
  steps_after_success: 20  # steps recorded past the first success (0: stop there; null: to the
                           # time limit); success is judged at the last step, at rest
  episodes_per_shard: 1000
  episodes_per_task: 5  # scheduling granularity; does not change the data
  num_actors: null      # null = one actor per CPU of the Ray cluster

skills:                 # skill model: VAE embedding + conditional real NVP prior (pipeline/skills)
  horizon: 10           # skill horizon H (paper and reference: 10)
  latent_dim: 4
  encoder_lstm_hidden: 128
  encoder_mlp: [64, 32]         # MLP on the final LSTM state, then a 2 x latent head
  decoder_mlp: [32, 64, 128]    # closed-loop decoder on (s_t, z): the encoder's MLP mirrored
  activation: leaky_relu        # paper: ReLU; reference code: LeakyReLU
  batch_norm: true
  beta: 1.0e-4          # KL weight; paper: beta in [0, 1] (no value); reference code: 1e-8
  action_target:        # per data set, the action learnt at each noisy state (docs/decisions.md#action-target):
    block: controller   # the controller's own, before the noise (BlockCollect 0.90 against 0.63)
    hook: executed      # controller + noise, the paper's and reference's (ComplexHook 0.30 against 0.12)
  flow_layers: 4        # affine coupling layers, alternating halves
  flow_hidden: 512      # scale / shift nets: 2 hidden layers x 512
  flow_hidden_layers: 2
  flow_scale_clamp: 3.0 # soft clamp of the log-scales (flow and Gaussian prior)
  gaussian_prior_hidden: [128, 128, 128, 128, 128, 128, 128]  # SPiRL's Gaussian p(z | s) beside the flow (SPiRL's "6 layers" = 7 hidden)
  gaussian_prior_loss: nll  # nll of the detached z (SPiRL's default) | kl: KL(sg(q) || p) (its alternative)
  action_prior_hidden: 128  # PaRRot's single-step flow p(a | s) beside the skill flow (method parrot)
  action_prior_steps_per_window: 1  # (s, a) pairs it fits per window and batch (H = every step: 1.4x the stage's training time)
  lr: 1.0e-3            # Adam; paper and reference: 1e-4 (measured worse at this budget, docs/decisions.md#skills-lr)
  prior_lr: 1.0e-3      # paper: 1e-4; reference code: 1e-3 with exponential decay
  prior_lr_decay: 1.0   # per-epoch factor (1 = none)
  batch_size: 128       # paper and reference
  epochs: 40            # paper / reference: 200 (params/paper.yaml)
  windows_per_trajectory: 4     # random windows per training trajectory per epoch (reference: 1)
  val_fraction: 0.1     # share of trajectories held out (the split is by trajectory)
  val_windows: 5000
  normalize_observations: true  # reference code: none
  torch_threads: 2      # 1.5x faster than 1 on an idle 2-core machine (DVC runs the stages one at a time),
                        # ~7x slower on a busy one: set 1 to train beside other jobs (benchmarks/skills_throughput.py)
  exploration:          # Table 1 of the paper: share of env steps that move a task object
    steps: 10000        # per strategy (paper: the first 20k steps of training)
    threshold: 0.001    # m of object displacement in one step that counts as "moved"
    envs:
      block: [ReSkill/SlipperyPush-v0, ReSkill/TableCleanup-v0, ReSkill/PyramidStack-v0]
      hook: [ReSkill/ComplexHook-v0]
    objects:            # observation slices (pipeline/envs/layout.py) of the task objects
      block: [object_pos]
      hook: [object_pos, hook_pos]
  figure:               # skill-space figure (paper Figure 4)
    method: tsne        # tsne | pca
    points: 500         # per group
    states: 3           # single states whose prior samples get their own colour

bc:                     # BC policy per data set for bc_finetune (pipeline/bc/train.py; dvc stage bc@<name>)
  hidden: [64, 64]      # the policy's mean MLP (tanh); = rl.bc_finetune.hidden
  epochs: 20
  lr: 1.0e-3
  batch_size: 256
  val_fraction: 0.1     # share of trajectories held out; the best validation epoch is kept

rl:                     # hierarchical ReSkill agent on RLlib (pipeline/rl; dvc stage rl@<task>)
  tasks:                # rl@<name>: downstream env + the data set whose skill model it uses
                        # (+ `methods`: it runs only those of rl.methods listed; default all)
    block_collect:      # sanity check (the ladder): the skills' own env, the ReSkill methods only
      env: ReSkill/BlockCollect-v0
      skills: block
      methods: [reskill, reskill_no_residual]  # the ladder's two rungs (reskill_no_prior: +4.5 min of make run)
      method_budgets:   # the no-residual rung: 0.79 at 60k, 0.89 at 180k (docs/decisions.md#method-budgets)
        reskill_no_residual: {env_steps_factor: 3, checkpoint_every: 15}
    slippery_push:
      env: ReSkill/SlipperyPush-v0
      skills: block
      method_budgets:   # a method's own budget: x rl.env_steps, evaluations every checkpoint_every iterations past the task's (docs/decisions.md#method-budgets)
        reskill: {env_steps_factor: 8.333333, checkpoint_every: 50}              # 500k: both rungs at 0.8, above the push controller from 400k
        reskill_no_residual: {env_steps_factor: 8.333333, checkpoint_every: 50}  # claim (e) compares the two at 500k
    table_cleanup:
      env: ReSkill/TableCleanup-v0
      skills: block
      methods: [reskill, reskill_no_prior, reskill_no_residual, reskill_sac, spirl, parrot, bc_finetune]  # the flat methods fail on slippery_push and complex_hook: -3.5 min
      method_budgets:
        reskill: {env_steps_factor: 11.666667, checkpoint_every: 50}  # 700k: 2 of 3 seeds above the pick-and-place controller from 700k
    pyramid_stack:      # every method scores 0 at these budgets (docs/results.md#pyramidstack-why-nothing-succeeds-at-this-projects-budgets)
      env: ReSkill/PyramidStack-v0
      skills: block
      methods: [reskill, reskill_no_prior]  # claim (f); the skill baselines -12.5 min of make run, the flat ones -6 min
    complex_hook:       # trained on the train objects (envs.complex_hook.object_set), also evaluated on the held-out ones
      env: ReSkill/ComplexHook-v0
      skills: hook
      evaluate_on: {held_out: {object_set: held_out}}
      method_budgets:
        reskill: {env_steps_factor: 5, checkpoint_every: 50}  # 300k: above the hook controller on both object sets from 300k
        parrot: {env_steps_factor: 5, checkpoint_every: 50}   # claim (a) at reskill's budget: the one baseline level with it at 60k
  methods: [reskill, reskill_no_prior, reskill_no_residual, reskill_sac, spirl, parrot, hac, ppo, sac, bc_finetune]  # pipeline/rl/methods/
  seeds: [0, 1, 2]      # paper: 5 seeds (params/paper.yaml)
  method_seeds:         # a method's own seeds instead of `seeds`: the baselines, the no-prior
    ppo: [0]            # ablation and reskill_sac run one seed at the default scale so that
    sac: [0]            # `make run` ends within 3 hours on 2 cores (per 60k-step trial: sac
    bc_finetune: [0]    # ~5-6 min, reskill_sac ~9-12, spirl ~6, parrot ~4, hac ~5, a no-prior
    reskill_no_prior: [0]  # seed ~3-4, with their evaluations); params/paper.yaml runs every
    reskill_sac: [0]    # method at 5 seeds
    spirl: [0]
    parrot: [0]
    hac: [0]
  env_steps: 60000      # task env steps per trial; reference code: ~24M
  task_steps_per_iteration: 2000  # reference: 15 workers x 200 skills x 10 steps = 30k
  num_env_runners: 0    # 0 = sample in the trial's own process (fastest on 2 cores)
  num_envs_per_env_runner: 8  # envs stepped together per runner (4: 1.3-1.6x the steps/s of 1; 8: 1.15x more for reskill and ppo, docs/decisions.md#num-envs-per-env-runner)
  reuse_trial_processes: false  # true: Tune reuses trial processes (~6 s saved per trial; long trials ran out of memory, docs/decisions.md#trial-processes)
  torch_threads: 1      # per trial process (null = all cores: two trials' threads then fight)
  normalize_observations: true  # both levels see (s - mean) / std, the skill model's statistics
  time_aware: true      # append 1 - t/T to both levels' inputs (paper, reference: no; BlockCollect's no-residual rung 0.77 -> 0.83, docs/decisions.md#time-aware)
  time_limit: bootstrap # the time limit to the learners: bootstrap (a truncation, paper/reference) | terminal (needs time_aware; Pardo et al. 2018)
  high_action_limit: 3.0  # |g| clip in the flow's N(0, I) base space
  high_mean_space: base   # high level's mean: base (paper: outputs g) | latent (outputs z, mean f(z, s) in g)
  checkpoint_every: 15  # iterations; every checkpoint is evaluated (default scale: at 30k and 60k task steps)
  evaluation:
    episodes: 100       # seeded episodes per evaluation, each run deterministically (and see stochastic)
    seed: 1000000       # evaluation seeds seed .. seed + episodes - 1
    video: lowest_seed  # GIF of the final evaluation's first episode: lowest_seed (each method's lowest, the one results/videos publishes) | every_seed | none
    stochastic: final   # also sample the episodes: at the final evaluation (final) or at every one (every)
    variants_stochastic: false  # rl.tasks.<task>.evaluate_on variants (ComplexHook's held-out objects) sampled too (~2 min of make run)
    drift_states: 20    # methods with a residual: how far it moves the first skill's end positions, from this many start states (0 = off)
    batch_envs: 10      # episodes stepped side by side, each level acting for all in one forward pass (1 = one at a time)
  gate:                 # residual gate w = 1 / (1 + exp(-growth (steps - centre)))
    centre: 10000       # paper 10k steps; reference code 18k (PyramidStack 45k)
    growth: 3.0e-4      # paper 3e-4; reference code 1e-3 (PyramidStack 1.25e-4)
    from_zero: true     # rescaled to start at exactly 0 (the paper); false: raw logistic (0.047)
    workers: 1          # the gate reads task steps / workers (reference code: 15 MPI workers, each counting its own)
  high:                 # high-level PPO (paper appendix: SpinningUp PPO)
    lr: 1.0e-3          # paper 3e-4; reference code 1e-4; 1e-3 with 30 epochs learned faster (docs/decisions.md#high-lr-epochs)
    vf_lr: 1.0e-3       # paper 1e-3
    clip_param: 0.2     # paper 0.2; reference code 0.3
    gamma: 0.99
    gae_lambda: 0.97
    entropy_coeff: 0.0
    vf_loss_coeff: 1.0
    vf_clip_param: null # no clamp (SpinningUp, reference); RLlib's 10 clamps the *squared* error
    kl_coeff: 0.2       # RLlib's adaptive KL penalty (SpinningUp: early stop at KL 0.015); off, the
    kl_target: 0.01     # high level's policy collapsed in a 1M-step run (docs/decisions.md#kl-penalty)
    kl_early_stop: null # SpinningUp: stop the policy steps of an iteration past this KL (1.5 x 0.01)
    minibatch_size: 64  # ~200 decisions per iteration at H = 10
    num_epochs: 30      # passes over this level's own batch per iteration (SpinningUp: up to 80 steps)
    hidden: [64, 64]    # tanh MLPs
    log_std_init: 0.0   # state-independent log-std
    mean_init_scale: 1.0
  residual:             # residual PPO: as the high level, mean starting near zero
    lr: 3.0e-4
    vf_lr: 1.0e-3
    clip_param: 0.2
    gamma: 0.99
    gae_lambda: 0.97
    entropy_coeff: 0.0
    vf_loss_coeff: 1.0
    vf_clip_param: null # no clamp (SpinningUp, reference); RLlib's 10 clamps the *squared* error
    kl_coeff: 0.2       # off (with the high level's), SlipperyPush `reskill` fell from 0.34 to 0.21
    kl_target: 0.01     # (3 seeds, not separated; docs/decisions.md#kl-penalty)
    kl_early_stop: null
    minibatch_size: 250
    num_epochs: 10
    hidden: [64, 64]
    log_std_init: -2.5  # std 0.08; -1.0 (std 0.37) wrecked the skills once w opened (docs/decisions.md#residual-log-std)
    mean_init_scale: 0.01
    noise_correlation: null  # null: fresh noise every step (paper); rho: drawn per skill and
                             # n = rho n + sqrt(1 - rho^2) n' within it (1: held over the skill)
  sac:                  # method `sac`: flat SAC on the bare task (SAC paper's settings), no skills
    actor_lr: 3.0e-4    # RLlib's default 3e-5
    critic_lr: 3.0e-4
    alpha_lr: 3.0e-4
    gamma: 0.99
    tau: 5.0e-3
    initial_alpha: 1.0
    batch_size: 256
    hidden: [256, 256]
    q_network: concat   # Q input: concat = one MLP on [s, a] (SAC paper) | multi_stream (RLlib 2.60's default, ~1.9x the trial time)
    buffer_size: 1000000
    learning_starts: 1500
    updates_per_step: 0.05 # RLlib training_intensity = batch_size x this; SAC paper: 1 (~10-16
                           # env steps/s here, STACK.md: too slow for the default budget)
    rollout_fragment_length: 25  # env steps per sub-env between update rounds (RLlib: 1, overhead-bound)
  reskill_sac:          # method `reskill_sac`: SAC high level (pipeline/rl/methods/reskill_sac.py)
    residual_learner: ppo  # ppo: the residual trains with rl.residual's PPO settings on each
                           # iteration's fresh episodes, as in reskill (docs/decisions.md#reskill-sac-residual-learner); sac: both
                           # levels SAC (measured to wreck the skills)
    actor_lr: 3.0e-4
    critic_lr: 3.0e-4
    alpha_lr: 3.0e-4    # 0 = a fixed temperature (high_initial_alpha; target_divergence unused)
    gamma: 0.99         # per decision (high), per task step (sac residual)
    tau: 5.0e-3
    batch_size: 256     # transitions per SAC level per update
    hidden: [256, 256]
    q_network: concat   # SAC paper, SPiRL; multi_stream = RLlib's default
    buffer_size: 1000000  # RLlib env steps (H + 1 per decision with a residual), oldest episodes evicted first: 22000 keeps the last ~20k task steps
    learning_starts: 1500  # task steps
    updates_per_decision: 1.0  # each SAC update trains the SAC level(s)
    target_divergence: 5.0     # KL(pi_HL || prior) the temperature steers to (SPiRL kitchen: 5)
    high_initial_alpha: 0.1    # SPiRL: 1 (REFERENCE.md section 8)
    residual_target_entropy: null  # sac residual only, as the next four; null = -action_dim
    residual_initial_alpha: 0.01   # RLlib's 1.0: entropy bonus >> sparse reward, skills wrecked
    residual_log_std_init: -2.5    # std 0.08 and mean ~0 at the start, as rl.residual
    residual_actor_from_weight: 0.5  # residual actor waits for the gate (critic burn-in)
    residual_fixed_std: false      # true: the residual's std stays at its initial value
  parrot:               # method `parrot`: flat SAC through PaRRot's single-step action prior (pipeline/rl/methods/parrot.py)
    actor_lr: 3.0e-4    # as rl.sac
    critic_lr: 3.0e-4
    alpha_lr: 3.0e-4
    gamma: 0.99
    tau: 5.0e-3
    initial_alpha: 1.0
    batch_size: 256
    hidden: [256, 256]
    q_network: concat
    buffer_size: 1000000
    learning_starts: 1500
    updates_per_step: 0.05
    rollout_fragment_length: 25
    base_action_limit: 3.0  # |u| bound in the action prior's N(0, I) base space
  spirl:                # method `spirl`: SAC over SPiRL's Gaussian skill prior, no residual (pipeline/rl/methods/spirl.py)
    actor_lr: 3.0e-4    # SPiRL: 3e-4
    critic_lr: 3.0e-4
    alpha_lr: 3.0e-4    # 0 = a fixed temperature (high_initial_alpha)
    gamma: 0.99         # per decision
    tau: 5.0e-3
    batch_size: 256
    hidden: [256, 256]
    q_network: concat   # SPiRL's critic: an MLP on [s, a]
    buffer_size: 1000000
    learning_starts: 1500  # task steps (SPiRL: 5,000 decisions, ~50k steps: most of this budget)
    updates_per_decision: 1.0  # SPiRL: 1
    target_divergence: 5.0 # SPiRL kitchen: 5
    high_initial_alpha: 1.0  # SPiRL: 1, learned towards the target
  hac:                  # method `hac`: HAC, two goal-conditioned SAC levels, no prior (pipeline/rl/algorithms/hac.py)
    horizon: 10         # H: low-level steps per subgoal at most
    subgoal_range: [0.3, 0.3, 0.25]  # half-range (m) of the subgoal box around the gripper's start, gripper and object parts
    subgoal_threshold: 0.05  # m: gripper and object each this close to their subgoal parts
    subgoal_test_rate: 0.3   # HAC: 0.3 (tested attempts: the low level acts without noise)
    test_penalty: 10.0  # HAC: -H for a missed test subgoal (terminal)
    her_goals: 3        # hindsight goal copies per transition and level (HAC: 3)
    actor_lr: 1.0e-3    # HAC: 1e-3
    critic_lr: 1.0e-3
    alpha_lr: 3.0e-4
    initial_alpha: 0.1
    gamma: 0.98         # HAC: 0.98
    tau: 5.0e-3         # HAC: no target networks (Q bounded by a sigmoid)
    batch_size: 256     # HAC: 1024
    hidden: [64, 64, 64]  # HAC: 3 x 64
    q_network: concat   # Q input: concat = one MLP on [s, a] (HAC, SAC paper) | multi_stream (RLlib 2.60's default)
    buffer_size: 300000 # transitions per level, relabelled copies included
    learning_starts: 1000  # RLlib env steps (low steps + high decisions)
    updates_per_step: 0.1  # per RLlib env step (HAC: 40 per level per episode, ~0.36 at 100-step episodes;
                           # 0.25 learned nothing on any task at 60k and cost 2.4x the trial time)
  bc_finetune:          # method `bc_finetune`: PPO from the BC policy of the task's data set
    lr: 3.0e-4
    vf_lr: 1.0e-3
    clip_param: 0.2
    gamma: 0.99
    gae_lambda: 0.97
    entropy_coeff: 0.0
    vf_loss_coeff: 1.0
    vf_clip_param: null
    kl_coeff: 0.2
    kl_target: 0.01
    kl_early_stop: null
    minibatch_size: 250
    num_epochs: 10
    hidden: [64, 64]    # = bc.hidden (the BC policy is fine-tuned)
    log_std_init: -1.0  # std 0.37: explore around the cloned policy
    mean_init_scale: 1.0  # unused: the mean network starts from the BC weights
  ppo:                  # method `ppo`: flat PPO on the bare task (SpinningUp's settings), no skills
    lr: 3.0e-4
    vf_lr: 1.0e-3
    clip_param: 0.2
    gamma: 0.99
    gae_lambda: 0.97
    entropy_coeff: 0.0
    vf_loss_coeff: 1.0
    vf_clip_param: null
    kl_coeff: 0.2
    kl_target: 0.01
    kl_early_stop: null
    minibatch_size: 250
    num_epochs: 10
    hidden: [64, 64]
    log_std_init: -0.5  # std 0.61 (reference code's Gaussian policies)
    mean_init_scale: 1.0

exploration:            # Table 1 and Figure 6 from the agents' own untrained policies (pipeline/exploration/tables.py; dvc stage exploration)
  strategies:           # strategy: the method whose untrained policy explores that way
    skill_prior: reskill          # high level through the flow (residual gate shut at the start)
    skill_space: reskill_no_prior # high level over z
    behaviour_prior: parrot       # PaRRot's flow over single actions
    gaussian: sac                 # a flat policy
  tasks: [slippery_push, table_cleanup, pyramid_stack, complex_hook]  # the steps are spread evenly over these
  steps: 20000          # task steps per strategy and seed (paper: the first 20k steps of one training run)
  seeds: [0, 1, 2, 3, 4]  # untrained draws of the networks, each its own episodes (one seed: the order of
                          # Table 1 was not decided, docs/decisions.md#exploration-seeds)
  figure_task: slippery_push  # Figure 6 (reports/exploration.png): this task's first episodes
  figure_episodes: 4
  workers: 2            # processes the (strategy, task) jobs run in (1 = in the stage; the same numbers either way)

report:                 # report stage (pipeline/report)
  baseline_episodes: 200  # seeded episodes of the matching scripted controller per task
  baseline_seed: 0
  baseline_workers: 2   # processes the scripted baselines run in (the report stage: 2.4 -> 1.4 min in the make run)
  efficiency_pairs:     # [method, against]: task steps and wall time each needs to reach the
    - [reskill_sac, reskill]  # success both reach (pipeline/report/efficiency.py); a pair is skipped
                          # on a task that does not run both
  efficiency_min_success: 0.1  # no ratio below this matched success
  claims_suboptimal_below: 0.9  # claim (b): a scripted controller is sub-optimal when its interval is below this
  claims_fail_below: 0.1  # claim (c): SAC, PPO, HAC fail to learn when their intervals are below this
