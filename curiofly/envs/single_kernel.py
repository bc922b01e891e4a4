"""The compiled step of the single env's fast path (see `curiofly.envs.single_core`): numba, imported
only when a single env is built.

One agent step of one copy on scalars, float64 inside, the state stored back in its own dtype after each
environment step. Every comment names the function of the batched path it mirrors; the two are compared
step by step in tests/envs/test_single_core.py. The index constants below are module globals, which numba
folds into the compiled code; they live in this file so that numba's on-disk cache (keyed on this file)
cannot outlive a change of layout.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from curiofly.config import SimConfig, TaskConfig, VehicleConfig
from curiofly.envs.core import FRESH_DIM, NUM_METRICS
from curiofly.envs.observation import OBS_DIM

__all__ = ["F_DIM", "OUT_DIM", "kernel", "params"]

# Float state (F_DIM,): vehicle (pos 3, quat 4, vel 3, omega 3, rotor speeds 4) | command layer (filtered 4,
# OU noise 4, last command u 4) | task (heading 2, body velocity 3, obstacles 6, sum of D, return, metrics).
POS, QUAT, VEL, OMEGA, ROTOR = 0, 3, 7, 10, 13
FILT, NOISE, CMD = 17, 21, 25
HEAD, VBODY, OBST, DSUM, RET, METRICS = 29, 31, 34, 40, 41, 42
F_DIM = METRICS + NUM_METRICS
# Int state (3,).
STEP, HOLD, RESETS = 0, 1, 2
# A pool row (core.fresh_rows): pos 3 | quat 4 | heading 2 | obstacles 6 | observation 38.
R_POS, R_QUAT, R_HEAD, R_OBST, R_OBS = 0, 3, 7, 9, 15
assert FRESH_DIM == R_OBS + OBS_DIM, "the pool row layout of curiofly.envs.core changed"
# Output (OUT_DIM,): obs | final obs | reward, terminated, truncated | 5 reward terms | episode statistics.
O_OBS, O_FINAL, O_REWARD, O_TERM, O_TRUNC, O_TERMS = 0, 38, 76, 77, 78, 79
O_RET, O_LEN, O_CRASHED, O_REASON, O_HIT, O_SUCCESS, O_MEANS = 84, 85, 86, 87, 88, 89, 90
OUT_DIM = O_MEANS + NUM_METRICS

# Float parameters.
(
    MASS, IXX, IYY, IZZ, ARM, ROTOR_H, KF, KM, DRAG, ROLLING, MAX_W, GRAVITY, ALPHA_UP, ALPHA_DOWN, H,
    GAIN, THETA, SIGMA, SPEED_SCALE, MIN_SPEED, MAX_SPEED,
    GOAL_X, GOAL_Y, GOAL_Z, FREEZE, RESOLUTION, REST,
    POS_SCALE, POS_NORM_XY, POS_NORM_Z, POS_LIMIT_XY, POS_LIMIT_Z, POS_OUTSIDE, ATT_DIV, YAW_W, LIN_W, ANG_W,
    OBS_W, MEAN_FLOOR, CRASH_R, SUCCESS_R,
    MAX_ALT, ARENA, MAX_TILT, TILT_ALT, GROUND_ALT, HIT, SUCC_XY, SUCC_Z, SUCC_YAW, VIS_HALF, VIS_CELL,
) = range(52)  # fmt: skip
_NUM_FLOAT = 52
# Int parameters.
SUBSTEPS, INTEGRATOR, REPEAT, N_OBS, GRACE, HOLD_STEPS, CONSECUTIVE, TIME_LIMIT, CELLS = range(9)
RK4, EULER = 0, 1


def params(
    cfg: TaskConfig, sim: SimConfig, vehicle: VehicleConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's constants: float params (52,), int params (9,), and the motor means (substeps, 4) --
    the means of a^k and a^2k, up and down, over the motor steps of each rigid-body substep
    (`curiofly.dynamics.rotors.lagged_rotor_means`)."""
    m = cfg.motor
    rest = vehicle.ground_rest_height
    obstacles = cfg.obstacle_spec
    p = np.zeros(_NUM_FLOAT)
    p[MASS], p[IXX], p[IYY], p[IZZ] = vehicle.mass, *vehicle.inertia
    p[ARM], p[ROTOR_H] = vehicle.arm_length, vehicle.rotor_height
    p[KF], p[KM] = vehicle.motor_constant, vehicle.moment_constant
    p[DRAG], p[ROLLING] = vehicle.rotor_drag_coefficient, vehicle.rolling_moment_coefficient
    p[MAX_W], p[GRAVITY] = vehicle.max_rotor_speed, vehicle.gravity
    p[ALPHA_UP] = math.exp(-sim.dt / vehicle.time_constant_up)
    p[ALPHA_DOWN] = math.exp(-sim.dt / vehicle.time_constant_down)
    p[H] = sim.physics_dt
    p[GAIN], p[THETA], p[SIGMA] = m.filter_gain(sim.dt), m.noise_theta, m.noise_sigma
    p[SPEED_SCALE], p[MIN_SPEED], p[MAX_SPEED] = m.speed_scale, m.min_speed, m.max_speed
    p[GOAL_X], p[GOAL_Y], p[GOAL_Z] = cfg.goal
    p[FREEZE], p[RESOLUTION], p[REST] = cfg.yaw_freeze_half_width, cfg.obs_position_resolution, rest
    p[POS_SCALE], p[POS_OUTSIDE] = cfg.reward_pos_scale, cfg.reward_pos_outside
    p[POS_NORM_XY], p[POS_NORM_Z] = cfg.reward_pos_norm_xy, cfg.reward_pos_norm_z
    p[POS_LIMIT_XY], p[POS_LIMIT_Z] = cfg.reward_pos_limit_xy, cfg.reward_pos_limit_z
    p[ATT_DIV], p[YAW_W] = cfg.reward_att_deg_divisor, cfg.reward_yaw_weight
    p[LIN_W], p[ANG_W] = cfg.reward_lin_vel_weight, cfg.reward_ang_vel_weight
    p[OBS_W] = obstacles.reward_weight if obstacles else 0.0
    p[MEAN_FLOOR] = obstacles.mean_floor if obstacles else 1e-6
    p[CRASH_R], p[SUCCESS_R] = cfg.crash_reward, cfg.success_reward
    p[MAX_ALT], p[ARENA], p[MAX_TILT] = cfg.max_altitude, cfg.arena_half_width, math.radians(cfg.max_tilt_deg)
    p[TILT_ALT], p[GROUND_ALT] = cfg.tilt_check_altitude, cfg.ground_altitude
    p[HIT] = (obstacles.radius if obstacles else 0.0) + vehicle.collision_radius
    p[SUCC_XY], p[SUCC_Z], p[SUCC_YAW] = (
        cfg.success_half_width_xy,
        cfg.success_half_height,
        cfg.success_max_yaw_error,
    )
    p[VIS_HALF], p[VIS_CELL] = cfg.visitation_half_width, cfg.visitation_cell
    i = np.zeros(9, dtype=np.int64)
    i[SUBSTEPS], i[INTEGRATOR] = sim.substeps, RK4 if sim.integrator == "rk4" else EULER
    i[REPEAT], i[N_OBS], i[GRACE] = cfg.action_repeat, cfg.num_obstacles, cfg.grace_steps
    i[HOLD_STEPS], i[CONSECUTIVE], i[TIME_LIMIT] = cfg.hold_steps, int(cfg.hold_consecutive), cfg.time_limit
    i[CELLS] = cfg.visitation_cells
    per, motor_dt = sim.motor_substeps // sim.substeps, sim.dt / sim.motor_substeps
    taus = ((vehicle.time_constant_up, 1), (vehicle.time_constant_down, 1),
            (vehicle.time_constant_up, 2), (vehicle.time_constant_down, 2))  # fmt: skip
    means = np.zeros((sim.substeps, 4))
    for j in range(sim.substeps):
        for col, (tau, power) in enumerate(taus):
            a = math.exp(-power * motor_dt / tau)
            means[j, col] = sum(a**k for k in range(j * per, j * per + per)) / per
    return p, i, means


@njit(cache=True, inline="always")
def _rotmat(q0, q1, q2, q3):  # type: ignore[no-untyped-def]
    """rotations.quat_to_rotmat on scalars, row-major (the formula, without normalising q)."""
    return (
        1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2),
        2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1),
        2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2),
    )  # fmt: skip


@njit(cache=True)
def _derivs(s, k, a, sp, sq, P):  # type: ignore[no-untyped-def]
    """dynamics.integrators.derivatives at (quat, vel, omega) = s[3:13] + a k, on scalars.

    Returns d/dt of (quat 4, vel 3, omega 3); the rotor forcing ``sp`` (w), ``sq`` (w^2) is held fixed.
    """
    q0, q1, q2, q3 = s[3] + a * k[0], s[4] + a * k[1], s[5] + a * k[2], s[6] + a * k[3]
    vx, vy, vz = s[7] + a * k[4], s[8] + a * k[5], s[9] + a * k[6]
    wx, wy, wz = s[10] + a * k[7], s[11] + a * k[8], s[12] + a * k[9]
    # rotations.quat_to_rotmat (stage quaternions are not normalised)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotmat(q0, q1, q2, q3)
    bx = r00 * vx + r10 * vy + r20 * vz  # R^T v
    by = r01 * vx + r11 * vy + r21 * vz
    h, length = P[ROTOR_H], P[ARM]
    fx = fy = fz = tx = ty = tz = 0.0
    for i in range(4):  # rotors.body_wrench; "+" layout: rotor 0 at +x (cw), 1 at +y (ccw), 2 at -x, 3 at -y
        gx = length if i == 0 else (-length if i == 2 else 0.0)
        gy = length if i == 1 else (-length if i == 3 else 0.0)
        sign = 1.0 if i % 2 == 0 else -1.0
        hub_vx = bx + wy * h - wz * gy
        hub_vy = by + wz * gx - wx * h
        thrust = P[KF] * sq[i]
        drag_x = -P[DRAG] * sp[i] * hub_vx
        drag_y = -P[DRAG] * sp[i] * hub_vy
        tx += gy * thrust - h * drag_y - P[ROLLING] * sp[i] * hub_vx
        ty += h * drag_x - gx * thrust - P[ROLLING] * sp[i] * hub_vy
        tz += gx * drag_y - gy * drag_x + P[KM] * sign * thrust
        fx += drag_x
        fy += drag_y
        fz += thrust
    m = P[MASS]
    ax = (r00 * fx + r01 * fy + r02 * fz) / m
    ay = (r10 * fx + r11 * fy + r12 * fz) / m
    az = (r20 * fx + r21 * fy + r22 * fz) / m - P[GRAVITY]
    jx, jy, jz = P[IXX], P[IYY], P[IZZ]
    dwx = (tx - (wy * jz * wz - wz * jy * wy)) / jx  # Euler's equation
    dwy = (ty - (wz * jx * wx - wx * jz * wz)) / jy
    dwz = (tz - (wx * jy * wy - wy * jx * wx)) / jz
    dq0 = 0.5 * (-q1 * wx - q2 * wy - q3 * wz)  # 0.5 q (x) (0, w)
    dq1 = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
    dq2 = 0.5 * (q0 * wy - q1 * wz + q3 * wx)
    dq3 = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
    return dq0, dq1, dq2, dq3, ax, ay, az, dwx, dwy, dwz


_ZERO = (0.0,) * 10


@njit(cache=True)
def _integrate(s, sp, sq, P, method):  # type: ignore[no-untyped-def]
    """One rigid-body substep of s[0:13] (pos, quat, vel, omega) in place, then the plane z = 0."""
    h = P[H]
    if method == RK4:  # integrators._rk4
        k1 = _derivs(s, _ZERO, 0.0, sp, sq, P)
        k2 = _derivs(s, k1, 0.5 * h, sp, sq, P)
        k3 = _derivs(s, k2, 0.5 * h, sp, sq, P)
        k4 = _derivs(s, k3, h, sp, sq, P)
        c = h / 6.0
        for i in range(3):  # the position's derivative is each stage's velocity
            v = s[7 + i]
            s[i] += c * (
                v + 2.0 * (v + 0.5 * h * k1[4 + i]) + 2.0 * (v + 0.5 * h * k2[4 + i]) + (v + h * k3[4 + i])
            )
        for i in range(10):
            s[3 + i] += c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    else:  # integrators._semi_implicit_euler: velocities first, then position and attitude from them
        k = _derivs(s, _ZERO, 0.0, sp, sq, P)
        for i in range(6):
            s[7 + i] += h * k[4 + i]
        q0, q1, q2, q3 = s[3], s[4], s[5], s[6]
        nw0, nw1, nw2 = s[10], s[11], s[12]
        s[3] = q0 + 0.5 * h * (-q1 * nw0 - q2 * nw1 - q3 * nw2)
        s[4] = q1 + 0.5 * h * (q0 * nw0 + q2 * nw2 - q3 * nw1)
        s[5] = q2 + 0.5 * h * (q0 * nw1 - q1 * nw2 + q3 * nw0)
        s[6] = q3 + 0.5 * h * (q0 * nw2 + q1 * nw1 - q2 * nw0)
        for i in range(3):
            s[i] += h * s[7 + i]
    n = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5] + s[6] * s[6])
    for i in range(3, 7):
        s[i] /= n
    if s[2] < 0.0:  # integrators._ground_contact: inelastic, sticking
        s[2] = 0.0
        for i in range(7, 13):
            s[i] = 0.0


@njit(cache=True)
def kernel(fs, ist, action, white, pool, visit, P, I, means, out):  # type: ignore[no-untyped-def]
    """One agent step of one copy (core.build_step_core with N = 1), the state updated in place and the
    results written to ``out``. Returns False, changing nothing, if an action entry is not finite."""
    for i in range(4):
        if not math.isfinite(action[i]):
            return False
    s = np.empty(fs.shape[0])
    for i in range(fs.shape[0]):
        s[i] = fs[i]
    gx, gy, gz = P[GOAL_X], P[GOAL_Y], P[GOAL_Z]
    n_obs, repeat = I[N_OBS], I[REPEAT]
    cells = I[CELLS]
    sp = np.empty(4)
    sq = np.empty(4)
    cmd = np.empty(4)
    start = np.empty(4)
    dist = np.zeros(3)
    reward = 0.0
    terms = np.zeros(5)
    terminated = truncated = crashed_any = hit_any = success_any = False
    reason = 0
    for k in range(repeat):
        # command layer (motor_layer.motor_layer_step)
        for i in range(4):
            u = (min(max(float(action[i]), -1.0), 1.0) + 1.0) * 0.5
            f = s[FILT + i] + P[GAIN] * (math.sqrt(u) - s[FILT + i])
            nz = s[NOISE + i] + P[THETA] * (0.0 - s[NOISE + i])
            nz += P[SIGMA] * float(white[k, i])
            thrust = min(max(f * f + u * nz, 0.0), 1.0)
            c = min(max(P[SPEED_SCALE] * thrust, P[MIN_SPEED]), P[MAX_SPEED])
            s[FILT + i], s[NOISE + i], s[CMD + i] = f, nz, u
            cmd[i] = min(max(c, 0.0), P[MAX_W])  # the motor model's clamp
            start[i] = s[ROTOR + i]
        prev_omega = (s[OMEGA], s[OMEGA + 1], s[OMEGA + 2])
        # physics (integrators.build_control_step): substeps with the lagged rotor means
        for j in range(I[SUBSTEPS]):
            for i in range(4):
                up = cmd[i] > start[i]
                m1 = means[j, 0] if up else means[j, 1]
                m2 = means[j, 2] if up else means[j, 3]
                gap = start[i] - cmd[i]
                sp[i] = cmd[i] + gap * m1
                sq[i] = cmd[i] * cmd[i] + 2.0 * cmd[i] * gap * m1 + gap * gap * m2
            _integrate(s, sp, sq, P, I[INTEGRATOR])
        for i in range(4):  # rotors.motor_filter, exact over the control step
            alpha = P[ALPHA_UP] if cmd[i] > start[i] else P[ALPHA_DOWN]
            s[ROTOR + i] = alpha * start[i] + (1.0 - alpha) * cmd[i]
        if P[REST] > 0 and s[2] < P[REST]:  # core._stand_on_gear
            s[2] = P[REST]
            for i in range(7, 13):
                s[i] = 0.0
        x, y, z = s[0], s[1], s[2]
        q0, q1, q2, q3 = s[3], s[4], s[5], s[6]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotmat(q0, q1, q2, q3)
        vx, vy, vz = s[7], s[8], s[9]
        bx = r00 * vx + r10 * vy + r20 * vz
        by = r01 * vx + r11 * vy + r21 * vz
        bz = r02 * vx + r12 * vy + r22 * vz
        # yaw target (observation.desired_heading) and attitude (observation.relative_attitude)
        dx, dy = gx - x, gy - y
        if not (abs(dx) < P[FREEZE] and abs(dy) < P[FREEZE]):
            inv = 1.0 / math.sqrt(max(dx * dx + dy * dy, 1e-24))
            s[HEAD], s[HEAD + 1] = dx * inv, dy * inv
        ch, sh = s[HEAD], s[HEAD + 1]
        a00, a01, a02 = ch * r00 + sh * r10, ch * r01 + sh * r11, ch * r02 + sh * r12
        a10, a11, a12 = ch * r10 - sh * r00, ch * r11 - sh * r01, ch * r12 - sh * r02
        roll = math.atan2(r21, r22)
        pitch = math.asin(min(max(-r20, -1.0), 1.0))
        e_psi = math.atan2(a10, a00)
        if e_psi <= -math.pi:
            e_psi += 2.0 * math.pi
        ist[STEP] += 1
        step = ist[STEP]
        # obstacles (observation.obstacle_features)
        d_sum = 0.0
        for j in range(n_obs):
            ox, oy = s[OBST + 2 * j] - x, s[OBST + 2 * j + 1] - y
            dist[j] = math.sqrt(ox * ox + oy * oy)
            d_sum += dist[j]
        s[DSUM] += d_sum
        d_mean = max(s[DSUM] / step, P[MEAN_FLOOR])
        # reward terms (reward.reward_terms)
        ex, ey, ez = abs(x - gx), abs(y - gy), abs(z - gz)
        scale, outside = P[POS_SCALE], P[POS_OUTSIDE]
        lim_xy, lim_z = P[POS_LIMIT_XY], P[POS_LIMIT_Z]
        px = outside if ex > lim_xy else scale * (1.0 - ex / P[POS_NORM_XY])
        py = outside if ey > lim_xy else scale * (1.0 - ey / P[POS_NORM_XY])
        pz = outside if ez > lim_z else scale * (1.0 - ez / P[POS_NORM_Z])
        wx, wy, wz = s[10], s[11], s[12]
        t_pos = (px + py + pz) / 3.0
        t_att = -(abs(roll) + abs(pitch) + abs(e_psi)) * (180.0 / math.pi) / P[ATT_DIV]
        t_yaw = -P[YAW_W] * abs(e_psi)
        t_vel = P[LIN_W] * math.sqrt(vx * vx + vy * vy + vz * vz)
        t_vel += P[ANG_W] * math.sqrt(wx * wx + wy * wy + wz * wz)
        t_obs = P[OBS_W] * d_sum / d_mean if n_obs > 0 else 0.0
        # crash rules (termination.crash_rules), lowest code first
        max_tilt = P[MAX_TILT]
        hit = False
        for j in range(n_obs):
            hit = hit or dist[j] < P[HIT]
        code = 0
        if z >= P[MAX_ALT]:
            code = 1
        elif abs(x) >= P[ARENA] or abs(y) >= P[ARENA]:
            code = 2
        elif (abs(roll) > max_tilt or abs(pitch) > max_tilt) and z <= P[TILT_ALT]:
            code = 3
        elif z <= P[GROUND_ALT] and step > I[GRACE]:
            code = 4
        elif hit:
            code = 5
        crashed = code > 0
        inside = (
            abs(x - gx) < P[SUCC_XY]
            and abs(y - gy) < P[SUCC_XY]
            and abs(z - gz) < P[SUCC_Z]
            and abs(e_psi) < P[SUCC_YAW]
        )
        if inside:
            ist[HOLD] += 1
        elif I[CONSECUTIVE]:
            ist[HOLD] = 0
        success = ist[HOLD] >= I[HOLD_STEPS] and not crashed
        term = crashed or success
        trunc = step >= I[TIME_LIMIT] and not term
        if crashed:
            r = P[CRASH_R]
        elif success:
            r = P[SUCCESS_R]
        else:
            r = t_pos + t_att + t_yaw + t_vel + t_obs
        s[RET] += r
        m = s[METRICS:]
        m[0] += ex
        m[1] += ey
        m[2] += ez
        m[3] += abs(roll)
        m[4] += abs(pitch)
        m[5] += abs(e_psi)
        m[6] += math.sqrt(ex * ex + ey * ey + ez * ez)
        m[7] += d_sum / n_obs if n_obs > 0 else math.nan
        # observation (observation.build_observation)
        o = out[O_OBS:]
        res = P[RESOLUTION]
        if res > 0:
            o[0], o[1], o[2] = np.rint(x / res) * res, np.rint(y / res) * res, np.rint(z / res) * res
        else:
            o[0], o[1], o[2] = x, y, z
        o[3], o[4], o[5] = bx, by, bz
        o[6], o[7], o[8] = bx - s[VBODY], by - s[VBODY + 1], bz - s[VBODY + 2]
        o[9], o[10], o[11], o[12], o[13], o[14] = a00, a01, a02, a10, a11, a12
        o[15], o[16], o[17] = r20, r21, r22
        o[18], o[19], o[20] = wx, wy, wz
        o[21], o[22], o[23] = wx - prev_omega[0], wy - prev_omega[1], wz - prev_omega[2]
        for i in range(4):
            o[24 + i] = s[CMD + i]
        for j in range(3):
            if j < n_obs:
                o[28 + 3 * j] = s[OBST + 2 * j] - x
                o[29 + 3 * j] = s[OBST + 2 * j + 1] - y
                o[30 + 3 * j] = dist[j]
            else:
                o[28 + 3 * j] = o[29 + 3 * j] = o[30 + 3 * j] = 0.0
        o[37] = math.sqrt(ex * ex + ey * ey + ez * ez)
        s[VBODY], s[VBODY + 1], s[VBODY + 2] = bx, by, bz
        # visitation grid
        half, cell = P[VIS_HALF], P[VIS_CELL]
        ix, iy = int(math.floor((x + half) / cell)), int(math.floor((y + half) / cell))
        if 0 <= ix < cells and 0 <= iy < cells:
            visit[ix * cells + iy] += 1
        # store in the state's dtype (float32 by default), as the batched state is stored
        for i in range(s.shape[0]):
            fs[i] = s[i]
            s[i] = fs[i]
        reward += r
        terms[0] += t_pos
        terms[1] += t_att
        terms[2] += t_yaw
        terms[3] += t_vel
        terms[4] += t_obs
        terminated = terminated or term
        truncated = truncated or trunc
        if crashed:
            reason = code
            crashed_any = True
        hit_any = hit_any or hit
        success_any = success_any or success
        if term or trunc:  # a copy that ended stays frozen for the remaining sub-steps
            break
    done = terminated or truncated
    step = ist[STEP]
    out[O_REWARD], out[O_TERM], out[O_TRUNC] = reward, terminated, truncated
    for i in range(5):
        out[O_TERMS + i] = terms[i]
    for i in range(OBS_DIM):
        out[O_FINAL + i] = out[O_OBS + i]
    out[O_RET], out[O_LEN] = s[RET], (step + repeat - 1) // repeat
    out[O_CRASHED], out[O_REASON], out[O_HIT], out[O_SUCCESS] = crashed_any, reason, hit_any, success_any
    for i in range(NUM_METRICS):
        out[O_MEANS + i] = s[METRICS + i] / max(step, 1)
    if done:  # the automatic reset (core.unpack_fresh): the copy's next pool start
        row = pool[ist[RESETS] % pool.shape[0]]
        for i in range(fs.shape[0]):
            fs[i] = 0.0
        for i in range(3):
            fs[POS + i] = row[R_POS + i]
        for i in range(4):
            fs[QUAT + i] = row[R_QUAT + i]
        fs[HEAD], fs[HEAD + 1] = row[R_HEAD], row[R_HEAD + 1]
        for i in range(6):
            fs[OBST + i] = row[R_OBST + i]
        for i in range(OBS_DIM):
            out[O_OBS + i] = row[R_OBS + i]
        ist[STEP] = 0
        ist[HOLD] = 0
        ist[RESETS] += 1
    return True
