"""``curiofly export --format onnx|torchscript|c``: what it writes and says, and one line + exit 2 for a
user's mistake, exit 1 when the check fails."""

from __future__ import annotations

import shutil

import pytest

from curiofly.cli import main as cli
from curiofly.export import onnx_format
from tests.export.conftest import MODEL

FEW = ["--observations", "300"]  # the CLI's default is 10,000; the check is the same


def test_onnx_from_the_shipped_model(tmp_path, capsys) -> None:
    out = tmp_path / "p.onnx"
    assert cli(["export", str(MODEL), "--format", "onnx", "--out", str(out), *FEW]) == 0
    said = capsys.readouterr().out
    assert out.stat().st_size > 100_000 and "opset 17" in said
    assert "checked: onnxruntime vs PyTorch, max abs diff" in said and "on 300 observations" in said


def test_a_run_folder_exports_to_its_export_folder_by_default(tiny_l2fc_run, tmp_path, capsys) -> None:
    run = tmp_path / "run"
    shutil.copytree(tiny_l2fc_run, run)  # the shared run is read only
    assert cli(["export", str(run), "--format", "torchscript", *FEW]) == 0
    assert (run / "export" / "policy.torchscript.pt").exists()
    assert cli(["export", str(run), "--format", "c", "--out", f"{tmp_path}/fw/", *FEW]) == 0
    assert sorted(p.name for p in (tmp_path / "fw").iterdir()) == ["curiofly_policy.c", "curiofly_policy.h"]
    assert "written:" in capsys.readouterr().out


def test_a_failed_check_exits_1_with_the_difference(tmp_path, capsys, monkeypatch) -> None:
    real = onnx_format.run_onnx
    monkeypatch.setattr(onnx_format, "run_onnx", lambda model, obs: real(model, obs) * 1.01 + 0.01)
    out = tmp_path / "p.onnx"
    assert cli(["export", str(MODEL), "--format", "onnx", "--out", str(out), *FEW]) == 1
    err = capsys.readouterr().err
    assert "FAILED, nothing written" in err and "differs from PyTorch by" in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["{tmp}/nothing", "--format", "onnx"], "is not a run folder"),
        (["{model}", "--format", "tflite"], "invalid choice: 'tflite'"),
        (["{model}", "--format", "onnx", "--out", "{tmp}/file.txt/p.onnx"], "cannot create the folder"),
        (["{model}", "--format", "onnx", "--out", "{tmp}"], "is a folder"),
        (["{model}", "--format", "model"], "--out DIR is required"),
        (["{model}", "--format", "c", "--observations", "0"], "--observations must be >= 1"),
        (["{model}", "--observations", "many"], "invalid int value"),
    ],
)
def test_user_mistakes_exit_2_with_one_line(args, says, tmp_path, capsys) -> None:
    (tmp_path / "file.txt").write_text("a file where a folder would go")
    argv = [a.format(tmp=tmp_path, model=MODEL) for a in args]
    assert cli(["export", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("curiofly export") and "\n" not in err and says in err, err
