"""A user's mistake on any verb of ``curiofly --help`` (a path that is not a run folder, a missing file,
a bad name or value, a device this machine lacks) exits 2 with a clear message and no traceback; the
errors the verbs raise themselves are one line."""

from __future__ import annotations

import pytest

from curiofly.cli import COMMANDS
from curiofly.cli import main as curiofly

TINY = "--task hover --total-steps 64 --num-envs 4 --steps-per-env 16 --ppo.epochs 1"
TINY += " --output.eval-episodes 0 --output.no-progress --output.no-tensorboard"
BENCH = "--num-envs 2 --steps 1"

# (argv with RUN for a finished run folder in PARENT, FILE for a plain file, OUT for an empty folder; what
# the message must say; True where tyro (train's and eval's config parser) reports it with its usage: every
# other verb's parser, curiofly.cli_parser.OneLineErrorParser, reports it in one line)
CASES: list[tuple[str, str, bool]] = [
    ("train --resume /no/such/run", "no config.json", False),
    ("train --resume FILE", "no config.json", False),
    (f"train {TINY} --ppo.gamma 2 --out OUT", "PPOConfig.gamma must be a number in [0, 1], got 2.0", True),
    (f"train {TINY} --num-envs 0 --out OUT", "TrainConfig.num_envs must be an int in [1, inf), got 0", False),
    (f"train {TINY} --seed -1 --out OUT", "TrainConfig.seed", False),
    (f"train {TINY} --device nonsense --out OUT", "'nonsense' is not a torch device", False),
    (f"train {TINY} --out FILE/sub", "Not a directory", False),
    (f"train {TINY} --out PARENT --name run", "already holds a run", False),
    ("train --task xyz", "--task must be one of", False),
    (f"train {TINY} --no-such-flag 1", "", True),
    ("eval /no/such/run", "is not a run folder", False),
    ("eval FILE", "is not a run folder", False),
    ("eval OUT", "is not a run folder", False),
    ("eval RUN --checkpoint /no/such.pt", "/no/such.pt", False),
    ("eval RUN --device cuda:99", "CUDA", False),
    ("eval", "", True),
    ("distill /no/such/run --out OUT/s", "is not a run folder", False),
    ("distill RUN --out OUT/s --rounds 0", "--rounds must be >= 1, got 0", False),
    ("distill RUN --out OUT/s --lr -1", "--lr must be a positive number, got -1.0", False),
    ("export /no/such/run", "", False),
    ("export FILE", "", False),
    ("plot compare /no/such", "no config.json", False),
    ("plot compare RUN --smooth 0", "--smooth must be >= 1", False),
    ("plot compare RUN --out FILE/x.png", "", False),
    ("plot flights /no/such", "is not a run folder", False),
    ("plot flights RUN --episodes 0", "--episodes must be >= 1", False),
    ("plot flights RUN --out OUT/x.gif", "--out must end in .png or .pdf", False),
    ("plot flights RUN --checkpoint /no/such.pt", "/no/such.pt", False),
    (f"bench sim {BENCH} --device nonsense", "'nonsense' is not a torch device", False),
    (f"bench sim {BENCH} --substeps 0", "SimConfig.substeps must be an int in [1, inf), got 0", False),
    ("bench sim --num-envs 0", "--num-envs must be >= 1", False),
    (f"bench env {BENCH} --device=nonsense", "'nonsense' is not a torch device", False),
    ("bench env --task xyz", "invalid choice", False),
    ("bench train --num-envs 0", "must be >= 1", False),
    ("bench train --threads -1 --iterations 1 --warmup 0", "TrainConfig.threads", False),
    ("validate physics --no-mujoco --mass -1", "VehicleConfig.mass must be a number in (0, inf)", False),
    ("validate physics --no-mujoco --substeps 2 --motor-substeps 3", "SimConfig.motor_substeps", False),
    ("export RUN --format xyz", "invalid choice", False),
    ("play /no/such/run", "is not a run folder", False),
    ("play RUN --out OUT/x.txt", "--out must end in", False),
    ("grid /no/such.toml", "cannot read the spec", False),
    ("grid FILE", "not valid TOML", False),
    ("grid /no/such.toml --backend xyz", "invalid choice", False),
    ("report /no/such/grid", "is not a folder", False),
    ("report OUT", "holds no run folder", False),
    ("fly", "unknown verb", True),
    ("plot", "expected one of compare, flights", False),
]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """A finished one-iteration run on the fake env, a plain file and an empty folder."""
    from tests.train.conftest import FakeEnv

    out = tmp_path_factory.mktemp("cli")
    mp = pytest.MonkeyPatch()
    import curiofly.train.trainer as trainer

    mp.setattr(trainer, "build_env", lambda cfg, num_envs=None, seed=None, compile=None: FakeEnv(4, cfg.seed))
    assert curiofly(["train", *TINY.split(), "--out", str(out), "--name", "run"]) == 0
    mp.undo()
    (out / "afile").write_text("not a run\n")
    (out / "empty").mkdir()
    paths = {"PARENT": out, "RUN": out / "run", "FILE": out / "afile", "OUT": out / "empty"}
    return {name: str(path) for name, path in paths.items()}


def test_every_verb_has_a_mistake_case() -> None:
    tried = {tuple(argv.split()[:2]) for argv, _, _ in CASES}
    for verb, sub in COMMANDS:
        assert (verb, sub) in tried or (sub == "" and any(t[0] == verb for t in tried)), (verb, sub)


@pytest.mark.parametrize(("argv", "says", "usage"), CASES, ids=[c[0].replace(TINY, "TINY") for c in CASES])
def test_a_mistake_exits_2_with_a_clear_line(folders, capsys, argv: str, says: str, usage: bool) -> None:
    for name, path in folders.items():
        argv = argv.replace(name, path)
    try:
        code = curiofly(argv.split())
    except SystemExit as exit_:  # argparse and tyro exit themselves
        code = exit_.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert lines and "Traceback" not in err, err
    assert says in err, err
    if not usage:
        assert len(lines) == 1, err


def test_a_mistaken_path_leaves_nothing_behind(tmp_path) -> None:
    missing = tmp_path / "no" / "run"
    for verb in (["play"], ["plot", "flights"], ["export"]):
        assert curiofly([*verb, str(missing)]) == 2
    assert not (tmp_path / "no").exists()
