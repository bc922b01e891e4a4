"""The networks' input features: the obstacles nearest first, the goal-frame features, the
collision-course features and the range features.

All are learner choices computed from the task's observation (off by default), so they add no
information; the trainer, evaluation, the model folder and the exports all apply them to the raw
observation before normalisation.

**Obstacles nearest first** (`NetConfig.obstacle_order` 'nearest'). The task's observation keeps its
obstacles in their spawn order, and slot 0 is always the one on the spawn-goal line (SPEC §3). A policy
then learns a manoeuvre for slot 0 and little for slots 1 and 2, which stand in its way less often
(docs/results.md). Sorting the three (dx, dy, dist) triplets by dist puts the obstacle nearest the
vehicle in slot 0 whichever it is; a stable sort, so ties keep the task's order.

**Goal-frame features** (`NetConfig.goal_frame_features`).

The task's observation (SPEC §3, `curiofly.envs.observation`) mixes two frames: the attitude (9-17) is
expressed relative to the heading that points at the goal (the yaw replaced by the yaw error), while the
position (0-2) and the obstacle offsets (28-36) are world-frame, and the velocity (3-5) is body-frame.
Whether an obstacle lies across the vehicle's path is then a product of a position-dependent rotation
with the obstacle's offset -- a bilinear function that the paper's split MLP sees only one tanh layer
deep (the obstacles join at its second layer). These nine features compute it exactly from the 38
entries, so they add no information, only an easier form of it (a learner choice, off by default):

| feature | content |
|---|---|
| 0-5 | per obstacle j: (along, across) = its XY offset in the goal frame: x towards the goal, y to the left |
| 6-8 | linear velocity in the goal frame: rotation block (9-17) times body velocity (3-5) |

The goal frame's x axis is u = -p / max(|p|, `GOAL_FRAME_MIN_RADIUS`) with p the XY position: the unit
vector to the goal outside that radius, shrinking to zero inside it (where the direction to the goal
swings with every centimetre), so the features stay continuous everywhere. Outside it, u is exactly the
heading the observation's yaw error is measured from, so both blocks share one frame.

**Collision-course features** (`NetConfig.collision_features`). Whether the vehicle will hit obstacle j
on its present course is a further nonlinear step from the goal-frame features: with o_j its XY offset
and v the XY velocity (both in the goal frame), the time of closest approach t_j = o_j . v / |v|^2
(clipped to [0, `COLLISION_HORIZON`] s: 0 for an obstacle behind, the horizon for one far ahead) and the
miss distance |o_j - v t_j| at that time. Six entries, (miss, time) per obstacle slot, appended after
the goal-frame features when both are on; a straight-line prediction, again no new information.

With `NetConfig.collision_path` 'turning' the same six entries predict an arc instead: the present
speed held while the velocity turns at its present rate Omega = (v x a)_z / |v|^2, a the XY
acceleration in the goal frame, R (dv_body / dt + omega x v_body) from the observation's velocity change
(6-8, over one 0.01 s control step), angular velocity (18-20) and rotation block. The path is sampled
every `TURNING_STEP` s up to the horizon and the closest sample gives (miss, time).

**Range features** (`NetConfig.range_features`, the number of rays R). The three obstacle slots are
listed per slot, so what a network learns about one slot does not serve the others (the shuffle and the
nearest-first order only permute them). A range finder's view is the same whatever order the obstacles
come in: R rays from the vehicle's XY position, evenly spaced in the goal frame (ray 0 towards the goal,
counter-clockwise), each giving the distance d to the first collision circle it meets (the task's hit
distance `RANGE_HIT_RADIUS` around an obstacle's centre, SPEC §3), capped at `RANGE_MAX`, as the
proximity 1 - d / `RANGE_MAX` in [0, 1] (0: nothing within reach on that ray, 1: touching). The frame's
direction swings at the goal, so within `RANGE_FADE_RADIUS` of it the proximities fade linearly to 0,
continuous there (no obstacle stands within 1 m of the goal). A slot whose distance reads 0 holds no
obstacle (Hover's three), so on Hover every ray reads 0. Again no new information.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from curiofly.envs.observation import MAX_OBSTACLES, OBS_DIM, OBS_INDEX
from curiofly.nets.config import NetConfig

__all__ = [
    "COLLISION_DIM",
    "COLLISION_HORIZON",
    "COLLISION_MIN_SPEED_SQ",
    "CONTROL_DT",
    "GOAL_FRAME_DIM",
    "GOAL_FRAME_MIN_RADIUS",
    "ObservationFeatures",
    "RANGE_FADE_RADIUS",
    "RANGE_HIT_RADIUS",
    "RANGE_MAX",
    "collision_features",
    "goal_frame_features",
    "obstacles_nearest_first",
    "range_features",
    "turn_rate",
]

GOAL_FRAME_DIM = 2 * MAX_OBSTACLES + 3
"""Features `goal_frame_features` appends: (along, across) per obstacle slot, then the velocity."""
COLLISION_DIM = 2 * MAX_OBSTACLES
"""Features `collision_features` appends: (miss distance, time of closest approach) per obstacle slot."""
COLLISION_HORIZON = 3.0
"""s: the time of closest approach is clipped to [0, this]: beyond it a straight line predicts nothing."""
COLLISION_MIN_SPEED_SQ = 1e-4
"""(m/s)^2: |v|^2 is floored here, so that a hovering vehicle gets t at 0 or the horizon and a miss distance
equal to the obstacle's distance, continuously."""
CONTROL_DT = 0.01
"""s: one environment step at SPEC's 100 Hz, the interval of the observation's velocity change."""
TURNING_STEP = 0.1
"""s: the sampling interval of the turning path (`collision_features` with ``turning``)."""
TURNING_MAX_RATE = 3.0
"""rad/s: the turn rate is clipped to +-this (at low speed, a small acceleration reads as a fast turn)."""
TURNING_MIN_SPEED_SQ = 0.04
"""(m/s)^2: |v|^2 is floored here in the turn rate (below 0.2 m/s the path is nearly straight)."""
GOAL_FRAME_MIN_RADIUS = 0.5
"""m: inside this XY distance from the goal the goal frame's axes shrink instead of swinging (the
observation's heading is frozen within 0.5 m of the goal for the same reason, SPEC §3)."""
RANGE_MAX = 4.0
"""m: the range features' reach; a ray that meets no collision circle within it reads proximity 0."""
RANGE_HIT_RADIUS = 0.65
"""m: the collision circle the rays meet, SPEC §3's obstacle hit distance (0.25 m cylinder + 0.40 m)."""
RANGE_FADE_RADIUS = 1.0
"""m: within this XY distance from the goal the range features fade linearly to 0 (module docstring)."""
RANGE_DTYPE = torch.float64
"""The range features are computed in float64 from the float32 observation, then rounded: where a ray
grazes a collision circle the entry distance t - sqrt(r^2 - miss^2) has an infinite slope, and float32
rounding of the obstacle offsets moved proximities by up to 1.4e-5, more than the 1e-5 the exports are
held to (docs/export.md). The C export computes them in double too."""


def _check_width(obs: Tensor, what: str) -> None:
    if not torch.jit.is_tracing() and obs.shape[-1] != OBS_DIM:  # (an export traces a fixed width)
        raise ValueError(f"{what} needs the {OBS_DIM}-entry observation, got shape {tuple(obs.shape)}")


def obstacles_nearest_first(obs: Tensor) -> Tensor:
    """Raw observations (..., 38) -> the same with the obstacle slots (28-36) sorted by XY distance.

    >>> obs = torch.zeros(38)
    >>> obs[28:37] = torch.tensor([3.0, 0.0, 3.0, 0.0, 1.0, 1.0, 2.0, 0.0, 2.0])
    >>> obstacles_nearest_first(obs)[28:37].tolist()
    [0.0, 1.0, 1.0, 2.0, 0.0, 2.0, 3.0, 0.0, 3.0]
    """
    _check_width(obs, "obstacles_nearest_first")
    index = OBS_INDEX["obstacles"]
    slots = _obstacle_slots(obs)  # (..., M, 3) (dx, dy, dist)
    # Ranks by comparisons rather than a sort (ONNX has no stable sort): slot j's rank is the number of
    # slots nearer than it, or as near and before it; the one-hot of the ranks then permutes the slots.
    dist = slots[..., 2]  # (..., M)
    before = torch.ones(MAX_OBSTACLES, MAX_OBSTACLES, device=obs.device).tril(-1)  # [j, k] = k < j
    nearer = (dist.unsqueeze(-1) > dist.unsqueeze(-2)).to(obs.dtype)  # (..., M, M) [j, k]: d_k < d_j
    tied = (dist.unsqueeze(-1) == dist.unsqueeze(-2)).to(obs.dtype) * before
    rank = (nearer + tied).sum(-1)  # (..., M)
    to_rank = (rank.unsqueeze(-1) == torch.arange(MAX_OBSTACLES, device=obs.device)).to(obs.dtype)
    slots = to_rank.transpose(-1, -2) @ slots  # (..., M, 3): row r is the slot of rank r
    return torch.cat((obs[..., : index.start], slots.flatten(-2), obs[..., index.stop :]), dim=-1)


def _obstacle_slots(obs: Tensor) -> Tensor:
    """Raw observations (..., 38) -> their obstacle slots (..., M, 3): (dx, dy, dist) each."""
    return obs[..., OBS_INDEX["obstacles"]].unflatten(-1, (MAX_OBSTACLES, 3))


def _obstacle_offsets(obs: Tensor, min_radius: float) -> tuple[Tensor, Tensor, Tensor]:
    """(along, across, radius) of raw observations (..., 38): each obstacle slot's XY offset (..., M) in
    the frame whose x axis is -p / max(|p|, ``min_radius``) (p the XY position; its y axis is the x axis
    turned left), and |p| (..., 1)."""
    p = obs[..., 0:2]  # (..., 2) world XY
    radius = p.norm(dim=-1, keepdim=True)  # (..., 1)
    ux, uy = (-p / radius.clamp_min(min_radius)).unbind(-1)  # (...,) x axis of the goal frame
    obstacles = _obstacle_slots(obs)  # (..., M, 3)
    dx, dy = obstacles[..., 0], obstacles[..., 1]  # (..., M) world-frame offsets
    along = dx * ux.unsqueeze(-1) + dy * uy.unsqueeze(-1)  # (..., M)
    across = dy * ux.unsqueeze(-1) - dx * uy.unsqueeze(-1)  # (..., M)
    return along, across, radius


def goal_frame_features(obs: Tensor) -> Tensor:
    """Raw observations (..., 38) -> their goal-frame features (..., `GOAL_FRAME_DIM`) (module docstring).

    >>> obs = torch.zeros(38)
    >>> obs[0] = 5.0                           # at x = 5 m: the goal lies along -x
    >>> obs[28:30] = torch.tensor([-2.0, 1.0])  # obstacle 0 at (3, 1): 2 m ahead, 1 m to the right
    >>> obs[9:18] = torch.eye(3).flatten()      # level, facing the goal
    >>> obs[3] = 1.5                            # flying forwards at 1.5 m/s
    >>> goal_frame_features(obs)[[0, 1, 6, 7, 8]].tolist()
    [2.0, -1.0, 1.5, 0.0, 0.0]
    """
    _check_width(obs, "goal_frame_features")
    along, across, _ = _obstacle_offsets(obs, GOAL_FRAME_MIN_RADIUS)
    rot = obs[..., OBS_INDEX["rotation"]].unflatten(-1, (3, 3))  # (..., 3, 3) body -> goal frame
    vel = (rot @ obs[..., OBS_INDEX["lin_vel_body"]].unsqueeze(-1)).squeeze(-1)  # (..., 3)
    return torch.cat((torch.stack((along, across), dim=-1).flatten(-2), vel), dim=-1)


def collision_features(obs: Tensor, goal_frame: Tensor | None = None, turning: bool = False) -> Tensor:
    """Raw observations (..., 38) -> their collision-course features (..., `COLLISION_DIM`) (module
    docstring); ``goal_frame``: their `goal_frame_features`, when already computed; ``turning``: along
    the turning path instead of the straight line.

    >>> obs = torch.zeros(38)
    >>> obs[0] = 5.0                            # at x = 5 m: the goal lies along -x
    >>> obs[28:30] = torch.tensor([-2.0, 0.5])  # obstacle 0 at (3, 0.5): 2 m ahead, 0.5 m to the right
    >>> obs[31:33] = torch.tensor([1.0, 0.0])   # obstacle 1 1 m behind
    >>> obs[34:36] = torch.tensor([-9.0, 0.0])  # obstacle 2 9 m ahead
    >>> obs[9:18] = torch.eye(3).flatten()      # level, facing the goal
    >>> obs[3] = 1.0                            # flying forwards at 1 m/s
    >>> [round(v, 3) for v in collision_features(obs).tolist()]
    [0.5, 2.0, 1.0, 0.0, 6.0, 3.0]
    """
    if goal_frame is None:
        goal_frame = goal_frame_features(obs)
    offsets = goal_frame[..., : 2 * MAX_OBSTACLES].unflatten(-1, (MAX_OBSTACLES, 2))  # (..., M, 2)
    vel = goal_frame[..., 2 * MAX_OBSTACLES : 2 * MAX_OBSTACLES + 2].unsqueeze(-2)  # (..., 1, 2) XY
    if turning:
        return _turning_collision_features(obs, offsets, vel)
    speed_sq = vel.square().sum(-1).clamp_min(COLLISION_MIN_SPEED_SQ)  # (..., 1)
    t = ((offsets * vel).sum(-1) / speed_sq).clamp(0.0, COLLISION_HORIZON)  # (..., M)
    miss = (offsets - vel * t.unsqueeze(-1)).square().sum(-1).sqrt()  # (..., M)
    return torch.stack((miss, t), dim=-1).flatten(-2)


def turn_rate(obs: Tensor) -> Tensor:
    """Raw observations (..., 38) -> the rate (rad/s, (..., 1)) at which the XY velocity turns, in the
    goal frame: (v x a)_z / |v|^2, clipped to +-`TURNING_MAX_RATE` (module docstring).

    >>> obs = torch.zeros(38)
    >>> obs[9:18] = torch.eye(3).flatten()     # level, facing the goal
    >>> obs[3], obs[7] = 2.0, 0.01             # 2 m/s forwards, gaining 1 m/s^2 to the left
    >>> round(turn_rate(obs).item(), 3)        # a = 1 m/s^2 across v = 2 m/s: |a| / |v| = 0.5 rad/s
    0.5
    """
    rot = obs[..., OBS_INDEX["rotation"]].unflatten(-1, (3, 3))  # (..., 3, 3) body -> goal frame
    v_body = obs[..., OBS_INDEX["lin_vel_body"]]
    a_body = obs[..., OBS_INDEX["lin_vel_change"]] / CONTROL_DT
    a_body = a_body + torch.linalg.cross(obs[..., OBS_INDEX["ang_vel_body"]], v_body, dim=-1)
    vel = (rot @ v_body.unsqueeze(-1)).squeeze(-1)  # (..., 3)
    acc = (rot @ a_body.unsqueeze(-1)).squeeze(-1)
    cross = vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]
    speed_sq = vel[..., :2].square().sum(-1).clamp_min(TURNING_MIN_SPEED_SQ)
    return (cross / speed_sq).clamp(-TURNING_MAX_RATE, TURNING_MAX_RATE).unsqueeze(-1)


def _turning_collision_features(obs: Tensor, offsets: Tensor, vel: Tensor) -> Tensor:
    """(miss, time) per obstacle along the turning path (module docstring): offsets (..., M, 2), vel
    (..., 1, 2) in the goal frame."""
    steps = int(round(COLLISION_HORIZON / TURNING_STEP))
    t = torch.arange(steps + 1, dtype=obs.dtype, device=obs.device) * TURNING_STEP  # (K,)
    rate = turn_rate(obs)  # (..., 1)
    angle = rate * t  # (..., K)
    # Displacement after t: (sin(W t) / W) v + ((1 - cos(W t)) / W) (z x v), W the turn rate;
    # as W -> 0: t v + (W t^2 / 2) (z x v).
    slow = rate.abs() < 1e-3
    safe = torch.where(slow, torch.ones_like(rate), rate)
    along = torch.where(slow, t - rate.square() * t**3 / 6.0, torch.sin(angle) / safe)  # (..., K)
    side = torch.where(slow, rate * t.square() / 2.0, (1.0 - torch.cos(angle)) / safe)
    vx, vy = vel[..., 0], vel[..., 1]  # (..., 1)
    path_x = along * vx - side * vy  # (..., K)
    path_y = along * vy + side * vx
    gap = (offsets[..., 0:1] - path_x.unsqueeze(-2)).square() + (
        offsets[..., 1:2] - path_y.unsqueeze(-2)
    ).square()
    closest, at = gap.min(-1)  # (..., M): over the path's samples
    return torch.stack((closest.sqrt(), t[at]), dim=-1).flatten(-2)


def range_features(obs: Tensor, rays: int) -> Tensor:
    """Raw observations (..., 38) -> the proximities (..., ``rays``) of the range features (module
    docstring).

    >>> obs = torch.zeros(38)
    >>> obs[0] = 5.0                            # at x = 5 m: the goal lies along -x
    >>> obs[28:31] = torch.tensor([-2.0, 0.0, 2.0])  # obstacle 0 2 m ahead: its circle 1.35 m away
    >>> obs[31:34] = torch.tensor([0.0, -3.0, 3.0])  # obstacle 1 3 m to the left (ray 1 of 4)
    >>> obs[34:37] = torch.tensor([9.0, 0.0, 9.0])   # obstacle 2 out of reach
    >>> [round(v, 4) for v in range_features(obs, 4).tolist()]
    [0.6625, 0.4125, 0.0, 0.0]
    """
    _check_width(obs, "range_features")
    if rays < 1:
        raise ValueError(f"range_features needs at least 1 ray, got {rays}")
    out_dtype, obs = obs.dtype, obs.to(RANGE_DTYPE)  # float64 inside (`RANGE_DTYPE`)
    along, across, radius = _obstacle_offsets(obs, 1e-6)  # a unit x axis, swinging at the goal
    # Hover's empty slots read (0, 0, 0): at the centre, yet no obstacle (t = 0 there, so no ray hits)
    present = _obstacle_slots(obs)[..., 2:3] > 0.0  # (..., M, 1)
    centre_sq = (along.square() + across.square()).unsqueeze(-1)  # (..., M, 1)
    inside = ((centre_sq < RANGE_HIT_RADIUS**2) & present).any(-2)  # (..., 1): a crash, every ray touches
    angle = torch.arange(rays, dtype=obs.dtype, device=obs.device) * (2.0 * torch.pi / rays)  # (R,)
    directions = torch.stack((torch.cos(angle), torch.sin(angle)))  # (2, R)
    t = torch.stack((along, across), dim=-1) @ directions  # (..., M, R): the centre's foot on each ray
    gap = t.square() - (centre_sq - RANGE_HIT_RADIUS**2)  # r^2 - miss^2: > 0 where the line meets it
    entry = t - gap.clamp_min(0.0).sqrt()  # where the ray enters the circle
    dist = torch.where((gap > 0.0) & (t > 0.0), entry, RANGE_MAX).amin(-2).clamp(0.0, RANGE_MAX)  # (..., R)
    dist = torch.where(inside, 0.0, dist)  # inside a circle every ray touches
    fade = (radius / RANGE_FADE_RADIUS).clamp_max(1.0)  # (..., 1)
    return ((1.0 - dist / RANGE_MAX) * fade).to(out_dtype)


class ObservationFeatures(nn.Module):
    """The networks' input before normalisation: the raw observation, its obstacles sorted nearest
    first when ``nearest_first`` is set (`NetConfig.obstacle_order`), with its goal-frame features
    appended when ``goal_frame`` is set (`NetConfig.goal_frame_features`), then its collision-course
    features when ``collision`` is set (`NetConfig.collision_features`) and then ``range_rays`` range
    features (`NetConfig.range_features`); no parameters.

    >>> ObservationFeatures(goal_frame=True)(torch.zeros(4, 38)).shape
    torch.Size([4, 47])
    >>> ObservationFeatures(goal_frame=False).input_dim(38)
    38
    """

    def __init__(
        self,
        goal_frame: bool,
        nearest_first: bool = False,
        collision: bool = False,
        turning: bool = False,
        range_rays: int = 0,
    ) -> None:
        super().__init__()
        if range_rays < 0:
            raise ValueError(f"ObservationFeatures.range_rays must be >= 0, got {range_rays}")
        self.range_rays = int(range_rays)
        self.goal_frame = bool(goal_frame)
        self.nearest_first = bool(nearest_first)
        self.collision = bool(collision)
        self.turning = bool(turning)

    @classmethod
    def of(cls, net: NetConfig) -> ObservationFeatures:
        """The features a network config asks for."""
        turning = net.collision_path == "turning"
        nearest = net.obstacle_order == "nearest"
        return cls(net.goal_frame_features, nearest, net.collision_features, turning, net.range_features)

    @property
    def extra_dim(self) -> int:
        """Entries appended to the observation (0 without features)."""
        frame = GOAL_FRAME_DIM if self.goal_frame else 0
        return frame + (COLLISION_DIM if self.collision else 0) + self.range_rays

    def input_dim(self, obs_dim: int) -> int:
        """Length of the networks' input for an observation of ``obs_dim`` entries."""
        for on, field in (
            (self.goal_frame, "goal_frame_features"),
            (self.nearest_first, "obstacle_order"),
            (self.collision, "collision_features"),
            (self.range_rays > 0, "range_features"),
        ):
            if on and obs_dim != OBS_DIM:
                raise ValueError(
                    f"NetConfig.{field} needs the task's {OBS_DIM}-entry observation (L2FC), this env's has "
                    f"{obs_dim}"
                )
        return obs_dim + self.extra_dim

    def forward(self, obs: Tensor) -> Tensor:
        """Raw obs (..., O) -> the networks' raw input (..., `input_dim(O)`)."""
        if self.nearest_first:
            obs = obstacles_nearest_first(obs)
        if not (self.goal_frame or self.collision or self.range_rays):
            return obs
        parts = [obs]
        if self.goal_frame or self.collision:
            frame = goal_frame_features(obs)
            parts += [frame] * self.goal_frame
            parts += [collision_features(obs, frame, self.turning)] * self.collision
        if self.range_rays:
            parts.append(range_features(obs, self.range_rays))
        return torch.cat(parts, dim=-1)
