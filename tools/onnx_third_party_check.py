"""The third-party check of issue 15: an exported ONNX file, flown with onnxruntime alone in the Gymnasium
env, against ``curiofly eval`` on the same seed.

1. ``curiofly export MODEL --format onnx`` (into a temporary folder);
2. ``curiofly eval MODEL --num-envs 1 --episodes K --seed S --json`` on a copy of the folder (eval writes
   into it): one copy of the batched env, the episodes one after another (in a child process, beside 3
   and 4);
3. ``examples/fly_onnx_policy.py``'s ``fly`` with the ONNX file (onnxruntime) in ``gymnasium.make(
   "curiofly/L2FC-v0")``, ``reset(seed=S)`` once: the same episodes as 2 (the single env draws them as
   the batched env with N = 1 and ``pool_size=16`` does);
4. the same ``fly`` with the PyTorch policy of ``curiofly eval`` (`load_numpy_policy`): episode by episode
   the outcomes of 3 and 4 must be identical.

    .venv/bin/python tools/onnx_third_party_check.py models/l2fc --episodes 50 --json

The last line (with --json) is one JSON object: the three success rates, the episodes where 3 and 4
differ, and the times.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _example():
    spec = importlib.util.spec_from_file_location("fly_onnx_policy", ROOT / "examples" / "fly_onnx_policy.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _start(*args: str) -> subprocess.Popen:
    """``curiofly ARGS`` as a child process (stdout and stderr captured)."""
    cmd = [sys.executable, "-m", "curiofly.cli", *args]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> str:
    """The stdout of a `_start`ed command; SystemExit with its stderr if it failed."""
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, proc.args))} failed ({proc.returncode}): {err.strip()}")
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="a run or model folder")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument(
        "--seed", type=int, default=1_000_003, help="curiofly eval's default for a seed-0 run"
    )
    parser.add_argument("--env", default="curiofly/L2FC-v0")
    parser.add_argument(
        "--step",
        nargs="+",
        default=["fast"],
        choices=["fast", "batched"],
        help="the single env's step: its fast path (default) and/or the batched env's",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    example = _example()
    out: dict = {"model": args.model, "episodes": args.episodes, "seed": args.seed}
    with tempfile.TemporaryDirectory() as tmp:
        onnx_path = Path(tmp) / "policy.onnx"
        t = time.perf_counter()
        out["export_output"] = _finish(
            _start("export", args.model, "--format", "onnx", "--out", str(onnx_path))
        )
        out["export_s"] = time.perf_counter() - t
        # curiofly eval (one env copy: its episodes one after another) runs beside the Gymnasium flights
        copy = Path(tmp) / "model"
        shutil.copytree(args.model, copy, ignore=shutil.ignore_patterns("export", "eval", "figures"))
        t_eval = time.perf_counter()
        evaluating = _start("eval", str(copy), "--num-envs", "1", "--episodes", str(args.episodes), "--seed",
                            str(args.seed), "--trajectories", "0", "--json")  # fmt: skip

        import torch

        from curiofly.train.evaluate import load_numpy_policy

        torch.set_num_threads(1)
        policies = {"onnx": example.onnx_policy(str(onnx_path)), "torch": load_numpy_policy(args.model)}
        runs: dict[str, list] = {}
        for step in args.step:
            for name, act in policies.items():
                t = time.perf_counter()
                runs[f"gym_{step}_{name}"] = example.fly(act, args.episodes, args.seed, args.env,
                                                         fast=step == "fast")  # fmt: skip
                out[f"gym_{step}_{name}_s"] = time.perf_counter() - t

        evaluation = json.loads(_finish(evaluating).strip().splitlines()[-1])
        out["eval_s"] = time.perf_counter() - t_eval
    sums = {key: example.summary(r) for key, r in runs.items()}
    for key in ("success_rate", "crash_rate", "obstacle_hit_rate", "timeout_rate", "mean_length"):
        out[key] = {"curiofly_eval": evaluation[key], **{name: s[key] for name, s in sums.items()}}
    for step in args.step:
        a, b = runs[f"gym_{step}_onnx"], runs[f"gym_{step}_torch"]
        out[f"{step}_onnx_vs_torch_differing_episodes"] = [
            i for i, (x, y) in enumerate(zip(a, b, strict=True)) if x["outcome"] != y["outcome"]
        ]
        out[f"{step}_onnx_vs_torch_same_length_episodes"] = sum(
            x["steps"] == y["steps"] for x, y in zip(a, b, strict=True)
        )
        out[f"{step}_outcomes_onnx"] = sums[f"gym_{step}_onnx"]["outcomes"]
    print("success rate: " + ", ".join(f"{k} {v:.3f}" for k, v in out["success_rate"].items()))
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
