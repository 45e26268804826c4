"""Learners: PPO with per-level settings and GAE (``ppo``), SAC with its costs cut and the
residual's burn-in (``sac``), and the refusal of non-finite losses both use (``faults``)."""
