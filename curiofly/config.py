"""Frozen configuration dataclasses, one per component (SPEC.md gives every default).

Each component receives only its own sub-config. Derived values are properties, never assigned at run
time. Every field has a docstring: the CLI is generated from them.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import types
import typing
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, TypeVar

__all__ = [
    "RANGE",
    "MotorLayerConfig",
    "Range",
    "SimConfig",
    "VehicleConfig",
    "check_ranges",
    "numeric_fields",
    "ranged",
]

RANGE = "range"
"""Key of a config field's declared `Range` in its dataclass field metadata (see `ranged`)."""

_T = TypeVar("_T")
_INTERVAL = re.compile(r"^([\[(])\s*(\S+)\s*,\s*(\S+)\s*([\])])$")


@dataclass(frozen=True)
class Range:
    """The values a numeric config field allows, written as an interval: '[0, 1]', '(0, inf)',
    '[1, inf)' ('inf' as an open end: any finite number; 'pi' may stand for math.pi).

    >>> Range.parse("(0, 1]").contains(1.0), Range.parse("(0, 1]").contains(0.0)
    (True, False)
    """

    text: str
    low: float
    high: float
    low_closed: bool
    high_closed: bool

    @classmethod
    def parse(cls, text: str) -> Range:
        """The range an interval text describes."""
        m = _INTERVAL.match(text)
        if m is None:
            raise ValueError(f"not an interval: {text!r} (write e.g. '[0, 1]' or '(0, inf)')")

        def bound(word: str) -> float:
            return {"pi": math.pi, "-pi": -math.pi}.get(word, None) or float(word)

        return cls(text, bound(m.group(2)), bound(m.group(3)), m.group(1) == "[", m.group(4) == "]")

    def contains(self, value: float) -> bool:
        """Whether ``value`` (finite, unless an end is a closed infinity) lies in the range."""
        above = value >= self.low if self.low_closed else value > self.low
        below = value <= self.high if self.high_closed else value < self.high
        return bool(above and below)

    def __str__(self) -> str:
        return self.text


def ranged(default: _T, interval: str) -> _T:
    """A dataclass field with ``default`` whose allowed values are ``interval`` (see `Range`); every
    config's ``__post_init__`` checks them with `check_ranges`.

    >>> @dataclass(frozen=True)
    ... class Demo:
    ...     rate: float = ranged(0.5, "(0, 1]")
    ...     def __post_init__(self) -> None:
    ...         check_ranges(self)
    >>> Demo(rate=2.0)
    Traceback (most recent call last):
    ...
    ValueError: Demo.rate must be a number in (0, 1], got 2.0
    """
    return dataclasses.field(default=default, metadata={RANGE: Range.parse(interval)})  # type: ignore[return-value]


@functools.cache
def numeric_fields(cls: Any) -> tuple[tuple[dataclasses.Field, bool, bool, int | None], ...]:
    """The numeric fields of config dataclass ``cls``: (field, int only, None allowed, tuple length:
    None for a scalar, -1 for a tuple of any length). A bool is not numeric."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        tp, optional, length = hints[f.name], False, None
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(tp) if a is not type(None)]
            optional = len(members) < len(typing.get_args(tp))
            tp = members[0] if len(members) == 1 else tp
        if typing.get_origin(tp) is tuple:
            entries = typing.get_args(tp)
            length = -1 if len(entries) == 2 and entries[1] is Ellipsis else len(entries)
            tp = entries[0] if len({a for a in entries if a is not Ellipsis}) == 1 else tp
        if tp in (int, float):
            out.append((f, tp is int, optional, length))
    return tuple(out)


def check_ranges(obj: object) -> None:
    """Raise ValueError naming the first numeric field of config ``obj`` whose value is outside its
    declared `Range` (or of the wrong kind), with the value and the range. A numeric field without a
    declared range is a programming error (TypeError): every one must declare its range."""
    cls: Any = type(obj)
    for f, integer, optional, length in numeric_fields(cls):
        declared = f.metadata.get(RANGE)
        if declared is None:
            raise TypeError(f"{cls.__name__}.{f.name} is numeric but declares no range (use ranged())")
        value = getattr(obj, f.name)
        if value is None and optional:
            continue
        kind = "an int" if integer else "a number"
        if length is not None:
            entries = f"{'' if length < 0 else length} entries" if length != 1 else "one entry"
            fits = isinstance(value, tuple) and (length < 0 and len(value) > 0 or len(value) == length)
            if not fits or not all(_fits(v, integer, declared) for v in value):
                raise ValueError(
                    f"{cls.__name__}.{f.name} must be a tuple of {entries.strip()}, each {kind} in "
                    f"{declared}, got {value!r}"
                )
        elif not _fits(value, integer, declared):
            none = " or None" if optional else ""
            raise ValueError(f"{cls.__name__}.{f.name} must be {kind} in {declared}{none}, got {value!r}")


def _fits(value: Any, integer: bool, declared: Range) -> bool:
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        return False
    return declared.contains(value)


@dataclass(frozen=True)
class VehicleConfig:
    """AscTec Hummingbird as RotorS models it (SPEC §1)."""

    mass: float = ranged(0.716, "(0, inf)")
    """Mass in kg: base 0.68 + 4 rotors x 0.009. Gazebo also mounted a 0.015 kg IMU link (0.731 kg)."""
    inertia: tuple[float, float, float] = ranged((0.007, 0.007, 0.012), "(0, inf)")
    """Diagonal of the body inertia in kg m^2."""
    arm_length: float = ranged(0.17, "(0, inf)")
    """Distance of each rotor hub from the body origin in the body xy plane, m."""
    rotor_height: float = ranged(0.01, "[0, inf)")
    """Height of the rotor hubs above the body origin, m."""
    motor_constant: float = ranged(8.54858e-06, "(0, inf)")
    """k_f: thrust per rotor T = k_f w^2, N/(rad/s)^2."""
    moment_constant: float = ranged(0.016, "(0, inf)")
    """k_m: yaw torque per newton of thrust, m. Rotors 0 and 2 turn cw, 1 and 3 ccw."""
    rotor_drag_coefficient: float = ranged(8.06428e-05, "[0, inf)")
    """Rotor drag F = -|w| c v_perp on each hub, N s/m per rad/s."""
    rolling_moment_coefficient: float = ranged(1e-06, "[0, inf)")
    """Rolling moment M = -|w| c v_perp on the body, per rotor."""
    time_constant_up: float = ranged(0.0125, "(0, inf)")
    """Motor time constant when the command is above the current speed, s."""
    time_constant_down: float = ranged(0.025, "(0, inf)")
    """Motor time constant when the command is below the current speed, s."""
    max_rotor_speed: float = ranged(838.0, "(0, inf)")
    """Motor command clamp, rad/s."""
    gravity: float = ranged(9.8, "(0, inf)")
    """Gravity, m/s^2 (RotorS basic.world; empty.world uses 9.8066)."""
    collision_radius: float = ranged(0.40, "(0, inf)")
    """Horizontal collision radius of the vehicle, m (used by the task for obstacle hits)."""
    ground_rest_height: float = ranged(0.1, "[0, inf)")
    """Height of the body origin above the ground plane when the vehicle stands on its landing gear, m
    (SPEC §1: part of the contact model, not of a task). The task env holds z >= this after every control
    step with the same inelastic, sticking contact as the simulator's plane (position clamped, velocities
    zeroed), so a ground spawn at 0.1 m stands on the ground instead of dropping towards z = 0 before its
    thrust builds up (SPEC §3: full throttle from a ground spawn is at about 0.22 m at step 21), as the
    RotorS model stands on its gear in Gazebo. 0: only the simulator's contact at z = 0. The bare
    simulator (`curiofly.dynamics`) keeps the plane at z = 0."""

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at which four rotors carry the weight: sqrt(m g / 4 k_f) (453.0 rad/s at 0.716 kg)."""
        return math.sqrt(self.mass * self.gravity / (4.0 * self.motor_constant))


@dataclass(frozen=True)
class SimConfig:
    """Time stepping of the batched simulator."""

    dt: float = ranged(0.01, "(0, inf)")
    """Control step, s: the policy acts at 100 Hz (paper)."""
    substeps: int = ranged(1, "[1, inf)")
    """Rigid-body integration substeps per control step. Default from the accuracy/speed measurement in
    docs/simulator.md."""
    motor_substeps: int = ranged(10, "[1, inf)")
    """Motor-model steps per control step: RotorS's physics step, which sets the motor filter's step and its
    one-step force lag. 10 (1 ms) as the MuJoCo reference; 1 (10 ms) as RotorS's basic.world. Must be a
    multiple of ``substeps``."""
    integrator: Literal["rk4", "euler"] = "rk4"
    """'rk4' (classic Runge-Kutta, forces re-evaluated at each stage) or 'euler' (semi-implicit)."""
    dtype: Literal["float32", "float64"] = "float32"
    """Floating-point precision of the state."""
    compile: bool = False
    """Fuse the control step with torch.compile (needs a C++ compiler on CPU; much faster for large N).
    A task env compiles its whole step, physics included, and takes this as its default when its own
    ``compile`` is None; in training the run's ``env_compile`` decides."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.motor_substeps % self.substeps:
            raise ValueError(
                f"SimConfig.motor_substeps must be a positive multiple of substeps={self.substeps}, "
                f"got {self.motor_substeps!r}"
            )
        if self.integrator not in ("rk4", "euler"):
            raise ValueError(f"SimConfig.integrator must be 'rk4' or 'euler', got {self.integrator!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"SimConfig.dtype must be 'float32' or 'float64', got {self.dtype!r}")

    @property
    def physics_dt(self) -> float:
        """Length of one integration substep, s."""
        return self.dt / self.substeps


@dataclass(frozen=True)
class MotorLayerConfig:
    """The authors' command layer between the policy's action and the motor model (SPEC §2)."""

    damping_time: float = ranged(0.25, "(0, inf)")
    """Time constant of the low-pass filter on sqrt(u), s (same up and down)."""
    noise_theta: float = ranged(0.15, "[0, 1]")
    """Ornstein-Uhlenbeck mean reversion of the multiplicative motor noise, per control step."""
    noise_sigma: float = ranged(0.01, "[0, inf)")
    """Ornstein-Uhlenbeck noise scale, per control step. 0 disables the noise."""
    speed_scale: float = ranged(1000.0, "(0, inf)")
    """Motor speed command per unit of thrust command, rad/s."""
    min_speed: float = ranged(150.0, "[0, inf)")
    """Lower clip of the motor speed command, rad/s."""
    max_speed: float = ranged(800.0, "(0, inf)")
    """Upper clip of the motor speed command, rad/s."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if not self.min_speed < self.max_speed:
            raise ValueError(
                f"MotorLayerConfig.min_speed must be in [0, max_speed={self.max_speed}), "
                f"got {self.min_speed!r}"
            )

    def filter_gain(self, dt: float) -> float:
        """c = min(1, 4 dt / damping_time): 0.16 at dt = 0.01 s."""
        return min(1.0, 4.0 * dt / self.damping_time)


# ----------------------------------------------------------------------------------------------------------
# Task environments (SPEC §3): L2FC and Hover. Appended section, owned by the task-env code (curiofly/envs).
# ----------------------------------------------------------------------------------------------------------

__all__ += ["HoverConfig", "L2FCConfig", "ObstacleSpec", "TaskConfig"]


class ObstacleSpec(NamedTuple):
    """What the step core, the reward and the renderer read of a task's obstacles (`obstacle_spec`)."""

    number: int  # obstacles placed, 1..3
    radius: float  # m
    reward_weight: float  # r_obs = weight D / mean(D)
    mean_floor: float  # floor of mean(D)
    leaky: bool  # the authors' never-cleared accumulator
    near_weight: float = 0.0  # r_near = -weight sum_j max(0, 1 - clearance_j / margin)
    near_margin: float = 1.0  # m
    course_weight: float = 0.0  # r_near also -weight sum_j closeness of the closest approach ahead
    course_horizon: float = 1.5  # s
    near_goal_radius: float | None = None  # m: r_near's obstacle parts scaled by min(1, goal distance / it)


def _check_choice(obj: object, name: str, allowed: tuple[str, ...]) -> None:
    """Raise ValueError unless ``obj.name`` is one of ``allowed``."""
    value = getattr(obj, name)
    if value not in allowed:
        raise ValueError(f"{type(obj).__name__}.{name} must be one of {allowed}, got {value!r}")


@dataclass(frozen=True)
class TaskConfig:
    """Fields shared by the L2FC and Hover tasks (SPEC §3); defaults from the authors' code unless marked.

    Every step count below counts environment steps of ``SimConfig.dt`` (100 Hz), also with
    ``action_repeat`` > 1.
    """

    goal: tuple[float, float, float] = ranged((0.0, 0.0, 1.5), "(-inf, inf)")
    """Goal position (x, y, z), m. Rewards, yaw target and success region are taken relative to it."""
    yaw_freeze_half_width: float = ranged(0.5, "(0, inf)")
    """Within this distance of the goal in both x and y, the desired yaw keeps its last value, m."""
    spawn_yaw_half_range: float = ranged(math.pi, "[0, pi]")
    """Spawn yaw is uniform in [-v, v), rad (SPEC: [-pi, pi))."""
    spawn_tilt_deg: float = ranged(0.0, "[0, 90]")
    """Random spawn tilt: roll and pitch uniform in [-v, v] degrees. 0 (default) spawns level [choice]."""
    obs_position_resolution: float = ranged(0.01, "[0, inf)")
    """Observed position (obs 0-2) is rounded to multiples of this, m. 0 disables the rounding."""
    goal_distance_obs: Literal["3d", "xy"] = "3d"
    """Observation entry 37: '3d' the Euclidean distance to the goal (the authors' code) [choice]; 'xy'
    the distance in the XY plane, as the paper's text says."""
    action_resolution: float = ranged(0.0, "[0, inf)")
    """The action is rounded to multiples of this before the command layer (the authors' code rounded the
    sampled action to 0.01). The learner's log-probability keeps the unrounded sample. 0 (default): no
    rounding."""
    position_truncation: float = ranged(0.0, "[0, inf)")
    """The position that enters the reward terms, the crash rules (obstacle distances included) and the
    success region is truncated towards zero to multiples of this, m (the authors' code truncated it to
    cm: 0.01). The observation, the yaw target and the episode metrics keep the exact position. 0
    (default): exact."""
    yaw_target: Literal["atan2", "authors"] = "atan2"
    """Desired yaw and yaw error. 'atan2' (default): psi_d = atan2(g_y - y, g_x - x), e_psi wrapped to
    (-pi, pi]. 'authors': the authors' psi_d = arctan((g_y - y) / (g_x - x)), which is the bearing only for
    x < g_x (for x > g_x it points away from the goal), and e_psi = psi - psi_d unwrapped (in
    (-3 pi / 2, 3 pi / 2)); the observation's rotation matrix is the same either way for the same psi_d."""

    reward_pos_scale: float = ranged(10.0, "(-inf, inf)")
    """Per-axis position score p = scale (1 - |error| / norm)."""
    reward_pos_norm_xy: float = ranged(10.0, "(0, inf)")
    """Norm of the x and y position scores, m."""
    reward_pos_norm_z: float = ranged(5.0, "(0, inf)")
    """Norm of the z position score, m."""
    reward_pos_limit_xy: float = ranged(5.0, "(0, inf)")
    """An x or y error above this scores ``reward_pos_outside`` instead, m."""
    reward_pos_limit_z: float = ranged(2.0, "(0, inf)")
    """A z error above this scores ``reward_pos_outside`` instead, m."""
    reward_pos_outside: float = ranged(-1.0, "(-inf, inf)")
    """Per-axis score of an axis whose error exceeds its limit."""
    reward_att_deg_divisor: float = ranged(25.0, "(0, inf)")
    """r_att = -(|roll| + |pitch| + |yaw error|) / divisor, with the angles in degrees."""
    reward_yaw_weight: float = ranged(1.0, "[0, inf)")
    """r_yaw = -weight |yaw error| (rad)."""
    reward_yaw_radius: float | None = ranged(None, "(0, inf)")
    """With a value R (m): the yaw error costs (r_yaw and r_att's |yaw error| part) fully within R of the
    goal (XY distance) and fade linearly to nothing at 2 R, so that a vehicle far from the goal is not
    paid to make its yaw turn at once. The fast preset's flights that spawn facing away from the goal
    (|e_psi| > 90 deg) turn within ~1 s, drifting 0.6 m meanwhile, and hit obstacles three times as
    often as the others (docs/results.md). The success rule still needs |e_psi| < 0.1 in the goal region.
    None (default): everywhere, as the paper."""
    reward_lin_vel_weight: float = ranged(0.3, "(-inf, inf)")
    """r_vel includes +weight ||v|| (the authors' code rewards motion) [choice: as the code]."""
    reward_ang_vel_weight: float = ranged(0.06, "(-inf, inf)")
    """r_vel includes +weight ||omega||."""
    reward_progress_xy_weight: float = ranged(0.0, "(-inf, inf)")
    """r_prog includes weight (v_xy . u_xy), u_xy the horizontal unit vector from the vehicle to the goal
    (v in m/s): the horizontal speed towards the goal. Summed over an episode it is weight / dt times
    the horizontal distance gained, a potential-based shaping (Ng et al. 1999) that pays for progress
    and not for lingering. 0 (default): the paper has no such term (this project's shaping, see
    docs/paper-vs-code.md)."""
    reward_across_speed_weight: float = ranged(0.0, "[0, inf)")
    """r_prog includes -weight |v_xy - (v_xy . u_xy) u_xy|: the horizontal speed across the line to the
    goal costs. A policy paid only for the speed towards the goal (above) can fly sideways at no cost, and
    the fast preset's policies spiral in, sweeping wide arcs (and obstacles) around the goal
    (docs/results.md). 0 (default): not in the paper."""
    reward_overspeed_weight: float = ranged(0.0, "[0, inf)")
    """r_prog includes -weight max(0, |v_xy| - ``reward_speed_limit``): horizontal speed above the limit
    costs, whatever its direction. The fast preset's obstacle hits come in the first seconds of a flight,
    at the flight's top speed, on obstacles beside the line to the goal (docs/results.md): a slower
    flight leaves more time to steer round them. At a weight of at least ``reward_progress_xy_weight``,
    speed towards the goal above the limit no longer pays. 0 (default): not in the paper."""
    reward_speed_limit: float = ranged(2.0, "(0, inf)")
    """Horizontal speed above which the overspeed part of r_prog costs, m/s."""
    reward_progress_z_weight: float = ranged(0.0, "(-inf, inf)")
    """r_prog includes weight v_z sign(goal z - z): the climb (or descent) towards the goal's altitude,
    potential-based like the horizontal part. A ground spawn must climb at full throttle from its first
    step to clear the ground rule (``grace_steps``); this term pays for the climb step by step. 0
    (default): not in the paper."""
    reward_takeoff_weight: float = ranged(0.0, "[0, inf)")
    """r_prog includes weight mean(u) while z <= ``ground_altitude``, u the four motor commands in [0, 1]:
    the climb of a vehicle still on the ground, where v_z is 0 below lift-off throttle and the climb term
    above has no gradient to give (a ground spawn needs u >= 0.9 on every motor from its first step).
    Below ``ground_altitude`` the ground rule ends the episode after ``grace_steps``, so the term pays only
    during a take-off. 0 (default): not in the paper."""
    reward_takeoff_form: Literal["mean", "min"] = "mean"
    """What the take-off part of r_prog pays for: 'mean' (default), the mean of the four motor commands;
    'min', the lowest of them. A ground spawn clears the ground rule only with every motor at >= 90 %,
    and with 'mean' a policy can trade throttle on one opposite pair of rotors for a yaw torque at a
    quarter of the pay per motor: the fast preset's PPO+HCM policies that failed to take off did so,
    turning towards the goal on the ground (docs/results.md). 'min' pays only for what lifts the
    vehicle."""
    reward_wall_weight: float = ranged(0.0, "[0, inf)")
    """r_near includes -weight sum_(x, y) max(0, 1 - c / reward_wall_margin), c the clearance to the
    arena's wall on that axis (``arena_half_width`` - |x|): a cost that grows as the vehicle nears the
    out-of-bounds rule, before it ends the episode. Beyond 5 m from the goal the position score of an
    axis is flat (``reward_pos_outside``), so nothing else pays a vehicle that spawns near a wall for
    moving away from it, and the out-of-bounds crashes of the fast preset's policies start from spawns
    near a wall (docs/results.md). 0 (default): not in the paper."""
    reward_wall_margin: float = ranged(2.0, "(0, inf)")
    """Clearance to a wall below which the wall part of r_near starts, m."""
    crash_reward: float = ranged(-10.0, "(-inf, inf)")
    """Reward of a crash step; replaces the whole step reward (see ``terminal_reward``)."""
    success_reward: float = ranged(500.0, "(-inf, inf)")
    """Reward of the success step; replaces the whole step reward (see ``terminal_reward``)."""
    terminal_reward: Literal["replace", "authors"] = "replace"
    """'replace' (default): the crash / success reward replaces the whole step reward (the paper's
    equation). 'authors': it replaces only r_pos + r_att, and r_yaw + r_vel + r_obs are still added,
    evaluated at the copy's next episode start (the authors' code computed them after the reset): r_vel is
    then 0 (a start is at rest), r_yaw is that of the start's yaw, r_obs that of the start's obstacles (see
    ``L2FCConfig.obstacle_accumulator``). ``info["reward_terms"]`` still reports the terminal state's
    terms. Truncation (the time limit) is unaffected."""

    max_altitude: float = ranged(5.0, "(0, inf)")
    """Crash when z >= this, m."""
    arena_half_width: float = ranged(10.0, "(0, inf)")
    """Crash when |x| or |y| >= this (world frame), m."""
    max_tilt_deg: float = ranged(80.0, "(0, 180]")
    """Crash when |roll| or |pitch| exceeds this while z <= ``tilt_check_altitude``, degrees."""
    tilt_check_altitude: float = ranged(0.4, "[0, inf)")
    """Altitude at or below which the tilt rule applies, m."""
    ground_altitude: float = ranged(0.2, "[0, inf)")
    """Crash when z <= this after the grace period, m."""
    grace_steps: int = ranged(20, "[0, inf)")
    """The ground rule applies from step ``grace_steps + 1`` of an episode on (the authors' 20 steps)."""

    success_half_width_xy: float = ranged(0.5, "(0, inf)")
    """Success region: |x - goal_x| and |y - goal_y| below this, m."""
    success_half_height: float = ranged(0.25, "(0, inf)")
    """Success region: |z - goal_z| below this, m."""
    success_max_yaw_error: float = ranged(0.1, "(0, inf)")
    """Success region: |yaw error| below this, rad."""
    hold_steps: int = ranged(200, "[1, inf)")
    """Steps inside the success region that end the episode with success (2 s at 100 Hz) [choice: 200]."""
    hold_consecutive: bool = False
    """True: the steps must be consecutive (leaving restarts the count). False (default): counted within
    the episode, restarting only at a reset [choice]."""
    hold_across_episodes: bool = False
    """True: the counter is not restarted at a reset either, so it runs over the copy's whole life (the
    authors' code: once it has reached ``hold_steps``, every later step inside the region is a success).
    Needs ``hold_consecutive`` False. The 'authors' preset pairs it with the authors' per-algorithm
    ``hold_steps`` (100 for ppo-hcm, 200 otherwise)."""
    success_yaw_signed: bool = False
    """Compare the signed yaw error e_psi < ``success_max_yaw_error`` in the success region, as the
    authors' code did (any large negative error passes). False (default): |e_psi|."""
    time_limit: int = ranged(3000, "[1, inf)")
    """Episodes are truncated (not terminated) after this many steps (30 s at 100 Hz) [choice]."""
    action_repeat: int = ranged(1, "[1, inf)")
    """Environment steps per action (the authors ran 2). Terminal events of every sub-step are kept."""

    motor: MotorLayerConfig = MotorLayerConfig()
    """The motor command layer between action and motor model (SPEC §2)."""

    visitation_half_width: float = ranged(10.0, "(0, inf)")
    """The visitation grid covers [-v, v]^2 m of the XY plane."""
    visitation_cell: float = ranged(0.1, "(0, inf)")
    """Cell size of the visitation grid, m."""

    @property
    def num_obstacles(self) -> int:
        """Number of obstacles (0 for tasks without obstacles)."""
        return 0

    @property
    def obstacle_spec(self) -> ObstacleSpec | None:
        """The task's obstacles, or None for a task without any."""
        return None

    def __post_init__(self) -> None:
        check_ranges(self)
        for name in ("hold_consecutive", "hold_across_episodes", "success_yaw_signed"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{type(self).__name__}.{name} must be a bool, got {getattr(self, name)!r}")
        if self.hold_consecutive and self.hold_across_episodes:
            raise ValueError(
                f"{type(self).__name__}: hold_consecutive and hold_across_episodes exclude each other "
                "(the authors' counter restarted neither on leaving the region nor at a reset)"
            )
        _check_choice(self, "goal_distance_obs", ("3d", "xy"))
        _check_choice(self, "yaw_target", ("atan2", "authors"))
        _check_choice(self, "terminal_reward", ("replace", "authors"))
        if not isinstance(self.motor, MotorLayerConfig):
            raise ValueError(f"{type(self).__name__}.motor must be a MotorLayerConfig, got {self.motor!r}")
        if self.goal[2] >= self.max_altitude:
            raise ValueError(
                f"{type(self).__name__}.goal: z must be below max_altitude={self.max_altitude}, "
                f"got {self.goal[2]}"
            )

    @property
    def visitation_cells(self) -> int:
        """Cells per axis of the visitation grid (200 by default)."""
        return round(2 * self.visitation_half_width / self.visitation_cell)


@dataclass(frozen=True)
class L2FCConfig(TaskConfig):
    """Task L2FC: reach and hold the goal from a spawn on the 5..10 m ring past three obstacles (SPEC §3)."""

    spawn_inner_half_width: float = ranged(5.0, "(0, inf)")
    """Inner half-width of the square spawn ring, m: cells of the 4 x 4 grid outside its central four."""
    spawn_outer_half_width: float = ranged(10.0, "(0, inf)")
    """Outer half-width of the square spawn ring, m."""
    stagger_sectors: bool = True
    """True: copy i starts its cycle at cell (i mod 12) + 1, so a batch covers all cells from the first
    reset; False: every copy starts at cell 1. Each copy then cycles 1..12, one cell per reset. (Ours:
    the authors ran one env, whose cycle started at cell 1; declared in docs/paper-vs-code.md.)"""
    ground_spawn_probability: float = ranged(0.5, "[0, 1]")
    """Probability of a spawn on the ground (at ``ground_spawn_z``)."""
    ground_spawn_z: float = ranged(0.1, "[0, inf)")
    """Altitude of a ground spawn, m."""
    spawn_z_range: tuple[float, float] = ranged((0.1, 3.0), "[0, inf)")
    """An air spawn has z uniform in this range, m."""

    obstacles: int = ranged(3, "[0, 3]")
    """Number of obstacles, 0..3 (the observation has three slots; unused slots read zero)."""
    obstacle_radius: float = ranged(0.25, "(0, inf)")
    """Radius of the vertical cylinders, m. A hit: XY distance below radius + vehicle collision radius."""
    obstacle_fraction_numerators: tuple[int, int] = ranged((10, 44), "[0, inf)")
    """Obstacle j sits at f_j p_spawn + o_j with f_j drawn uniformly from {lo, ..., hi} / denominator."""
    obstacle_fraction_denominator: int = ranged(50, "[1, inf)")
    """Denominator of the fractions f_j."""
    obstacle_first_on_line: bool = True
    """True: the first obstacle has no offset (it lies on the line from spawn to goal)."""
    obstacle_offset_half_width: float = ranged(2.0, "[0, inf)")
    """Offsets o_j are uniform in [-v, v]^2, m."""
    obstacle_min_separation: float = ranged(0.75, "[0, inf)")
    """Minimum XY distance between obstacles, m."""
    obstacle_min_dist_spawn: float = ranged(1.0, "[0, inf)")
    """Minimum XY distance of an obstacle from the spawn point, m (checked for the first obstacle too,
    unless ``obstacle_check_first`` is False)."""
    obstacle_min_dist_goal: float = ranged(1.0, "[0, inf)")
    """Minimum XY distance of an obstacle from the goal (the origin by default), m."""
    obstacle_check_first: bool = True
    """Check the first obstacle's distances to the spawn point and the goal like the others'. False: skip
    them, as the authors' code did (the first obstacle could then spawn inside the vehicle: an obstacle
    hit on the first step)."""
    obstacle_max_draws: int = ranged(1000, "[1, inf)")
    """Redraws of an obstacle before placement gives up with an error (a sign of impossible constraints)."""
    reward_obstacle_weight: float = ranged(0.01, "[0, inf)")
    """r_obs = weight D / mean(D): D the sum of XY distances to the obstacles, the mean over the episode."""
    reward_obstacle_mean_floor: float = ranged(1e-6, "(0, inf)")
    """Floor of the running mean of D in r_obs."""
    reward_near_weight: float = ranged(0.0, "[0, inf)")
    """r_near = -weight sum_j max(0, 1 - c_j / reward_near_margin), c_j the clearance to obstacle j (XY
    distance to its centre minus the hit distance, radius + vehicle collision radius): a penalty that
    grows as the vehicle closes in on an obstacle, before the hit ends the episode. 0 (default): the paper
    has no such term (this project's shaping, docs/paper-vs-code.md)."""
    reward_near_margin: float = ranged(1.0, "(0, inf)")
    """Clearance below which r_near starts, m (the proximity part and the course part alike)."""
    reward_course_weight: float = ranged(0.0, "[0, inf)")
    """r_near includes -weight sum_j max(0, 1 - m_j / reward_near_margin) (1 - t_j / reward_course_horizon),
    over the obstacles the vehicle is closing in on (0 < t_j < horizon): m_j the clearance at the closest
    approach if the vehicle held its present XY velocity, t_j the time to it. Unlike the proximity part,
    which costs whatever the motion, this costs being on course to hit an obstacle soon, so flying past
    one is free and the cost comes before the hit, while there is time to turn. 0 (default): not in the
    paper (this project's shaping, docs/paper-vs-code.md)."""
    reward_course_horizon: float = ranged(1.5, "(0, inf)")
    """Time to the closest approach beyond which the course part of r_near is 0, s."""
    reward_near_goal_radius: float | None = ranged(None, "(0, inf)")
    """r_near's obstacle parts (proximity and course, not the walls) fade out towards the goal: scaled by
    min(1, d / radius), d the XY distance to the goal. An obstacle may stand 1 m from the goal (SPEC §3),
    closer than the hit distance plus reward_near_margin, so without the fade holding at the goal itself
    costs every step, and a policy can settle beside the goal region instead of holding in it
    (docs/results.md). None (default): no fade."""
    obstacle_accumulator: Literal["episode", "leaky"] = "episode"
    """r_obs's accumulator. 'episode' (default): D is this step's sum of the three XY distances, its running
    mean restarts with every episode. 'leaky': the authors' accumulator, never cleared: D_t = d_1 + ... +
    d_t, the sum of every step's distance sum since the env was built (or last reset with a seed), and
    r_obs = weight D_t / mean(D_1 .. D_t), the mean over the same steps, neither restarted at an episode
    end (r_obs then tends to 2 x weight)."""

    @property
    def num_obstacles(self) -> int:
        """Number of obstacles."""
        return self.obstacles

    @property
    def obstacle_spec(self) -> ObstacleSpec | None:
        """The obstacles' settings (None with ``obstacles`` 0)."""
        if not self.obstacles:
            return None
        return ObstacleSpec(
            self.obstacles,
            self.obstacle_radius,
            self.reward_obstacle_weight,
            self.reward_obstacle_mean_floor,
            self.obstacle_accumulator == "leaky",
            self.reward_near_weight,
            self.reward_near_margin,
            self.reward_course_weight,
            self.reward_course_horizon,
            self.reward_near_goal_radius,
        )

    def __post_init__(self) -> None:
        super().__post_init__()  # checks every field's range, this class's too
        if not self.spawn_inner_half_width < self.spawn_outer_half_width <= self.arena_half_width:
            raise ValueError(
                "L2FCConfig.spawn_outer_half_width must be > spawn_inner_half_width "
                f"({self.spawn_inner_half_width}) and <= arena_half_width ({self.arena_half_width}), "
                f"got {self.spawn_outer_half_width!r}"
            )
        low, high = self.spawn_z_range
        if not low <= high < self.max_altitude:
            raise ValueError(
                f"L2FCConfig.spawn_z_range must satisfy 0 <= low <= high < max_altitude={self.max_altitude}, "
                f"got {self.spawn_z_range!r}"
            )
        if self.ground_spawn_z >= self.max_altitude:
            raise ValueError(
                f"L2FCConfig.ground_spawn_z must be below max_altitude, got {self.ground_spawn_z}"
            )
        lo, hi = self.obstacle_fraction_numerators
        if not lo <= hi:
            raise ValueError(
                f"L2FCConfig.obstacle_fraction_numerators must be ints 0 <= lo <= hi, "
                f"got {self.obstacle_fraction_numerators!r}"
            )
        for name in ("stagger_sectors", "obstacle_first_on_line", "obstacle_check_first"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"L2FCConfig.{name} must be a bool, got {getattr(self, name)!r}")
        _check_choice(self, "obstacle_accumulator", ("episode", "leaky"))


@dataclass(frozen=True)
class HoverConfig(TaskConfig):
    """Task Hover: the L2FC vehicle, reward and success, no obstacles, spawn within 2 m of the goal."""

    spawn_radius: float = ranged(2.0, "(0, inf)")
    """Spawn uniformly in the ball of this radius around the goal, m."""
    spawn_min_z: float = ranged(0.5, "[0, inf)")
    """Spawn points below this altitude are redrawn, m (keeps spawns clear of the ground and tilt rules;
    Hover is this project's task, declared in docs/paper-vs-code.md)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.spawn_min_z >= self.goal[2] + self.spawn_radius:
            raise ValueError(
                f"HoverConfig.spawn_min_z must be below goal z + spawn_radius "
                f"({self.goal[2] + self.spawn_radius}), got {self.spawn_min_z!r}"
            )
