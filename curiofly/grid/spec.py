"""Experiment specs: a TOML file of arms (algorithm, preset, task, overrides) x seeds, with a budget.

A spec names every (arm, seed) cell of an experiment; `load_spec` reads and validates it whole (every
key, every override, every cell's `TrainConfig` built once) before anything trains, so a typo fails in
a second with the file and the key named, not hours into a grid. The format (docs/grid.md)::

    name = "smoke"                       # optional; default: the file's stem
    description = "..."                  # optional
    [defaults]                           # any arm key; each arm starts from these
    preset = "paper"
    seeds = [0, 1]
    budget = { steps = 2048 }            # env steps, or { wall_s = 3600 } (wall-clock)
    eval_episodes = 8
    overrides = { num_envs = 8 }         # dotted TrainConfig paths -> values
    unset = ["task.reward_yaw_radius"]   # dotted paths set to None (TOML has no null)
    [arms.ppo]
    algo = "ppo"
    [arms.ppo-hcm]
    algo = "ppo-hcm"
    overrides = { "algo.curiosity.segment_length" = 10 }

Overrides of an arm are applied after those of ``[defaults]``, on the preset's config; ``unset``
paths of both are set to None, the value of an optional field that is off (a fade radius, a cap).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomllib

from curiofly.train.config import TrainConfig, config_from_dict, config_to_dict
from curiofly.train.presets import ALGOS, PRESETS, TASKS, preset_config

__all__ = [
    "ARM_KEYS",
    "ArmSpec",
    "Cell",
    "GridSpec",
    "SpecError",
    "apply_overrides",
    "dotted",
    "load_spec",
]

TOP_KEYS = ("name", "description", "defaults", "arms")
"""The keys a spec file may hold at its top level."""
ARM_KEYS = (
    "algo",
    "preset",
    "task",
    "overrides",
    "unset",
    "seeds",
    "budget",
    "eval_episodes",
    "eval_seed",
    "threads",
    "gpus",
    "description",
)
"""The keys of an arm (and of ``[defaults]``)."""
BUDGET_KEYS = ("steps", "wall_s")
GRID_OWNED = {
    "seed": "the arm's 'seeds'",
    "name": "the grid (GRID_DIR/<arm>/s<seed>)",
    "out": "the grid (--out)",
    "resume": "the grid (it resumes interrupted cells itself)",
    "total_steps": "the arm's 'budget'",
    "threads": "the arm's 'threads'",
    "update_threads": "the grid (1: each cell keeps to its arm's threads)",
    "curiosity_threads": "the grid (1: each cell keeps to its arm's threads)",
    "output.eval_episodes": "the arm's 'eval_episodes'",
}
"""TrainConfig fields the grid sets itself; an override of one is an error that says where it goes."""
_ARM_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class SpecError(ValueError):
    """A spec that cannot be run; the message names the file and the key."""


@dataclass(frozen=True)
class ArmSpec:
    """One arm: an algorithm on a preset and task, with overrides, over seeds."""

    name: str
    algo: str
    preset: str
    task: str | None
    overrides: dict[str, Any]
    seeds: tuple[int, ...]
    steps: int | None
    wall_s: float | None
    eval_episodes: int
    eval_seed: int | None
    threads: int
    gpus: float
    description: str = ""


@dataclass(frozen=True)
class Cell:
    """One (arm, seed): its run folder and the `TrainConfig` that trains it."""

    arm: ArmSpec
    seed: int
    config: TrainConfig

    @property
    def run_dir(self) -> Path:
        """GRID_DIR/<arm>/s<seed>."""
        return Path(self.config.out) / self.config.name

    @property
    def key(self) -> str:
        """'<arm>/s<seed>', the cell's name in messages."""
        return f"{self.arm.name}/s{self.seed}"


@dataclass(frozen=True)
class GridSpec:
    """A validated spec: its arms in file order."""

    path: Path
    name: str
    description: str
    arms: tuple[ArmSpec, ...]

    def cells(self, grid_dir: str | Path) -> list[Cell]:
        """Every (arm, seed) cell under ``grid_dir``, arm by arm, seeds in order."""
        root = Path(grid_dir).resolve()
        return [Cell(arm, s, cell_config(arm, s, root, self.path)) for arm in self.arms for s in arm.seeds]


def _fail(path: Path, where: str, message: str) -> SpecError:
    return SpecError(f"{path}: {where}: {message}")


def _check_keys(path: Path, where: str, table: Any, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise _fail(path, where, f"must be a table, got {type(table).__name__}")
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise _fail(path, where, f"unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
    return table


def _int(path: Path, where: str, value: Any, low: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise _fail(path, where, f"must be an integer >= {low}, got {value!r}")
    return value


def _overrides(path: Path, where: str, table: dict[str, Any]) -> dict[str, Any]:
    """A table's ``overrides`` as dotted paths -> values, with its ``unset`` paths -> None."""
    overrides = table.get("overrides", {})
    if not isinstance(overrides, dict):
        raise _fail(path, f"{where}.overrides", "must be a table of dotted TrainConfig paths -> values")
    overrides = dotted(overrides)
    unset = table.get("unset", [])
    if not isinstance(unset, list) or not all(isinstance(k, str) for k in unset):
        raise _fail(path, f"{where}.unset", f"must be a list of dotted TrainConfig paths, got {unset!r}")
    for key in unset:
        if key in overrides:
            raise _fail(path, f"{where}.unset", f"{key!r} is also in the overrides: set it in one place")
        overrides[key] = None
    return overrides


def _arm(path: Path, name: str, raw: dict[str, Any]) -> ArmSpec:
    where = f"arms.{name}"
    if not _ARM_NAME.match(name):
        raise _fail(path, where, "an arm's name is its folder: letters, digits, '-', '_', '.' only")
    algo = raw.get("algo")
    if algo not in ALGOS:
        raise _fail(path, f"{where}.algo", f"must be one of {list(ALGOS)}, got {algo!r}")
    preset = raw.get("preset", "paper")
    if preset not in PRESETS:
        raise _fail(path, f"{where}.preset", f"must be one of {sorted(PRESETS)}, got {preset!r}")
    task = raw.get("task")
    if task is not None and task not in TASKS:
        raise _fail(path, f"{where}.task", f"must be one of {list(TASKS)}, got {task!r}")
    seeds = raw.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds:
        raise _fail(path, f"{where}.seeds", f"must be a non-empty list of integers, got {seeds!r}")
    for s in seeds:
        _int(path, f"{where}.seeds", s, 0)
    if len(set(seeds)) != len(seeds):
        raise _fail(path, f"{where}.seeds", f"lists a seed twice: {seeds}")
    budget = _check_keys(path, f"{where}.budget", raw.get("budget", {}), BUDGET_KEYS)
    steps = budget.get("steps")
    if steps is not None:
        _int(path, f"{where}.budget.steps", steps, 1)
    wall_s = budget.get("wall_s")
    if wall_s is not None:
        if not isinstance(wall_s, (int, float)) or isinstance(wall_s, bool) or wall_s <= 0:
            raise _fail(path, f"{where}.budget.wall_s", f"must be a number of seconds > 0, got {wall_s!r}")
    eval_episodes = _int(path, f"{where}.eval_episodes", raw.get("eval_episodes", 50), 1)
    eval_seed = raw.get("eval_seed")
    if eval_seed is not None:
        _int(path, f"{where}.eval_seed", eval_seed, 0)
    threads = _int(path, f"{where}.threads", raw.get("threads", 1), 1)
    gpus = raw.get("gpus", 0)
    if not isinstance(gpus, (int, float)) or isinstance(gpus, bool) or gpus < 0:
        raise _fail(path, f"{where}.gpus", f"must be a GPU fraction >= 0 (e.g. 0.25), got {gpus!r}")
    overrides = raw["overrides"]  # dotted, the defaults' merged under the arm's own (`load_spec`)
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise _fail(path, f"{where}.description", "must be a string")
    return ArmSpec(
        name, algo, preset, task, dict(overrides), tuple(seeds), steps, wall_s, eval_episodes,
        eval_seed, threads, float(gpus), description,
    )  # fmt: skip


def dotted(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as one level of dotted paths, tuples as lists (as JSON and TOML hold them): TOML's
    dotted keys (``algo.ppo.epochs = 5``) arrive nested, and config dicts compare field by field.

    >>> dotted({"algo": {"ppo": {"epochs": 5}}, "goal": (0, 1)})
    {'algo.ppo.epochs': 5, 'goal': [0, 1]}
    """
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(dotted(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = list(value) if isinstance(value, tuple) else value
    return out


def _same_kind(old: Any, new: Any) -> bool:
    """Whether ``new`` may replace ``old`` in a config dict: numbers for numbers (an int for a float),
    bool for bool, str for str, lists for lists, tables for tables; None on either side is free."""
    if old is None or new is None:
        return True
    if isinstance(old, bool) or isinstance(new, bool):
        return isinstance(old, bool) and isinstance(new, bool)
    if isinstance(old, float):
        return isinstance(new, (int, float))
    if isinstance(old, (list, tuple)):
        return isinstance(new, (list, tuple))
    return isinstance(new, type(old))


def apply_overrides(cfg: TrainConfig, overrides: dict[str, Any], where: str = "overrides") -> TrainConfig:
    """``cfg`` with dotted-path overrides applied through its config.json form (so tuples, tagged
    sections and every field's own checks behave exactly as for a saved run).

    >>> from curiofly.train.presets import preset_config
    >>> apply_overrides(preset_config("paper", "ppo"), {"algo.ppo.epochs": 3}).algo.ppo.epochs
    3

    Raises:
        ValueError: naming the path, for an unknown field, a value of the wrong kind, or a value the
            config rejects.
    """
    data = config_to_dict(cfg)
    for dotted, value in overrides.items():
        if dotted in GRID_OWNED:
            raise ValueError(f"{where}: {dotted!r} is set by {GRID_OWNED[dotted]}, not by an override")
        parts = dotted.split(".")
        node = data
        for depth, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node or part in ("kind", "version"):
                known = (
                    sorted(k for k in node if k not in ("kind", "version")) if isinstance(node, dict) else []
                )
                at = ".".join(parts[:depth]) or "TrainConfig"
                raise ValueError(
                    f"{where}: {dotted!r}: {at} has no field {part!r} (fields: {', '.join(known)})"
                )
            if depth < len(parts) - 1:
                node = node[part]
        old = node[parts[-1]]
        if not _same_kind(old, value):
            raise ValueError(
                f"{where}: {dotted!r} is a {type(old).__name__} (now {old!r}), got {type(value).__name__} "
                f"{value!r}"
            )
        node[parts[-1]] = value
    try:
        return config_from_dict(TrainConfig, data)  # type: ignore[no-any-return]
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {err}") from None


def cell_config(arm: ArmSpec, seed: int, grid_dir: Path, spec_path: Path) -> TrainConfig:
    """The `TrainConfig` of cell (arm, seed): preset -> overrides -> the grid's own fields."""
    base = preset_config(arm.preset, arm.algo, arm.task)
    try:
        cfg = apply_overrides(base, arm.overrides, f"arms.{arm.name}.overrides")
    except ValueError as err:
        raise SpecError(f"{spec_path}: {err}") from None
    grid_fields: dict[str, Any] = {
        "seed": seed,
        "out": str(grid_dir / arm.name),
        "name": f"s{seed}",
        "resume": "",
        "threads": arm.threads,
        "update_threads": 1,  # cores / threads cells run at once: each keeps to its own threads
        "curiosity_threads": 1,
        "output": dataclasses.replace(cfg.output, eval_episodes=arm.eval_episodes),
    }
    if arm.steps is not None:
        grid_fields["total_steps"] = arm.steps
    if arm.wall_s is not None:
        grid_fields["max_wall_s"] = float(arm.wall_s)  # the run loop's stop on accumulated training time
        if arm.steps is None:  # the wall clock is the budget; the step count only bounds it
            grid_fields["total_steps"] = 10**12
    if cfg.device.startswith("cuda") and arm.gpus <= 0:
        raise SpecError(
            f"{spec_path}: arms.{arm.name}.gpus: device is {cfg.device!r}, so the arm needs a GPU "
            "fraction > 0 (Ray hides GPUs from a task that reserves none)"
        )
    return dataclasses.replace(cfg, **grid_fields)


def load_spec(path: str | Path) -> GridSpec:
    """Read and validate the spec at ``path``; every cell's config is built once here.

    Raises:
        SpecError: for a missing file, bad TOML, an unknown key, a bad value or override (naming the
            file and the key).
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as err:
        raise SpecError(f"{path}: cannot read the spec: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{path}: not valid TOML: {err}") from None
    _check_keys(path, "top level", raw, TOP_KEYS)
    name = raw.get("name", path.stem)
    description = raw.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise _fail(path, "name/description", "must be strings")
    defaults = _check_keys(path, "defaults", raw.get("defaults", {}), ARM_KEYS)
    arms_raw = raw.get("arms")
    if not isinstance(arms_raw, dict) or not arms_raw:
        raise _fail(path, "arms", "the spec needs at least one [arms.<name>] table")
    default_overrides = _overrides(path, "defaults", defaults)
    arms = []
    for arm_name, table in arms_raw.items():
        table = _check_keys(path, f"arms.{arm_name}", table, ARM_KEYS)
        merged = {**defaults, **table}
        # the arm's own over the defaults', each with its unset paths as None
        merged["overrides"] = {**default_overrides, **_overrides(path, f"arms.{arm_name}", table)}
        merged.pop("unset", None)
        if "budget" in table and "budget" in defaults:
            merged["budget"] = table["budget"]  # a budget is one choice (steps or wall-clock), not merged
        arms.append(_arm(path, arm_name, merged))
    spec = GridSpec(path, name, description, tuple(arms))
    spec.cells(path.parent)  # every cell's config builds (its own checks run) before anything trains
    return spec
