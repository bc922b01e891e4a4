"""examples/fly_onnx_policy.py flies an exported ONNX file in the Gymnasium env with onnxruntime and numpy:
torch is loaded only by the env underneath, and the flights end as the PyTorch policy's do."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from curiofly.export import onnx_format
from tests.export.conftest import MODEL

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "fly_onnx_policy.py"

# Runs the example as __main__ after a finder that notes, at torch's first import, which files were on
# the stack: torch must come through gymnasium.make and curiofly's env, not from the example itself.
TRACKER = """
import json, runpy, sys, traceback
class Watch:
    first = None
    def find_spec(self, name, path=None, target=None):
        if name == "torch" and Watch.first is None:
            Watch.first = [f.filename for f in traceback.extract_stack() if not f.filename.startswith("<")]
        return None
sys.meta_path.insert(0, Watch())
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
print("TORCH_IMPORT_STACK " + json.dumps(Watch.first))
"""


def _example():
    spec = importlib.util.spec_from_file_location("fly_onnx_policy", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def onnx_file(l2fc_deployable, l2fc_observations, tmp_path_factory) -> Path:
    policy, _, source = l2fc_deployable
    out = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    onnx_format.write_onnx(policy, source, out, l2fc_observations)
    return out


def test_the_example_flies_without_importing_torch_itself(onnx_file) -> None:
    cmd = [sys.executable, "-c", TRACKER, str(EXAMPLE), str(onnx_file), "--episodes", "1", "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    summary = json.loads(lines[-2])
    assert summary["episodes"] == 1 and summary["outcomes"][0] in ("success", "crash", "obstacle_hit")
    stack = json.loads(lines[-1].removeprefix("TORCH_IMPORT_STACK "))  # outermost first
    files = [f for f in stack if "importlib" not in f]
    assert Path(files[-1]).is_relative_to(ROOT / "curiofly" / "envs"), files  # the env imports torch ...
    made = next(i for i, f in enumerate(files) if f.endswith("gymnasium/envs/registration.py"))
    assert made > 0 and set(files[:made]) == {str(EXAMPLE)}, files
    # ... when the example's gymnasium.make loads it: no import of the example's own brings torch in
    assert not any("onnxruntime" in f or "numpy" in f for f in files), files


def test_the_onnx_file_and_the_pytorch_policy_end_every_flight_alike(onnx_file) -> None:
    from curiofly.train.evaluate import load_numpy_policy

    example = _example()
    seed = 1_000_016  # models/l2fc's two flights here: a success and a crash at 1.2 s
    by_onnx = example.fly(example.onnx_policy(str(onnx_file)), 2, seed)
    by_torch = example.fly(load_numpy_policy(MODEL), 2, seed)
    assert [r["outcome"] for r in by_onnx] == [r["outcome"] for r in by_torch]
    assert all(r["steps"] > 100 for r in by_onnx)  # real flights, not spawn crashes


@pytest.mark.slow
def test_the_third_party_check_agrees_with_curiofly_eval() -> None:
    """tools/onnx_third_party_check.py on 5 episodes (minutes: curiofly eval at N = 1 is eager)."""
    cmd = [sys.executable, "tools/onnx_third_party_check.py", str(MODEL), "--episodes", "5", "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=1800)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    rates = result["success_rate"]
    # flights amplify float32-level differences (docs/export.md): rates agree within one flight in five
    assert abs(rates["curiofly_eval"] - rates["gym_fast_onnx"]) <= 0.2
    assert abs(rates["gym_fast_torch"] - rates["gym_fast_onnx"]) <= 0.2
