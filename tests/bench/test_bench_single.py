"""``curiofly bench env --single`` times the single Gymnasium env and prints JSON on its last line."""

from __future__ import annotations

import json

import pytest

from curiofly.bench.env import main


@pytest.mark.parametrize("fast", ["--fast", "--no-fast"])
def test_bench_env_single_prints_json_last(capsys, fast: str) -> None:
    rc = main(["--single", "--task", "hover", "--steps", "30", "--repeats", "1", fast, "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0
    result = json.loads(out[-1])
    assert result["num_envs"] == 1 and result["env_steps_per_s"] > 0
    assert result["path"] == ("fast" if fast == "--fast" else "batched")
    assert result["env_id"] == "curiofly/Hover-v0"


def test_bench_env_single_refuses_num_envs() -> None:
    with pytest.raises(SystemExit):
        main(["--single", "--num-envs", "4"])
