"""tools/mutation_check.py: its table still matches the code, and one cheap mutation runs end to end."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from .conftest import ROOT, load_tool

SCRIPT = ROOT / "tools" / "mutation_check.py"


INSIDE = pytest.mark.skipif(
    os.environ.get("CURIOFLY_MUTATION_RUN") == "1", reason="inside a mutation run: the source is mutated"
)


@INSIDE
def test_every_fragment_occurs_exactly_once() -> None:
    """A mutation whose fragment no longer matches the source is stale: update the table with the code."""
    tool = load_tool("mutation_check")
    counts = {m.name: tool.fragment_count(ROOT, m) for m in tool.MUTATIONS}
    assert {name: c for name, c in counts.items() if c != 1} == {}
    assert len({m.name for m in tool.MUTATIONS}) == len(tool.MUTATIONS)


def test_a_missing_fragment_is_reported_stale(tmp_path) -> None:
    tool = load_tool("mutation_check")
    (tmp_path / "a.py").write_text("x = 1\n")
    m = tool.Mutation("gone", "a.py", "x = 2", "x = 3", "a fragment the code no longer has", ("t.py",))
    outcome = tool.evaluate(m, tmp_path, full=False, timeout=10)
    assert outcome.status == "stale" and (tmp_path / "a.py").read_text() == "x = 1\n"


@INSIDE
def test_smoke_one_cheap_mutation_is_caught() -> None:
    """Copies the repository, applies one mutation, runs its one mapped test: caught, exit 0."""
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--only", "validate-physics-always-0", "--no-baseline"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "validate-physics-always-0" in proc.stdout and "caught" in proc.stdout
    assert "1/1 mutations caught" in proc.stdout
