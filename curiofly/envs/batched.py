"""The batched task env: N copies of L2FC or Hover on one torch device, with automatic reset.

Hot loop: one call of the pure step core (`curiofly.envs.core`), compiled with torch.compile when asked,
plus a scatter-add into the visitation grid. Random numbers are drawn outside the core, in blocks:

- motor noise: a (K, R, N, 4) block of standard normals, one slice per step;
- episode starts: a pool of K pre-drawn starts per copy; copy i's e-th episode (e counted from 0 since the
  last seeded reset) uses slot e mod K, drawn for cell (offset_i + e) mod 12. Every K steps the slots used
  up since the last refill are redrawn (a copy uses at most one start per step, so the pool never runs
  dry), which keeps the rare rejection-sampling loops out of the per-step cost.

Two generators (spawn stream, motor-noise stream) are seeded from the seed, so a seed fixes every episode,
and turning motor noise off leaves the spawns unchanged.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from curiofly.config import HoverConfig, L2FCConfig, SimConfig, TaskConfig, VehicleConfig
from curiofly.dynamics.rotors import RotorGeometry
from curiofly.dynamics.state import VehicleState
from curiofly.envs.core import (
    FRESH_DIM,
    NUM_METRICS,
    StepOutput,
    TaskState,
    build_step_core,
    dense_state,
    fresh_rows,
    grounded_rows,
    unpack_fresh,
)
from curiofly.envs.motor_layer import MotorLayerState
from curiofly.envs.observation import ACT_DIM, OBS_DIM
from curiofly.envs.reward import REWARD_TERMS
from curiofly.envs.spawn import NUM_SECTORS, sample_starts

__all__ = ["DEFAULT_POOL_SIZE", "EPISODE_KEYS", "METRIC_KEYS", "BatchedQuadEnv", "make_env"]

METRIC_KEYS = ("err_x", "err_y", "err_z", "err_roll", "err_pitch", "err_yaw", "dist_goal", "dist_obstacles")
"""Episode means in ``info["episode"]`` (m and rad): |x|, |y|, |z - z_goal| errors, |roll|, |pitch|,
|yaw error|, 3-D distance to the goal, mean XY distance to the obstacles (NaN without obstacles)."""
EPISODE_KEYS = (
    "done",
    "return",
    "length",
    "crashed",
    "crash_reason",
    "obstacle_hit",
    "success",
    *METRIC_KEYS,
)
"""Keys of ``info["episode"]``, each (N,); valid where ``done``."""
assert len(METRIC_KEYS) == NUM_METRICS


DEFAULT_POOL_SIZE = 16
"""Pre-drawn episode starts per copy (`BatchedQuadEnv`'s ``pool_size``) unless told: what a seed's episodes
are drawn with, so every evaluation since the first has used it (training takes a larger pool)."""

COMPILE_MIN_ENVS = 256
"""With ``compile=None`` the step core is compiled from this many copies on (below, eager is faster
than the compile wait is worth)."""


class BatchedQuadEnv:
    """N copies of a task env on one device; tensors in, tensors out, finished copies reset in place.

    Args:
        config: `L2FCConfig` or `HoverConfig`.
        num_envs: N, copies stepped together.
        device: torch device of every tensor.
        seed: seed used by the first `reset` when it gets none.
        sim: time stepping (``dt``, substeps, integrator, dtype).
        vehicle: vehicle constants.
        compile: fuse the step core (physics, motor layer, reward, termination, reset) with torch.compile
            (fullgraph). None: on when ``sim.compile`` asks for it, else from 256 copies. The first step
            then compiles (tens of seconds on CPU); if compiling fails the env warns and runs eager.
        check_actions: validate shape, dtype and finiteness of the actions at every step.
        pool_size: K, pre-drawn episode starts per copy (and steps per motor-noise block). Every K steps
            the used starts are redrawn in one batch, whose cost is mostly fixed: a larger K spreads it
            over more steps (docs/performance.md).

    >>> env = make_env("hover", num_envs=2, compile=False)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    torch.Size([2, 38])
    >>> obs, reward, terminated, truncated, info = env.step(torch.zeros(2, 4))
    >>> sorted(info["reward_terms"])
    ['r_att', 'r_near', 'r_obs', 'r_pos', 'r_prog', 'r_vel', 'r_yaw']
    """

    obs_dim: int = OBS_DIM
    act_dim: int = ACT_DIM

    def __init__(
        self,
        config: TaskConfig,
        num_envs: int,
        device: str | torch.device = "cpu",
        seed: int = 0,
        sim: SimConfig | None = None,
        vehicle: VehicleConfig | None = None,
        compile: bool | None = None,
        check_actions: bool = True,
        pool_size: int = DEFAULT_POOL_SIZE,
    ) -> None:
        if not isinstance(config, (L2FCConfig, HoverConfig)):
            raise TypeError(f"config must be an L2FCConfig or HoverConfig, got {type(config).__name__}")
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if not isinstance(pool_size, int) or pool_size < 1:
            raise ValueError(f"pool_size must be an int >= 1, got {pool_size!r}")
        if not isinstance(seed, int):
            raise ValueError(f"seed must be an int, got {seed!r}")
        self.config = config
        self.task: Literal["l2fc", "hover"] = "l2fc" if isinstance(config, L2FCConfig) else "hover"
        self.sim = sim or SimConfig()
        self.vehicle = vehicle or VehicleConfig()
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.dtype = torch.float64 if self.sim.dtype == "float64" else torch.float32
        self.check_actions = check_actions
        self.pool_size = pool_size
        self.seed = seed

        geo = RotorGeometry.build(self.vehicle, self.device, self.dtype)
        self._eager_core = build_step_core(config, self.vehicle, self.sim, geo)
        if compile is None:  # the env compiles its whole step, physics included: sim.compile means that here
            compile = self.sim.compile or num_envs >= COMPILE_MIN_ENVS
        self.compiled = bool(compile)
        # The C++ wrapper replaces inductor's Python glue (buffer allocation, views): ~50 us less per step.
        options: dict[str, Any] = {"cpp_wrapper": True} if self.device.type == "cpu" else {}
        self._core = (
            torch.compile(self._eager_core, fullgraph=True, dynamic=False, options=options)
            if self.compiled
            else self._eager_core
        )

        self._spawn_gen = torch.Generator(device=self.device)
        self._noise_gen = torch.Generator(device=self.device)
        n, k, r = num_envs, pool_size, config.action_repeat
        self._pool = torch.zeros(n, k, FRESH_DIM, device=self.device, dtype=self.dtype)
        self._noise = torch.zeros(k, r, n, 4, device=self.device, dtype=self.dtype)
        self._block_pos = 0
        self._refill_base = torch.zeros(n, dtype=torch.int64, device=self.device)
        stagger = getattr(config, "stagger_sectors", False)
        arange = torch.arange(n, device=self.device)
        self._sector_offset = arange % NUM_SECTORS if stagger else torch.zeros_like(arange)
        cells = config.visitation_cells
        self._visitation = torch.zeros(cells, cells, dtype=torch.int64, device=self.device)
        self._state: TaskState | None = None
        self._reset_starts: Tensor | None = None  # the last reset's starts (N, FRESH_DIM), until a step

    @property
    def state(self) -> TaskState | None:
        """The full task state of the N copies (None before the first `reset`)."""
        return self._state

    @state.setter
    def state(self, value: TaskState) -> None:
        """Replace the state (tests and tools construct states this way); stored as dense copies, the
        layout the compiled step expects, so that a constructed state does not trigger a recompile."""
        self._state = dense_state(value)

    # ------------------------------------------------------------------------------------------- random

    def _seed_generators(self, seed: int) -> None:
        spawn_seed, noise_seed = np.random.SeedSequence(seed).generate_state(2, dtype=np.uint64).tolist()
        self._spawn_gen.manual_seed(spawn_seed)
        self._noise_gen.manual_seed(noise_seed)

    def _draw_noise(self) -> None:
        if self.config.motor.noise_sigma > 0:
            self._noise = torch.randn(
                self._noise.shape, generator=self._noise_gen, device=self.device, dtype=self.dtype
            )
        self._block_pos = 0

    def _refill(self, mask: Tensor, resets: Tensor) -> None:
        """Redraw the pool slots where ``mask`` (N, K), each for the episode number that will next use it."""
        rows, slots = mask.nonzero(as_tuple=True)
        if rows.numel() == 0:
            return
        k = self.pool_size
        base = resets[rows]
        episode = base + torch.remainder(slots - base, k)  # next episode number mapped to this slot
        sectors = torch.remainder(self._sector_offset[rows] + episode, NUM_SECTORS)
        starts = sample_starts(self.config, sectors, self._spawn_gen, self.dtype)
        self._pool[rows, slots] = fresh_rows(starts, self.config)

    def _refill_used(self, resets: Tensor) -> None:
        """Redraw the slots used since the last refill (at most K per copy)."""
        k = self.pool_size
        used = (resets - self._refill_base).clamp(max=k)  # (N,)
        offset = torch.remainder(torch.arange(k, device=self.device) - self._refill_base[:, None], k)
        self._refill(offset < used[:, None], resets)
        self._refill_base = resets.clone()

    # --------------------------------------------------------------------------------------------- API

    def reset(self, seed: int | None = None, noise_seed: int | None = None) -> tuple[Tensor, dict[str, Any]]:
        """Start a new episode in every copy.

        With a seed (or at the first reset, which uses the constructor's seed) the random streams are
        reseeded and every copy's spawn cycle restarts, so the same seed gives the same episodes. Without
        one, the streams and cycles continue. ``noise_seed`` then reseeds the motor-noise stream alone:
        the same spawns and obstacles under another draw of the motor noise (is a failure the spawn's or
        chance?).

        Returns:
            obs (N, 38) and an info dict (empty).
        """
        n, k = self.num_envs, self.pool_size
        if seed is not None or self.state is None:
            self._seed_generators(self.seed if seed is None else int(seed))
            resets = torch.zeros(n, dtype=torch.int64, device=self.device)
            self._refill(torch.ones(n, k, dtype=torch.bool, device=self.device), resets)
            self._refill_base = resets
        else:
            resets = self.state.resets
            self._refill_used(resets)
        slot = torch.remainder(resets, k)
        rows = self._pool[torch.arange(n, device=self.device), slot]  # (N, FRESH_DIM)
        state, obs = unpack_fresh(rows, resets + 1)
        self._refill_used(state.resets)
        if noise_seed is not None:
            self._noise_gen.manual_seed(_noise_stream_seed(int(noise_seed)))
        self._draw_noise()
        self.state = state
        self._reset_starts = rows  # (their pool slots are redrawn already)
        return obs.clone(), {}

    def horizon_reset(self) -> Tensor:
        """Start a new episode in every copy, on the ground, level, with yaw 0: the authors' "horizon"
        reset, which their run loop did at the start of every rollout (SPEC §10; the trainer calls this
        with ``TrainConfig.horizon_reset``).

        Each copy takes its next start of the spawn cycle (XY and obstacles as drawn) at z =
        ``ground_spawn_z`` (Hover: the vehicle's ``ground_rest_height``). The episodes it cuts short end
        unreported (no done flag, no episode statistics), as in the authors' logs. A success counter
        kept with ``hold_across_episodes`` and the 'leaky' obstacle accumulator carry over, as they do at
        every reset; the random streams continue.

        Returns:
            obs (N, 38) of the new starts.

        Raises:
            RuntimeError: if `reset` was never called.
        """
        if self.state is None:
            raise RuntimeError("call reset() before horizon_reset()")
        old = self.state
        self._refill_used(old.resets)
        slot = torch.remainder(old.resets, self.pool_size)
        rows = self._pool[torch.arange(self.num_envs, device=self.device), slot]  # (N, FRESH_DIM)
        ground_z = getattr(self.config, "ground_spawn_z", self.vehicle.ground_rest_height)
        rows = grounded_rows(rows, self.config, ground_z)
        state, obs = unpack_fresh(rows, old.resets + 1)
        if self.config.hold_across_episodes:
            state = state._replace(hold=old.hold)
        obstacles = self.config.obstacle_spec
        if obstacles is not None and obstacles.leaky:
            state = state._replace(obstacle_leak=old.obstacle_leak)
        self._refill_used(state.resets)
        self.state = state
        self._reset_starts = rows
        return obs.clone()

    def _check(self, actions: Any) -> Tensor:
        shape = f"({self.num_envs}, {ACT_DIM})"
        if isinstance(actions, np.ndarray):
            actions = torch.from_numpy(actions)
        if not isinstance(actions, Tensor):
            raise ValueError(f"actions must be a float tensor of shape {shape}, got {type(actions).__name__}")
        if tuple(actions.shape) != (self.num_envs, ACT_DIM):
            raise ValueError(f"actions must have shape {shape}, got {tuple(actions.shape)}")
        if not actions.is_floating_point():
            raise ValueError(f"actions must be a floating-point tensor of shape {shape}, got {actions.dtype}")
        return actions  # finiteness is checked inside the step core (one fused reduction)

    def _run_core(self, actions: Tensor) -> StepOutput:
        assert self.state is not None
        args = (self.state, actions, self._noise[self._block_pos], self._pool)
        try:
            return self._core(*args)
        except Exception as exc:  # a missing compiler etc.: keep working, eagerly
            if self._core is self._eager_core:
                raise
            warnings.warn(f"torch.compile of the env step failed, running eager: {exc!r:.300}", stacklevel=3)
            self._core, self.compiled = self._eager_core, False
            return self._core(*args)

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict[str, Any]]:
        """Apply ``actions`` (N, 4) in [-1, 1] (clipped) for ``action_repeat`` environment steps.

        Returns:
            obs (N, 38) -- a fresh start's observation for copies that ended --, reward (N,),
            terminated (N,) bool, truncated (N,) bool (time limit only; never both), and info with
            ``final_obs`` (N, 38), ``reward_terms`` (one (N,) tensor per term) and ``episode`` (a dict of (N,)
            tensors, valid where ``episode["done"]``; see `EPISODE_KEYS`).

        Raises:
            ValueError: if ``actions`` is not a finite floating-point (N, 4) tensor.
            RuntimeError: if `reset` was never called.
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self.check_actions:
            actions = self._check(actions)
        actions = actions.to(device=self.device, dtype=self.dtype)
        if self._block_pos == self.pool_size:
            self._refill_used(self.state.resets)
            self._draw_noise()
        out = self._run_core(actions)
        self._reset_starts = None
        if self.check_actions and not bool(out.actions_finite):  # nothing is committed on bad input
            raise ValueError(f"actions of shape ({self.num_envs}, {ACT_DIM}) must be finite (got NaN or inf)")
        self._block_pos += 1
        self._state = out.state
        self._visitation.view(-1).index_add_(0, out.visit_index.reshape(-1), out.visit_weight.reshape(-1))
        ep = out.episode
        episode = {
            "done": ep.done,
            "return": ep.ret,
            "length": ep.length,
            "crashed": ep.crashed,
            "crash_reason": ep.crash_reason,
            "obstacle_hit": ep.obstacle_hit,
            "success": ep.success,
        }
        episode.update(zip(METRIC_KEYS, ep.means.unbind(1), strict=True))
        info = {
            "final_obs": out.final_obs,
            "reward_terms": dict(zip(REWARD_TERMS, out.terms, strict=True)),
            "episode": episode,
        }
        return out.obs, out.reward, out.terminated, out.truncated, info

    # ------------------------------------------------------------------------ episode starts (training)

    def episode_starts(self) -> Tensor:
        """The start (N, FRESH_DIM) each copy's present episode began from, as `set_next_starts` takes
        it. Exact for the copies whose episode began at the last `reset` or `step`: a start's pool slot
        is redrawn at a later refill, so read it then.

        Raises:
            RuntimeError: if `reset` was never called.
        """
        if self.state is None:
            raise RuntimeError("call reset() before episode_starts()")
        if self._reset_starts is not None:  # a reset redraws the slots it used at once
            return self._reset_starts.clone()
        slot = torch.remainder(self.state.resets - 1, self.pool_size)
        return self._pool[torch.arange(self.num_envs, device=self.device), slot].clone()

    def set_next_starts(self, mask: Tensor, starts: Tensor) -> None:
        """Make ``starts`` (N, FRESH_DIM; rows of `episode_starts`) the next episode's start of every copy
        where ``mask`` (N,) bool is set, in place of its pre-drawn one: spawn, yaw and obstacle layout;
        the motor noise is the stream's. A training device (`curiofly.train.start_retry`): the copy's
        episode counter runs on, so its later fresh starts keep their place in the cell cycle.

        Raises:
            RuntimeError: if `reset` was never called.
            ValueError: for a pool of one start per copy (its one slot holds the present episode's start).
        """
        if self.state is None:
            raise RuntimeError("call reset() before set_next_starts()")
        if self.pool_size < 2:
            raise ValueError(
                f"set_next_starts needs a pool of at least 2 starts per copy, got {self.pool_size}"
            )
        rows = torch.arange(self.num_envs, device=self.device)
        slot = torch.remainder(self.state.resets, self.pool_size)
        nxt = self._pool[rows, slot]
        self._pool[rows, slot] = torch.where(mask.to(self.device)[:, None], starts.to(nxt), nxt)

    # ----------------------------------------------------------------------------------- checkpoints

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue these episodes exactly: the task state of every
        copy (in-flight episodes, motor-layer filter and OU noise, obstacle layouts, spawn-cycle
        counters), the pre-drawn starts and noise block with their positions, both generators and the
        visitation grid. None-valued before the first `reset`.

        >>> env = make_env("hover", num_envs=2, compile=False)
        >>> _ = env.reset(seed=0); _ = env.step(torch.zeros(2, 4))
        >>> twin = make_env("hover", num_envs=2, compile=False)
        >>> twin.load_state_dict(env.state_dict())
        >>> bool((env.step(torch.zeros(2, 4))[0] == twin.step(torch.zeros(2, 4))[0]).all())
        True
        """
        state = self._state
        task = None
        if state is not None:
            task = {
                "vehicle": {k: v.clone() for k, v in state.vehicle._asdict().items()},
                "motor": {k: v.clone() for k, v in state.motor._asdict().items()},
                **{k: v.clone() for k, v in state._asdict().items() if k not in ("vehicle", "motor")},
            }
        return {
            "kind": "batched_quad_env",
            "num_envs": self.num_envs,
            "pool_size": self.pool_size,
            "task_state": task,
            "pool": self._pool.clone(),
            "noise": self._noise.clone(),
            "block_pos": self._block_pos,
            "refill_base": self._refill_base.clone(),
            "spawn_generator": self._spawn_gen.get_state(),
            "noise_generator": self._noise_gen.get_state(),
            "visitation": self._visitation.clone(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (an env of the same task config and num_envs). The pool size
        is the saved one: it is a buffer size, not part of the task, and a state saved with another (an
        older default) continues exactly as it would have."""
        if state.get("kind") != "batched_quad_env":
            raise ValueError(f"not a BatchedQuadEnv state (kind={state.get('kind')!r})")
        if state["num_envs"] != self.num_envs:
            raise ValueError(f"env state has num_envs={state['num_envs']}, this env {self.num_envs}")
        noise_shape = (state["pool_size"], self.config.action_repeat, self.num_envs, 4)
        if tuple(state["noise"].shape) != noise_shape:
            raise ValueError(
                f"env state's motor-noise block {tuple(state['noise'].shape)} does not fit this env's "
                f"{noise_shape} (action_repeat must match)"
            )
        self.pool_size = int(state["pool_size"])
        kw = {"device": self.device}
        self._pool = state["pool"].to(dtype=self.dtype, **kw)
        self._noise = state["noise"].to(dtype=self.dtype, **kw)
        self._block_pos = int(state["block_pos"])
        self._refill_base = state["refill_base"].to(**kw)
        self._spawn_gen.set_state(state["spawn_generator"])
        self._noise_gen.set_state(state["noise_generator"])
        self._visitation = state["visitation"].to(**kw)
        self._reset_starts = None
        task = state["task_state"]
        if task is None:
            self._state = None
            return
        rest = {k: v.to(**kw) for k, v in task.items() if k not in ("vehicle", "motor")}
        self.state = TaskState(
            VehicleState(**{k: v.to(**kw) for k, v in task["vehicle"].items()}),
            MotorLayerState(**{k: v.to(**kw) for k, v in task["motor"].items()}),
            **rest,
        )

    # --------------------------------------------------------------------------------------- extras

    @property
    def visitation(self) -> Tensor:
        """(C, C) int64 counts of environment steps per XY cell, x index first (200 x 200 cells of 0.1 m
        over [-10, 10]^2 by default). Steps outside the grid are not counted."""
        return self._visitation

    def reset_visitation(self) -> None:
        """Zero the visitation grid."""
        self._visitation.zero_()

    @property
    def spawn_sector(self) -> Tensor:
        """(N,) int64 spawn cell 1..12 of each copy's current episode (L2FC; 0 for Hover)."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        if self.task != "l2fc":
            return torch.zeros_like(self.state.resets)
        return torch.remainder(self._sector_offset + self.state.resets - 1, NUM_SECTORS) + 1

    def __repr__(self) -> str:
        return (
            f"BatchedQuadEnv(task={self.task!r}, num_envs={self.num_envs}, device={str(self.device)!r}, "
            f"compiled={self.compiled})"
        )


def _noise_stream_seed(noise_seed: int) -> int:
    """The motor-noise generator's seed for `BatchedQuadEnv.reset`'s ``noise_seed``: drawn from its own
    seed sequence, so it never repeats a seed's own noise stream by accident."""
    return int(np.random.SeedSequence([noise_seed, 1]).generate_state(1, dtype=np.uint64)[0])


def make_env(
    task: Literal["l2fc", "hover"],
    num_envs: int,
    device: str | torch.device = "cpu",
    seed: int = 0,
    config: L2FCConfig | HoverConfig | None = None,
    sim: SimConfig | None = None,
    vehicle: VehicleConfig | None = None,
    compile: bool | None = None,
    pool_size: int = DEFAULT_POOL_SIZE,
) -> BatchedQuadEnv:
    """Build the batched env of a task.

    Args:
        task: ``"l2fc"`` or ``"hover"``.
        num_envs: N copies.
        device: torch device.
        seed: seed of the first reset when `reset` gets none.
        config: the task's config (default: its defaults); must match ``task``.
        sim: time stepping; vehicle: vehicle constants.
        compile: torch.compile the step core (None: on from 256 copies).
        pool_size: pre-drawn episode starts per copy (`BatchedQuadEnv`).

    >>> env = make_env("l2fc", num_envs=4, compile=False)
    >>> obs, _ = env.reset(seed=1)
    >>> tuple(obs.shape), env.obs_dim, env.act_dim
    ((4, 38), 38, 4)
    """
    expected: dict[str, type[L2FCConfig] | type[HoverConfig]] = {"l2fc": L2FCConfig, "hover": HoverConfig}
    if task not in expected:
        raise ValueError(f"task must be 'l2fc' or 'hover', got {task!r}")
    cfg: TaskConfig = config if config is not None else expected[task]()
    if not isinstance(cfg, expected[task]):
        raise ValueError(
            f"config for task {task!r} must be a {expected[task].__name__}, got {type(cfg).__name__}"
        )
    return BatchedQuadEnv(
        cfg,
        num_envs,
        device=device,
        seed=seed,
        sim=sim,
        vehicle=vehicle,
        compile=compile,
        pool_size=pool_size,
    )
