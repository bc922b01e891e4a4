"""``curiofly train``: flags generated from `TrainConfig` (tyro reads the field docstrings for --help).

The base configuration is chosen before the flags apply: ``--resume RUN`` starts from that run's
config.json; otherwise ``--preset NAME``; otherwise the task's preset (``--task hover``: 'hover-demo',
``--task l2fc``: 'paper'). Every flag given then overrides the base.

    curiofly train --algo ppo --task hover                      # the README's demo: learns in ~15 min
    curiofly train --algo ppo --task l2fc --seed 1 --total-steps 50000000 --num-envs 16 --out runs
    curiofly train --resume runs/hover-ppo-s0-20250101-120000 --total-steps 8000000
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import tyro

from curiofly.train.checkpoint import read_json
from curiofly.train.config import PRESETS, TrainConfig, config_from_dict, preset_config
from curiofly.train.trainer import CuriosityFactory

__all__ = ["CURIOSITY", "TASK_PRESETS", "flag_value", "main", "parse_config", "resume_config"]

TASK_PRESETS = {"hover": "hover-demo", "l2fc": "paper"}
"""The preset a task gets when neither --preset nor --resume is given."""


def _curiosity(kind: Literal["icm", "hcm"]) -> Callable[[TrainConfig], CuriosityFactory]:
    """Builder of a ``kind`` curiosity module ('icm' | 'hcm') from the run's config, seeded by the run."""

    def build(cfg: TrainConfig) -> CuriosityFactory:
        from curiofly.curiosity import make_curiosity

        def factory(env):  # type: ignore[no-untyped-def]
            config = cfg.icm if kind == "icm" else cfg.hcm
            repeat = cfg.task_config.action_repeat
            return make_curiosity(
                kind, config, env.obs_dim, env.act_dim, env.num_envs, env.device, cfg.seed, repeat
            )

        return factory

    return build


CURIOSITY: dict[str, Callable[[TrainConfig], CuriosityFactory | None]] = {
    "ppo": lambda cfg: None,
    "ppo-icm": _curiosity("icm"),
    "ppo-hcm": _curiosity("hcm"),
}
"""--algo -> builder of the run's curiosity (None: plain PPO with one value head). A builder returns a
factory ``env -> CuriosityModule`` so the module is made once the env exists. '--algo sac' goes to
`curiofly.algos.sac.main` with its own flags."""


def flag_value(argv: list[str], flag: str) -> str | None:
    """The value of ``--flag X`` / ``--flag=X`` in argv (last one wins), without consuming it."""
    value = None
    for i, arg in enumerate(argv):
        if arg == flag and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(flag + "="):
            value = arg.split("=", 1)[1]
    return value


def resume_config(resume: str) -> dict[str, Any]:
    """The config.json of the run folder ``--resume`` names, as a dict; ValueError if there is none."""
    path = Path(resume) / "config.json"
    if not path.exists():
        raise ValueError(f"--resume {resume}: no config.json there; pass a folder written by curiofly train")
    return read_json(path)


def _is_algo_flag(argv: list[str], i: int) -> bool:
    """Whether argv[i] is part of an ``--algo X`` / ``--algo=X`` pair (SAC's own CLI has no --algo)."""
    return argv[i].startswith("--algo=") or argv[i] == "--algo" or (i > 0 and argv[i - 1] == "--algo")


def _resumes_sac(argv: list[str]) -> bool:
    resume = flag_value(argv, "--resume")
    path = Path(resume) / "config.json" if resume else None
    return bool(path and path.exists() and read_json(path).get("algo") == "sac")


def _description() -> str:
    names = ", ".join(f"'{k}'" for k in PRESETS)
    return (
        "Train an agent on a curiofly task and write a run folder (config.json, metrics.csv/jsonl, tb/, "
        "visitation/, checkpoints/, eval/). Base configuration: --resume RUN's config.json, else --preset "
        f"({names}), else the task's preset (hover: 'hover-demo', l2fc: 'paper'); flags override it. "
        "--preset authors runs the paper's comparison as the authors' code ran it (every switch of "
        "docs/paper-vs-code.md at once; success hold 100 steps for ppo-hcm, 200 otherwise)."
    )


def parse_config(argv: list[str]) -> TrainConfig:
    """Resolve the full `TrainConfig` from command-line arguments (see the module docstring)."""
    resume = flag_value(argv, "--resume")
    preset = flag_value(argv, "--preset")
    task = flag_value(argv, "--task")
    if resume:
        base = dataclasses.replace(config_from_dict(TrainConfig, resume_config(resume)), resume=resume)
    else:
        name = preset or TASK_PRESETS.get(task or "", "paper")
        base = dataclasses.replace(preset_config(name, flag_value(argv, "--algo")), preset=name)
    return tyro.cli(TrainConfig, default=base, args=argv, prog="curiofly train", description=_description())


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly train``."""
    from curiofly.train.runner import train

    args = list(sys.argv[1:] if argv is None else argv)
    if flag_value(args, "--algo") == "sac" or _resumes_sac(args):
        from curiofly.algos.sac import main as sac_main

        return sac_main([a for i, a in enumerate(args) if not _is_algo_flag(args, i)])
    try:
        cfg = parse_config(args)
        if cfg.algo not in CURIOSITY:
            raise ValueError(f"--algo must be one of {sorted(CURIOSITY)}, got {cfg.algo!r}")
        train(cfg, curiosity=CURIOSITY[cfg.algo](cfg))
    except ValueError as err:
        print(f"curiofly train: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0
