"""Learning algorithms: GAE for one or two value heads (pure functions) and the PPO update."""

from curiofly.algos.gae import Advantages, combined_advantage, compute_advantages, gae, td_errors

__all__ = ["Advantages", "combined_advantage", "compute_advantages", "gae", "td_errors"]
