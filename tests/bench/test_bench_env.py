"""``curiofly bench env`` runs and prints JSON on its last line."""

from __future__ import annotations

import json

from curiofly.bench.env import main


def test_smoke_bench_env_prints_json_last(capsys) -> None:
    """Smoke test: the verb runs and its JSON has the fields asked for (the timing is not checked)."""
    rc = main(
        [
            "--task",
            "hover",
            "--num-envs",
            "2",
            "8",
            "--steps",
            "3",
            "--repeats",
            "1",
            "--no-compile",
            "--json",
        ]
    )
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0
    result = json.loads(out[-1])
    assert result["num_envs"] == 8 and result["env_steps_per_s"] > 0 and result["compiled"] is False
    assert [r["num_envs"] for r in result["results"]] == [2, 8]
    assert any("env-steps/s" in line for line in out)


def test_cli_routes_bench_env(capsys) -> None:
    from curiofly.cli import main as cli

    assert (
        cli(["bench", "env", "--num-envs", "1", "--steps", "2", "--repeats", "1", "--no-compile", "--json"])
        == 0
    )
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["num_envs"] == 1
