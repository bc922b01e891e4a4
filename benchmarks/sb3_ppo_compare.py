"""Training speed of Stable-Baselines3's PPO against curiofly's on the same env, in one run.

Both train on the same batched env (SB3 through ``gymnasium.make_vec(..., "vector_entry_point")`` and a
thin VecEnv adapter, numpy at the edge as SB3 needs), with the same network sizes (two 256-unit tanh
layers per network, separate policy and value networks; SB3's first layer takes all 38 inputs, ours 28
with 10 joining at the second layer: the same FLOPs) and the paper's hyperparameters: rollout 16 x 1024,
15 epochs, minibatch 512, Adam 3e-4 (eps 1e-5), gamma 0.99, lambda 0.95, clip 0.2, entropy 0.01, value
coefficient 1.0, observation normalisation clipped at 5. Differences SB3 cannot express: it clips the
global gradient norm (0.05) rather than each tensor's, standardises advantages per minibatch, learns its
log-std, and clips actions to the Box before the env does.

    .venv/bin/python benchmarks/sb3_ppo_compare.py --task l2fc --json
    .venv/bin/python benchmarks/sb3_ppo_compare.py --task l2fc --sb3-threads 2 --json  # SB3 best on 2 cores

curiofly's update takes a second core by default (``--update-threads``, 0: auto); ``--update-threads 1``
holds it to one.

Both trainers are built and warmed up once; then ``--rounds`` rounds each time one window of
``--iterations`` per library, alternating which goes first, and the ratio is the median of the rounds'
ratios (each compares two windows seconds apart, so a drift of the host's speed cancels). The last line
(with --json) is ``{"curiofly_env_steps_per_s", "sb3_env_steps_per_s", "ratio", "round_ratios", ...}``
(the rates: medians over the rounds).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

import curiofly.envs  # noqa: F401  (registers the Gymnasium ids)
from curiofly.bench.train import TrainBench

ENV_IDS = {"l2fc": "curiofly/L2FC-v0", "hover": "curiofly/Hover-v0"}


class GymnasiumToSB3(VecEnv):
    """A same-step-autoreset `gymnasium.vector.VectorEnv` as an SB3 `VecEnv`."""

    def __init__(self, venv: gymnasium.vector.VectorEnv) -> None:
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seed = self._seeds[0] if getattr(self, "_seeds", None) and self._seeds[0] is not None else None
        obs, _ = self.venv.reset(seed=seed)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * self.num_envs

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        return [getattr(self.venv, method_name)(*args, **kwargs)] * self.num_envs

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


class SB3Bench:
    """SB3's PPO on the batched env, built and warmed up once; `measure` times a window of iterations."""

    def __init__(
        self,
        task: str,
        num_envs: int,
        steps_per_env: int,
        warmup: int,
        threads: int,
        seed: int = 0,
        epochs: int = 15,
        minibatch_size: int = 512,
        env_compile: bool = True,
    ) -> None:
        self.threads, self.rollout = threads, num_envs * steps_per_env
        if threads:
            torch.set_num_threads(threads)
        venv = gymnasium.make_vec(ENV_IDS[task], num_envs=num_envs, vectorization_mode="vector_entry_point",
                                  compile=env_compile)  # fmt: skip
        env = VecNormalize(GymnasiumToSB3(venv), norm_obs=True, norm_reward=False, clip_obs=5.0)
        self.model = PPO(
            "MlpPolicy",
            env,
            n_steps=steps_per_env,
            batch_size=minibatch_size,
            n_epochs=epochs,
            learning_rate=3e-4,
            gamma=0.99,
            gae_lambda=0.95,
            clip_range=0.2,
            ent_coef=0.01,
            vf_coef=1.0,
            max_grad_norm=0.05,
            policy_kwargs={
                "net_arch": {"pi": [256, 256], "vf": [256, 256]},
                "activation_fn": torch.nn.Tanh,
                "log_std_init": 0.0,
            },
            device="cpu",
            seed=seed,
            verbose=0,
        )
        t0 = time.perf_counter()
        if warmup:
            self.model.learn(total_timesteps=warmup * self.rollout)
        self.warmup_s = time.perf_counter() - t0

    def measure(self, iterations: int) -> dict:
        """env-steps/s of ``iterations`` more rollouts + updates."""
        if self.threads:
            torch.set_num_threads(self.threads)
        t0 = time.perf_counter()
        self.model.learn(total_timesteps=iterations * self.rollout, reset_num_timesteps=False)
        total = time.perf_counter() - t0
        return {"env_steps_per_s": iterations * self.rollout / total, "warmup_s": self.warmup_s,
                "threads": torch.get_num_threads()}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Run both benchmarks; print a table and, with --json, one JSON object on the last line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=("l2fc", "hover"), default="l2fc")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps-per-env", type=int, default=1024)
    parser.add_argument(
        "--iterations", type=int, default=1, help="timed rollouts + updates per library and round"
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="alternating timed windows per library (the ratio: their median)",
    )
    parser.add_argument("--no-peaks", dest="peaks", action="store_false",
                        help="skip the matmul-peak probe after each of curiofly's windows")  # fmt: skip
    parser.add_argument("--warmup", type=int, default=1, help="untimed iterations first (env compile)")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads for curiofly (0: torch default)"
    )
    parser.add_argument("--update-threads", type=int, choices=(0, 1, 2), default=0,
                        help="threads of curiofly's PPO update (2: the policy's and the values' "
                        "steps side by side, each with --threads torch threads; 0: auto)")  # fmt: skip
    parser.add_argument("--sb3-threads", type=int, default=None,
                        help="torch threads for SB3 (default: --threads; on an idle 2-core CPU SB3 is "
                        "fastest with 2)")  # fmt: skip
    parser.add_argument("--epochs", type=int, default=15, help="PPO epochs for both (paper: 15)")
    parser.add_argument("--minibatch-size", type=int, default=512, help="for both (paper: 512)")
    parser.add_argument("--matmul-dtype", choices=("auto", "float32", "bfloat16"), default="auto",
                        help="curiofly's matmul dtype (SB3 runs float32)")  # fmt: skip
    parser.add_argument("--env-compile", choices=("on", "off"), default="on", help="torch.compile both envs")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.iterations < 1 or args.warmup < 0:
        parser.error("--rounds and --iterations must be >= 1 and --warmup >= 0")
    sb3_threads = args.threads if args.sb3_threads is None else args.sb3_threads
    torch.set_flush_denormal(True)
    ours_bench = TrainBench(
        "ppo", args.task, args.num_envs, args.steps_per_env, args.warmup, threads=args.threads,
        update_threads=args.update_threads, env_compile=args.env_compile, matmul_dtype=args.matmul_dtype,
        epochs=args.epochs, minibatch_size=args.minibatch_size,
    )  # fmt: skip
    sb3_bench = SB3Bench(args.task, args.num_envs, args.steps_per_env, args.warmup, sb3_threads,
                         epochs=args.epochs, minibatch_size=args.minibatch_size,
                         env_compile=args.env_compile == "on")  # fmt: skip
    # Rounds alternate which library goes first (ABBA...), so that a host whose speed drifts -- this
    # machine's matmul peak has moved 2x within minutes -- slows both alike; each round's ratio compares
    # two windows seconds apart, and the figure is the median of the rounds' ratios.
    ours_rounds: list[dict] = []
    sb3_rounds: list[dict] = []
    ratios: list[float] = []
    for r in range(args.rounds):
        for which in ("ours", "sb3") if r % 2 == 0 else ("sb3", "ours"):
            if which == "ours":
                ours_rounds.append(ours_bench.measure(args.iterations, measure_peaks=args.peaks))
            else:
                sb3_rounds.append(sb3_bench.measure(args.iterations))
        o, b = ours_rounds[-1]["env_steps_per_s"], sb3_rounds[-1]["env_steps_per_s"]
        ratios.append(o / b)
        peak = ours_rounds[-1].get("peak_bfloat16_gflop_per_s") or ours_rounds[-1].get(
            "peak_float32_gflop_per_s"
        )
        peak_text = f"  (matmul peak {peak:.0f} GFLOP/s)" if peak else ""
        print(f"round {r + 1}/{args.rounds}: curiofly {o:>8,.0f}  SB3 {b:>8,.0f} env-steps/s  "
              f"ratio {o / b:5.2f}{peak_text}", flush=True)  # fmt: skip
    ours_rate = statistics.median(x["env_steps_per_s"] for x in ours_rounds)
    sb3_rate = statistics.median(x["env_steps_per_s"] for x in sb3_rounds)
    ratio = statistics.median(ratios)
    print(f"curiofly PPO   {ours_rate:>8,.0f} env-steps/s  (median; threads={ours_rounds[0]['threads']}, "
          f"update threads {ours_rounds[0]['update_threads']}, "
          f"matmuls {ours_rounds[0]['matmul_dtype']})\n"
          f"SB3 PPO        {sb3_rate:>8,.0f} env-steps/s  (median; threads={sb3_rounds[0]['threads']})\n"
          f"ratio          {ratio:>8.2f} x  (median of {args.rounds} rounds' ratios, range "
          f"{min(ratios):.2f}-{max(ratios):.2f}; N={args.num_envs}, T={args.steps_per_env})")  # fmt: skip
    if args.json:
        print(json.dumps({
            "curiofly_env_steps_per_s": ours_rate,
            "sb3_env_steps_per_s": sb3_rate,
            "ratio": ratio,
            "round_ratios": ratios,
            "task": args.task,
            "num_envs": args.num_envs,
            "steps_per_env": args.steps_per_env,
            "iterations": args.iterations,
            "rounds": args.rounds,
            "threads": ours_rounds[0]["threads"],
            "update_threads": ours_rounds[0]["update_threads"],
            "sb3_threads": sb3_rounds[0]["threads"],
            "curiofly": ours_rounds,
            "sb3": sb3_rounds,
        }))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
