"""``import curiofly`` registers the Gymnasium ids, in either import order, without importing gymnasium."""

from __future__ import annotations

import subprocess
import sys

import pytest


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.parametrize(
    "imports",
    ["import curiofly, gymnasium", "import gymnasium, curiofly", "import gymnasium.spaces, curiofly"],
)
def test_import_curiofly_registers_both_ids(imports: str) -> None:
    code = f"{imports}; print(sorted(i for i in gymnasium.registry if i.startswith('curiofly/')))"
    assert _run(code) == "['curiofly/Hover-v0', 'curiofly/L2FC-v0']"


def test_gymnasium_make_after_import_curiofly() -> None:
    code = "import curiofly, gymnasium; env = gymnasium.make('curiofly/Hover-v0'); print(env.spec.id)"
    assert _run(code) == "curiofly/Hover-v0"


def test_import_curiofly_stays_light() -> None:
    """Neither gymnasium (~0.45 s) nor torch (~1.8 s) is imported by the package itself."""
    code = "import sys, curiofly; print('gymnasium' in sys.modules, 'torch' in sys.modules)"
    assert _run(code) == "False False"
