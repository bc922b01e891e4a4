"""The `curiofly` command: one verb per module, imported only when that verb runs."""

from __future__ import annotations

import importlib
import sys

from curiofly.runtime import check_device

__all__ = ["main"]

# (verb, sub-verb or "") -> (module with `main(argv: list[str]) -> int`, one-line description)
COMMANDS: dict[tuple[str, str], tuple[str, str]] = {
    ("train", ""): ("curiofly.train.cli", "train an agent (ppo, ppo-icm, ppo-hcm, sac) on a task"),
    ("eval", ""): ("curiofly.train.evaluate", "evaluate a run's deterministic policy on fresh episodes"),
    ("validate", "physics"): ("curiofly.validate.physics", "check the simulator against SPEC and MuJoCo"),
    ("bench", "sim"): ("curiofly.bench.sim", "env-steps/s of physics + motor layer"),
    ("bench", "env"): ("curiofly.bench.env", "env-steps/s of the full task env step"),
    ("bench", "train"): ("curiofly.bench.train", "end-to-end env-steps/s of training"),
    ("distill", ""): ("curiofly.distill", "one policy from several trained ones (DAgger)"),
    ("export", ""): ("curiofly.export.cli", "write a run's policy: model folder, ONNX, TorchScript or C"),
    ("play", ""): ("curiofly.train.play", "render a policy's flights as an animation (gif, mp4) or a still"),
    ("plot", "compare"): ("curiofly.viz.compare", "curves of several runs by algorithm (seed mean, min-max)"),
    ("plot", "flights"): ("curiofly.train.flights", "flights of a run's policy, top view and 3-D (figure 5)"),
    ("grid", ""): ("curiofly.grid.run", "run an experiment spec's (arm, seed) runs, resumably"),
    ("report", ""): ("curiofly.report.report", "figures, rliable statistics and report.md of a grid"),
}


def _usage() -> str:
    lines = [
        "usage: curiofly <verb> [<sub-verb>] [options]  (curiofly <verb> ... --help for options)",
        "",
        "verbs:",
    ]
    for (verb, sub), (_, text) in COMMANDS.items():
        lines.append(f"  {(verb + ' ' + sub).strip():<18} {text}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``curiofly <verb> [<sub-verb>] ...`` to the verb's module."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0
    verb, rest = args[0], args[1:]
    subs = [sub for (v, sub) in COMMANDS if v == verb]
    if not subs:
        print(f"curiofly: unknown verb {verb!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    sub = ""
    if "" not in subs:
        if not rest or rest[0] not in subs:
            given = rest[0] if rest else "nothing"
            print(f"curiofly {verb}: expected one of {', '.join(subs)}, got {given}", file=sys.stderr)
            return 2
        sub, rest = rest[0], rest[1:]
    name = f"curiofly {verb} {sub}".strip()
    try:
        _check_devices(rest)
        module = importlib.import_module(COMMANDS[(verb, sub)][0])
        return int(module.main(rest) or 0)
    except ValueError as err:  # bad input: the verbs raise ValueError with a message that says what to do
        print(f"{name}: error: {err}", file=sys.stderr)
    except OSError as err:  # a path that cannot be read or written
        print(f"{name}: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "), file=sys.stderr)
    return 2


def _check_devices(argv: list[str]) -> None:
    """Every verb's ``--device`` names a torch device of this machine: checked before the verb runs, so
    a typo is one line, not torch's traceback from deep inside."""
    for i, arg in enumerate(argv):
        value = argv[i + 1] if arg == "--device" and i + 1 < len(argv) else None
        if arg.startswith("--device="):
            value = arg.split("=", 1)[1]
        if value:  # '' is some verbs' "the run's device"
            try:
                check_device(value)
            except ValueError as err:
                raise ValueError(f"--device: {err}") from None


if __name__ == "__main__":
    raise SystemExit(main())
