"""RLlib Algorithms and their configs: PPO (both levels of ``reskill``, the flat PPO baselines),
SAC (the off-policy methods, with a PPO learner group beside it for ``reskill_sac``) and HAC."""
