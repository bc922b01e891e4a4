"""The end-of-run summary shows the first and the last tenth of training, so learning is visible."""

from __future__ import annotations

from pathlib import Path

from curiofly.train.progress import format_summary, window_means


def rows(n: int, curious: bool) -> list[dict[str, float]]:
    out = []
    for i in range(n):
        row = {"episode/return": float(i), "episode/success": 0.0, "episode/failed_fly": 1.0 - i / n,
               "episode/obstacle_hit": 0.0, "episode/length": 10.0 + i}  # fmt: skip
        if curious:
            row["reward/int"] = 0.5
        out.append(row)
    return out


def test_window_means_first_and_last() -> None:
    data = rows(20, curious=False)
    assert window_means(data, ("episode/return",), last=False)["episode/return"] == 0.5
    assert window_means(data, ("episode/return",))["episode/return"] == 18.5


def test_summary_lines_compare_first_and_last_tenth() -> None:
    info = {"algo": "ppo-hcm", "task": "l2fc", "iterations": 20, "env_steps": 1000, "episodes": 5,
            "elapsed_s": 10.0, "checkpoint": Path("c.pt")}  # fmt: skip
    text = format_summary(Path("run"), info, rows(20, curious=True), None, None)
    first = next(line for line in text.splitlines() if line.startswith("first 10%"))
    last = next(line for line in text.splitlines() if line.startswith("last 10%"))
    assert "return 0.5" in first and "return 18.5" in last and "r_int/step 0.5000" in last
    plain = format_summary(Path("run"), info, rows(20, curious=False), None, None)
    assert "r_int" not in plain
