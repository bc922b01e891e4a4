"""The grid's bar in a log file: a redraw at most every `LOG_INTERVAL_S`, not one per poll."""

from __future__ import annotations

import io
from pathlib import Path

from curiofly.grid.progress import GridProgress
from curiofly.grid.spec import load_spec
from curiofly.train.progress import LOG_INTERVAL_S, bar_interval

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_file_gets_a_slow_bar_and_a_terminal_tqdms_own() -> None:
    assert bar_interval(io.StringIO()) == LOG_INTERVAL_S >= 10
    assert bar_interval(_Terminal()) == 0.1


def test_polling_a_grid_into_a_log_redraws_once_per_interval(tmp_path, monkeypatch) -> None:
    log = io.StringIO()
    monkeypatch.setattr("sys.stderr", log)
    cells = load_spec(EXPERIMENTS / "smoke.toml").cells(tmp_path)
    bar = GridProgress(cells, set())
    opened = log.getvalue().count("cells")  # tqdm's own first draws
    for _ in range(200):  # the local backend polls twice a second: 100 s of a grid
        bar.refresh(set())
    assert log.getvalue().count("cells") - opened == 1, log.getvalue()  # the first poll only
    bar.finish(cells[0].key, failed=False)
    bar.close()
    assert "done 1" in log.getvalue().rsplit("\r", 1)[-1]  # the final count is always drawn
