"""``curiofly train``: flags generated from the run's typed `TrainConfig` (tyro reads the field docstrings).

Four selectors choose the base configuration before the other flags apply: ``--resume RUN`` starts from
that run's config.json; otherwise ``--preset NAME`` (default: the task's, 'hover-demo' for ``--task
hover``, 'paper' for l2fc) for ``--algo`` (default 'ppo') on ``--task`` (default: the preset's). The
flags of the components the selection holds are then generated from their configs: ``--ppo.*``,
``--net.*``, ``--hcm.*`` (ppo-hcm), ``--icm.*`` (ppo-icm), ``--sac.*`` (sac), ``--l2fc.*`` or
``--hover.*`` (the task), ``--sim.*``, ``--vehicle.*``, ``--output.*`` and the common ones. Every flag
given overrides the base.

    curiofly train --algo ppo --task hover                      # the README's demo
    curiofly train --algo ppo --task l2fc --seed 1 --total-steps 50000000 --num-envs 16 --out runs
    curiofly train --algo sac --task hover --total-steps 200000
    curiofly train --resume runs/hover-ppo-s0-20250101-120000 --total-steps 8000000
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import sys
import textwrap
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from curiofly.algos.agent import NonFiniteError
from curiofly.cli_parser import OneLineErrorParser
from curiofly.train.checkpoint import read_json
from curiofly.train.config import KINDS, PPOAlgo, TrainConfig, config_from_dict
from curiofly.train.presets import ALGOS, PRESETS, TASK_DEFAULT_PRESET, TASKS, preset_config

__all__ = ["base_config", "main", "parse_config", "resume_config"]

_SELECTORS = ("algo", "task", "preset", "resume")


def resume_config(resume: str) -> TrainConfig:
    """The config of the run folder ``--resume`` names; ValueError if it has no config.json."""
    path = Path(resume) / "config.json"
    if not path.exists():
        raise ValueError(f"--resume {resume}: no config.json there; pass a folder written by curiofly train")
    return dataclasses.replace(config_from_dict(TrainConfig, read_json(path)), resume=resume)


def _selectors(argv: list[str]) -> argparse.Namespace:
    """The four selectors of argv (the rest is left to the generated flags)."""
    parser = OneLineErrorParser(prog="curiofly train", add_help=False, allow_abbrev=False)
    for name in _SELECTORS:
        parser.add_argument(f"--{name}", default=None)
    return parser.parse_known_args(argv)[0]


def base_config(algo: str | None, task: str | None, preset: str | None, resume: str | None) -> TrainConfig:
    """The configuration the flags override (see the module docstring)."""
    if resume:
        base = resume_config(resume)
        for flag, given, saved in (("--algo", algo, base.algo_name), ("--task", task, base.task_name)):
            if given is not None and given != saved:
                raise ValueError(f"--resume {resume}: the run is {flag} {saved}; a run keeps its {flag}")
        if preset is not None and preset != base.preset:
            raise ValueError(f"--resume {resume}: the run's config.json is the base; drop --preset {preset}")
        return base
    if task is not None and task not in TASKS:
        raise ValueError(f"--task must be one of {list(TASKS)}, got {task!r}")
    name = preset or TASK_DEFAULT_PRESET[task or "l2fc"]
    return preset_config(name, algo or "ppo", task)


# ----------------------------------------------------------------------------- the generated flags
def _field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls`` (what tyro shows as a flag's help)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for stmt, nxt in zip(body, body[1:], strict=False):
        if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
                docs[stmt.target.id] = " ".join(str(nxt.value.value).split())
    return docs


def _sections(cfg: TrainConfig) -> list[tuple[str, Any, Any, str]]:
    """(flag name, type, value, help) of every flag of ``cfg``'s selection, in --help order."""
    common = {f.name: f for f in dataclasses.fields(TrainConfig)}
    docs = _field_docs(TrainConfig)
    hints = _hints(TrainConfig)
    algo, task = cfg.algo, cfg.task
    algo_docs, algo_hints = _field_docs(type(algo)), _hints(type(algo))
    rows: list[tuple[str, Any, Any, str]] = [
        ("preset", str, cfg.preset, docs["preset"]),
        ("algo", Literal[ALGOS], cfg.algo_name, "Algorithm: 'ppo' (one value head, no curiosity), "  # type: ignore[valid-type]
         "'ppo-icm' / 'ppo-hcm' (two-head PPO with ICM, SPEC §6, or the paper's HCM, SPEC §7, feeding the "
         "curiosity head V_C) or 'sac' (Stable-Baselines3's SAC, SPEC §8)."),
        ("task", Literal[TASKS], cfg.task_name, docs["task"]),  # type: ignore[valid-type]
    ]  # fmt: skip
    for name in ("seed", "total_steps", "max_wall_s", "num_envs"):
        rows.append((name, hints[name], getattr(cfg, name), docs[name]))
    nested = []
    for f in dataclasses.fields(algo):
        value = getattr(algo, f.name)
        if f.name == "curiosity":
            if value is not None:
                nested.append((KINDS[type(value)], type(value), value, algo_docs["curiosity"]))
        elif dataclasses.is_dataclass(value):
            nested.append((f.name, type(value), value, algo_docs[f.name]))
        else:
            rows.append((f.name, algo_hints[f.name], value, algo_docs[f.name]))
    runtime = ("out", "name", "resume", "device", "threads", "update_threads", "curiosity_threads",
               "env_compile",
               "flush_denormal", "keep_heap")  # fmt: skip
    for name in runtime:
        rows.append((name, hints[name], getattr(cfg, name), docs[name]))
    rows += nested
    rows.append(("output", hints["output"], cfg.output, docs["output"]))
    rows.append((cfg.task_name, type(task), task, f"Configuration of the task ({cfg.task_name})."))
    rows += [(name, hints[name], getattr(cfg, name), docs[name]) for name in ("sim", "vehicle")]
    assert {r[0] for r in rows} >= set(common) - {"algo", "task"}  # every common field has its flag
    return rows


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _flags_class(cfg: TrainConfig) -> tuple[type, Any]:
    """A dataclass of ``cfg``'s flags (only the sections its selection holds) and its instance."""
    rows = _sections(cfg)
    cls = dataclasses.make_dataclass(
        "TrainFlags",
        [(name, Annotated[tp, tyro.conf.arg(help=doc)], dataclasses.field(default=value))
         for name, tp, value, doc in rows],
        frozen=True,
    )  # fmt: skip
    return cls, cls(**{name: value for name, _, value, _ in rows})


def _from_flags(base: TrainConfig, flags: Any) -> TrainConfig:
    """The typed config the parsed flags describe (``base`` gives the selection's types)."""
    values = {f.name: getattr(flags, f.name) for f in dataclasses.fields(flags)}
    algo = base.algo
    algo_changes = {f.name: values.pop(f.name) for f in dataclasses.fields(algo) if f.name in values}
    if isinstance(algo, PPOAlgo) and algo.curiosity is not None:
        algo_changes["curiosity"] = values.pop(KINDS[type(algo.curiosity)])
    task = values.pop(base.task_name)
    for name in ("algo", "task"):
        values.pop(name)
    return dataclasses.replace(base, algo=dataclasses.replace(algo, **algo_changes), task=task, **values)


def _description() -> str:
    names = ", ".join(f"'{k}'" for k in PRESETS)
    return (
        "Train an agent on a curiofly task and write a run folder (config.json, metrics.csv/jsonl, tb/, "
        "visitation/, checkpoints/, eval/). Base configuration: --resume RUN's config.json, else --preset "
        f"({names}), else the task's preset (hover: 'hover-demo', l2fc: 'paper'), for --algo on --task; "
        "flags override it, and --help shows the flags of that selection (e.g. --algo ppo-hcm --help for "
        "--hcm.*). --preset authors runs the paper's comparison as the authors' code ran it (every switch "
        "of docs/paper-vs-code.md at once; success hold 100 steps for ppo-hcm, 200 otherwise); --preset fast "
        "keeps the task and changes the learner and the reward shaping so that the task is learned on a "
        "CPU (docs/paper-vs-code.md, docs/results.md); --preset fast-long is fast with the range features "
        "and a PPO clip of 0.1, for runs of 24 M steps (it learns later than fast, and higher)."
    )


def parse_config(argv: list[str]) -> TrainConfig:
    """Resolve the full `TrainConfig` from command-line arguments (see the module docstring)."""
    sel = _selectors(argv)
    base = base_config(sel.algo, sel.task, sel.preset, sel.resume)
    cls, default = _flags_class(base)
    flags = tyro.cli(cls, default=default, args=argv, prog="curiofly train", description=_description())
    return _from_flags(base, flags)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly train``."""
    from curiofly.train.runner import train

    args = list(sys.argv[1:] if argv is None else argv)
    try:
        train(parse_config(args))
    except ValueError as err:
        print(f"curiofly train: error: {err}", file=sys.stderr)
        return 2
    except NonFiniteError as err:  # not the user's mistake: the run diverged (exit 1, as a failed run)
        print(f"curiofly train: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    return 0
