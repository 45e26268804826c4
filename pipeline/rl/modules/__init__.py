"""RLModules: the PPO levels' Gaussian policies with their value functions (``ppo``) and the SAC
modules of the off-policy methods (``sac``)."""
