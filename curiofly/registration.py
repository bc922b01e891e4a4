"""Gymnasium ids of the tasks, registered as soon as both curiofly and gymnasium are imported.

``import curiofly`` must make ``gymnasium.make("curiofly/L2FC-v0")`` work, as Gymnasium plug-ins do, but
without importing gymnasium itself (about 0.45 s, ten times ``import curiofly``; the CLI and users of the
batched env never need it). So: if gymnasium is already imported, the ids are registered at once;
otherwise a one-shot import hook registers them right after gymnasium's own import finishes. The entry
points are strings, so neither path imports torch.
"""

from __future__ import annotations

import importlib.machinery
import sys
from types import ModuleType
from typing import Any

__all__ = ["ENV_IDS", "register_envs", "register_on_gymnasium_import"]

ENV_IDS: dict[str, tuple[str, str]] = {
    "curiofly/L2FC-v0": ("curiofly.envs.gym_env:L2FCEnv", "curiofly.envs.vector_env:L2FCVectorEnv"),
    "curiofly/Hover-v0": ("curiofly.envs.gym_env:HoverEnv", "curiofly.envs.vector_env:HoverVectorEnv"),
}
"""id -> (entry point, vector entry point). No ``max_episode_steps``: the env truncates itself."""


def register_envs() -> None:
    """Register the ids with Gymnasium (idempotent; imports gymnasium)."""
    import gymnasium

    for env_id, (entry_point, vector_entry_point) in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point)


class _RegisterAfterImport:
    """A meta path finder that finds nothing itself: it wraps gymnasium's loader so that `register_envs`
    runs after gymnasium executes (duck-typed: importlib.abc alone costs more than the package)."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot; also keeps the lookup below from finding this finder
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        loader = spec.loader
        original = loader.exec_module

        def exec_module(module: ModuleType) -> None:
            original(module)
            register_envs()

        loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def register_on_gymnasium_import() -> None:
    """Register now if gymnasium is loaded, else as soon as it is (called by ``import curiofly``)."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _RegisterAfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())
