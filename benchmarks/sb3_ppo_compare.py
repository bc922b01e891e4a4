"""Training speed of Stable-Baselines3's PPO against curiofly's on the same env, in one run.

Both train on the same batched env (SB3 through ``gymnasium.make_vec(..., "vector_entry_point")`` and a
thin VecEnv adapter, numpy at the edge as SB3 needs), with the same network sizes (two 256-unit tanh
layers per network, separate policy and value networks; SB3's first layer takes all 38 inputs, ours 28
with 10 joining at the second layer: the same FLOPs) and the paper's hyperparameters: rollout 16 x 1024,
15 epochs, minibatch 512, Adam 3e-4 (eps 1e-5), gamma 0.99, lambda 0.95, clip 0.2, entropy 0.01, value
coefficient 1.0, observation normalisation clipped at 5. Differences SB3 cannot express: it clips the
global gradient norm (0.05) rather than each tensor's, standardises advantages per minibatch, learns its
log-std, and clips actions to the Box before the env does.

    .venv/bin/python benchmarks/sb3_ppo_compare.py --task l2fc --iterations 3 --json
    .venv/bin/python benchmarks/sb3_ppo_compare.py --task l2fc --sb3-threads 2 --json  # SB3 best on 2 cores

The last line (with --json) is ``{"curiofly_env_steps_per_s", "sb3_env_steps_per_s", "ratio", ...}``.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

import curiofly.envs  # noqa: F401  (registers the Gymnasium ids)
from curiofly.bench.train import bench_train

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


def bench_sb3(
    task: str,
    num_envs: int,
    steps_per_env: int,
    iterations: int,
    warmup: int,
    seed: int = 0,
    epochs: int = 15,
    minibatch_size: int = 512,
    env_compile: bool = True,
) -> dict:
    """env-steps/s of SB3 PPO training (rollout + update) over ``iterations`` rollouts after ``warmup``."""
    venv = gymnasium.make_vec(ENV_IDS[task], num_envs=num_envs, vectorization_mode="vector_entry_point",
                              compile=env_compile)  # fmt: skip
    env = VecNormalize(GymnasiumToSB3(venv), norm_obs=True, norm_reward=False, clip_obs=5.0)
    model = PPO(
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
    rollout = num_envs * steps_per_env
    t0 = time.perf_counter()
    if warmup:
        model.learn(total_timesteps=warmup * rollout)
    warmup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.learn(total_timesteps=iterations * rollout, reset_num_timesteps=False)
    total = time.perf_counter() - t0
    return {"env_steps_per_s": iterations * rollout / total, "warmup_s": warmup_s,
            "threads": torch.get_num_threads()}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Run both benchmarks; print a table and, with --json, one JSON object on the last line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=("l2fc", "hover"), default="l2fc")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps-per-env", type=int, default=1024)
    parser.add_argument("--iterations", type=int, default=3, help="timed rollouts + updates per library")
    parser.add_argument("--warmup", type=int, default=1, help="untimed iterations first (env compile)")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads for curiofly (0: torch default)"
    )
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
    sb3_threads = args.threads if args.sb3_threads is None else args.sb3_threads
    torch.set_flush_denormal(True)
    ours = bench_train(
        "ppo", args.task, args.num_envs, args.steps_per_env, args.iterations, args.warmup,
        threads=args.threads, env_compile=args.env_compile, matmul_dtype=args.matmul_dtype,
        epochs=args.epochs, minibatch_size=args.minibatch_size,
    )  # fmt: skip
    print(f"curiofly PPO   {ours['env_steps_per_s']:>8,.0f} env-steps/s  (threads={ours['threads']}, "
          f"matmuls {ours['matmul_dtype']})", flush=True)  # fmt: skip
    if sb3_threads:
        torch.set_num_threads(sb3_threads)
    sb3 = bench_sb3(args.task, args.num_envs, args.steps_per_env, args.iterations, args.warmup,
                    epochs=args.epochs, minibatch_size=args.minibatch_size,
                    env_compile=args.env_compile == "on")  # fmt: skip
    print(
        f"SB3 PPO        {sb3['env_steps_per_s']:>8,.0f} env-steps/s  (threads={sb3['threads']})", flush=True
    )
    ratio = ours["env_steps_per_s"] / sb3["env_steps_per_s"]
    print(f"ratio          {ratio:>8.2f} x  (N={args.num_envs}, T={args.steps_per_env})")
    if args.json:
        print(json.dumps({
            "curiofly_env_steps_per_s": ours["env_steps_per_s"],
            "sb3_env_steps_per_s": sb3["env_steps_per_s"],
            "ratio": ratio,
            "task": args.task,
            "num_envs": args.num_envs,
            "steps_per_env": args.steps_per_env,
            "iterations": args.iterations,
            "threads": ours["threads"],
            "sb3_threads": sb3["threads"],
            "curiofly": ours,
            "sb3": sb3,
        }))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
