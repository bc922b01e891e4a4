"""`curiofly bench sim` prints a table and, with --json, one parsable object on the last line."""

import json

from curiofly.bench.sim import main


def test_smoke_bench_sim_json_last_line(capsys) -> None:
    """Smoke test: the verb runs and its JSON has the fields asked for (the timing is not checked)."""
    assert main(["--num-envs", "8", "--steps", "5", "--no-compile", "--json"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    result = json.loads(last)
    assert result["num_envs"] == 8 and result["env_steps_per_s"] > 0
    assert result["integrator"] == "rk4" and result["substeps"] == 1 and not result["compiled"]
