"""Every bench's JSON names the machine it ran on."""

from __future__ import annotations

import json

from curiofly.bench.env import main as bench_env
from curiofly.bench.machine import cpu_name, machine_info


def test_cpu_name_reads_the_first_model_name(tmp_path) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 9B14\n\n"
                    "processor\t: 1\nmodel name\t: AMD EPYC 9B14\n")  # fmt: skip
    assert cpu_name(info) == "AMD EPYC 9B14"
    assert cpu_name(tmp_path / "missing") != ""  # platform's name where there is no /proc/cpuinfo


def test_bench_json_carries_the_machine(capsys) -> None:
    assert bench_env(["--task", "hover", "--num-envs", "2", "--steps", "2", "--repeats", "1", "--no-compile",
                      "--json"]) == 0  # fmt: skip
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    info = machine_info()
    assert {k: result[k] for k in info} == info and result["cpu_count"] >= 1
