"""Fly an exported ONNX policy in ``gymnasium.make("curiofly/L2FC-v0")`` with onnxruntime and numpy.

This script imports no torch and needs nothing of the run that trained the policy: the .onnx file maps
the raw 38-number observation to the 4 motor commands (normalisation, the policy's mean and the clip to
[-1, 1] are inside it). The simulator under the Gymnasium id is curiofly's own, which runs on PyTorch.

    curiofly export models/l2fc --format onnx           # writes models/l2fc/export/policy.onnx
    python examples/fly_onnx_policy.py models/l2fc/export/policy.onnx --episodes 50 --seed 1000003

Episodes: ``reset(seed=S)`` once, then plain ``reset()`` after each episode, which continues the env's own
sequence of episodes (spawn cells 1, 2, ..., 12, 1, ...). With the default ``--pool-size 16`` these are
the episodes of ``curiofly eval RUN --num-envs 1 --seed S`` (one copy of the batched env with the same
seed), so the two success rates can be compared (docs/export.md). The single env steps with a numba
kernel that agrees with the batched env's PyTorch step to float32 rounding, not bit for bit; a flight
amplifies such differences (the observed position is rounded to 1 cm), so single episodes may end
differently; ``--batched-step`` steps with the batched env itself.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import onnxruntime as ort

import curiofly  # noqa: F401  # registers the curiofly/... Gymnasium ids (imports neither torch nor gymnasium)


def onnx_policy(path: str) -> Callable[[np.ndarray], np.ndarray]:
    """obs (38,) float32 -> action (4,) float32 in [-1, 1], from the exported file at ``path``."""
    session = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    inp, out = meta.get("input_name", "obs"), meta.get("output_name", "action")

    def act(obs: np.ndarray) -> np.ndarray:
        return session.run([out], {inp: obs[None].astype(np.float32)})[0][0]

    return act


def outcome(episode: dict[str, Any], truncated: bool) -> str:
    """'success', 'obstacle_hit', 'crash' or 'timeout' from the env's end-of-episode ``info["episode"]``."""
    if episode.get("success", 0) > 0.5:
        return "success"
    if episode.get("obstacle_hit", 0) > 0.5:
        return "obstacle_hit"
    if episode.get("crashed", 0) > 0.5:
        return "crash"
    return "timeout" if truncated else "unknown"


def fly(
    act: Callable[[np.ndarray], np.ndarray],
    episodes: int,
    seed: int,
    env_id: str = "curiofly/L2FC-v0",
    pool_size: int = 16,
    **env_kwargs: Any,
) -> list[dict[str, Any]]:
    """Fly ``episodes`` episodes with ``act``; one dict per episode: outcome, steps, return."""
    env = gym.make(env_id, pool_size=pool_size, **env_kwargs)
    results = []
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        steps, total, done = 0, 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            steps, total, done = steps + 1, total + float(reward), terminated or truncated
        results.append({"outcome": outcome(info["episode"], truncated), "steps": steps, "return": total})
        obs, _ = env.reset()
    env.close()
    return results


def summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates over the episodes, as ``curiofly eval --json`` names them, and the outcome of each."""
    n = len(results)
    outcomes = [r["outcome"] for r in results]
    return {
        "episodes": n,
        "success_rate": outcomes.count("success") / n,
        "crash_rate": (outcomes.count("crash") + outcomes.count("obstacle_hit"))
        / n,  # eval: hits are crashes
        "obstacle_hit_rate": outcomes.count("obstacle_hit") / n,
        "timeout_rate": outcomes.count("timeout") / n,
        "mean_return": sum(r["return"] for r in results) / n,
        "mean_length": sum(r["steps"] for r in results) / n,
        "outcomes": outcomes,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("onnx", help="the file `curiofly export RUN --format onnx` wrote")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument(
        "--seed", type=int, default=1_000_003, help="reset seed (curiofly eval's for a seed-0 run)"
    )
    parser.add_argument("--env", default="curiofly/L2FC-v0", help="Gymnasium id of the task the policy flies")
    parser.add_argument("--pool-size", type=int, default=16, help="16: the episodes of curiofly eval")
    parser.add_argument(
        "--batched-step",
        action="store_true",
        help="step with the batched env (curiofly eval's) instead of the single env's fast path",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    args = parser.parse_args()
    kwargs = {"fast": False} if args.batched_step else {}
    results = fly(onnx_policy(args.onnx), args.episodes, args.seed, args.env, args.pool_size, **kwargs)
    for i, r in enumerate(results):
        print(f"episode {i + 1}: {r['outcome']} after {r['steps']} steps, return {r['return']:.1f}")
    s = summary(results)
    print(f"success {100 * s['success_rate']:.1f}% of {s['episodes']} episodes")
    if args.json:
        print(json.dumps(s))


if __name__ == "__main__":
    main()
