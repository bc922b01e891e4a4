"""Gymnasium ids of the tasks, registered on ``import curiofly.envs``."""

from __future__ import annotations

__all__ = ["ENV_IDS", "register_envs"]

ENV_IDS: dict[str, tuple[str, str]] = {
    "curiofly/L2FC-v0": ("curiofly.envs.gym_env:L2FCEnv", "curiofly.envs.vector_env:L2FCVectorEnv"),
    "curiofly/Hover-v0": ("curiofly.envs.gym_env:HoverEnv", "curiofly.envs.vector_env:HoverVectorEnv"),
}
"""id -> (entry point, vector entry point). No ``max_episode_steps``: the env truncates itself."""


def register_envs() -> None:
    """Register the ids with Gymnasium (idempotent)."""
    import gymnasium

    for env_id, (entry_point, vector_entry_point) in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point)
