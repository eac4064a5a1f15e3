"""The flight loop's compiled kernel (numba): controller step, mixer, rotor lag and free-flight
rigid-body integration, on flat float64 arrays.

Why: at 240 Hz a Python controller, rotor model and PyBullet force calls cost 0.2-0.3 ms a step
(18x real time), far from the >= 500x the simulator needs for Monte Carlo work. Here one call
advances many physics steps with no Python in between.

What is where:

* :func:`control_step` is *the* controller: ``controller.FlightController`` keeps its state in
  the array this function reads and writes (layout: the ``S_*`` indices), so the Python class
  and the kernel can never drift apart. Parameters (gains and airframe numbers) are the
  ``P_*`` array built by ``FlightController``; intermediate set-points go to the ``O_*`` array.
* :func:`mix_forces` is the X mixer's saturation logic (``controller.Mixer`` calls it).
* :func:`rotor_lag` is the first-order motor model (``dynamics.RotorDynamics`` calls it).
* :func:`fly` runs n steps of control -> rotor lag -> wrench -> rigid body (semi-implicit
  Euler, as Bullet integrates, with the exact rotation of the attitude over a step and the
  gyroscopic term). It stops early when the vehicle descends below ``floor_z`` (ground
  contact is PyBullet's job) or the controller goes idle. ``SimVehicle`` uses it in free
  flight and checks collisions against the city with PyBullet between calls.

Rigid body (``R_*`` indices of the ``rb`` array): mass (kg), principal inertia (kg m^2, the
inertial frame is assumed aligned with base_link, as the M100 URDF's is), the centre of mass in
base_link (m), linear drag per world axis (N per m/s), gravity (m/s^2), kf, km, rotor hub
positions in base_link (4 x 3, m) and spin signs (CCW -1, CW +1). State: centre-of-mass
position (3, ENU m), its velocity (3, m/s), attitude quaternion x, y, z, w (body FLU -> ENU),
body-frame angular velocity (3, rad/s), rotor speeds (4, rad/s).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# controller modes (controller.MODES is the same order)
IDLE, TAKEOFF, POSITION, VELOCITY, LAND = 0, 1, 2, 3, 4

# controller state
S_MODE, S_LANDED = 0, 1
S_TARGET, S_LEG_START, S_LEG_PENDING, S_SPEED = 2, 5, 8, 9
S_VEL_CMD, S_YAW_RATE_CMD, S_YAW_TARGET, S_YAW_SP, S_YAW_RATE_SP = 10, 13, 14, 15, 16
S_LAND_XY, S_TAKEOFF_Z0, S_TOUCHDOWN_T, S_LAND_T = 17, 19, 20, 21
S_VEL_INT, S_RATE_INT, S_VEL_SP = 22, 25, 28
S_SIZE = 31

# controller parameters
(P_POS_P, P_ACCEL_MAX, P_BRAKE_FRACTION, P_VEL_P_XY, P_VEL_I_XY, P_VEL_P_Z, P_VEL_I_Z, P_VEL_I_MAX,
 P_ATT_P_RP, P_ATT_P_YAW, P_YAW_ACCEL_MAX, P_MAX_RATE_RP) = range(12)
P_RATE_P, P_RATE_I = 12, 15
(P_RATE_I_MAX, P_LAND_SPEED, P_ARRIVE_TOL, P_TOUCHDOWN_TIME, P_LIFT_CLEARANCE, P_MASS) = range(18, 24)
P_INERTIA, P_DRAG = 24, 27
(P_MAX_SPEED, P_MAX_ASCENT, P_MAX_DESCENT, P_TAN_TILT, P_MAX_YAW_RATE, P_THRUST_MAX, P_THRUST_MIN,
 P_F_MIN, P_F_MAX, P_W_MIN, P_W_MAX, P_KF, P_GRAVITY) = range(30, 43)
P_A_INV = 43          # 4 x 4 row-major inverse mixer matrix
P_SIZE = 59

# controller outputs
O_VEL_SP, O_ACCEL_SP, O_THRUST_VEC, O_Q_SP, O_RATE_SP = 0, 3, 6, 9, 13
O_THRUST, O_TORQUE, O_SPEEDS, O_SAT_XY, O_SAT_Z, O_SCALE_RP, O_SCALE_YAW = 16, 17, 20, 24, 25, 26, 27
O_SIZE = 28

# rigid body
R_MASS, R_INERTIA, R_COM, R_DRAG, R_GRAVITY, R_KF, R_KM, R_HUBS, R_SPIN = 0, 1, 4, 7, 10, 11, 12, 13, 25
R_TAU_UP, R_TAU_DOWN, R_W_MIN, R_W_MAX = 29, 30, 31, 32
R_SIZE = 33


# --------------------------------------------------------------------------------------------
# small helpers (scalars; no allocation in the loop)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def wrap_angle(a: float) -> float:
    """a wrapped into [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True)
def sqrt_profile(d: float, kp: float, a: float) -> float:
    """Speed toward a target d >= 0 metres away: kp d near it, sqrt(2 a d)-shaped beyond, joined
    where both give the same speed and slope (ArduPilot's "sqrt controller")."""
    d_lin = a / (kp * kp)
    if d <= d_lin:
        return kp * d
    return math.sqrt(2.0 * a * (d - 0.5 * d_lin))


@njit(cache=True)
def quat_mul(a, b):
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


@njit(cache=True)
def quat_conj(q):
    return np.array([-q[0], -q[1], -q[2], q[3]])


@njit(cache=True)
def quat_to_matrix(q):
    x, y, z, w = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - z * w)
    r[0, 2] = 2 * (x * z + y * w)
    r[1, 0] = 2 * (x * y + z * w)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - x * w)
    r[2, 0] = 2 * (x * z - y * w)
    r[2, 1] = 2 * (y * z + x * w)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@njit(cache=True)
def matrix_to_quat(r):
    t = r[0, 0] + r[1, 1] + r[2, 2]
    q = np.empty(4)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q[0], q[1], q[2], q[3] = (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q[0], q[1], q[2], q[3] = 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q[0], q[1], q[2], q[3] = (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q[0], q[1], q[2], q[3] = (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s
    return q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit(cache=True)
def cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def mv3(m, a):
    """m (3, 3) @ a (3,) without BLAS (a call per product costs more than the product)."""
    return np.array([m[0, 0] * a[0] + m[0, 1] * a[1] + m[0, 2] * a[2],
                     m[1, 0] * a[0] + m[1, 1] * a[1] + m[1, 2] * a[2],
                     m[2, 0] * a[0] + m[2, 1] * a[1] + m[2, 2] * a[2]])


@njit(cache=True)
def norm3(a) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=True)
def quat_between(u, v):
    """Shortest-arc rotation taking unit vector u onto unit vector v."""
    c = cross(u, v)
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if d < -1.0 + 1e-9:  # antiparallel: any axis perpendicular to u
        axis = cross(u, np.array([1.0, 0.0, 0.0]))
        if norm3(axis) < 1e-6:
            axis = cross(u, np.array([0.0, 1.0, 0.0]))
        axis = axis / norm3(axis)
        return np.array([axis[0], axis[1], axis[2], 0.0])
    q = np.array([c[0], c[1], c[2], 1.0 + d])
    return q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit(cache=True)
def yaw_of(q) -> float:
    x, y, z, w = q[0], q[1], q[2], q[3]
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


# --------------------------------------------------------------------------------------------
# mixer and motors
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _fit(base, delta, f_min: float, f_max: float) -> float:
    """Largest s in [0, 1] with f_min <= base + s delta <= f_max."""
    s = 1.0
    for i in range(4):
        d = delta[i]
        if d > 1e-12:
            s = min(s, (f_max - base[i]) / d)
        elif d < -1e-12:
            s = min(s, (f_min - base[i]) / d)
    return max(0.0, s)


@njit(cache=True)
def mix_forces(thrust: float, tx: float, ty: float, tz: float, a_inv, f_min: float, f_max: float, f_out):
    """Per-rotor thrusts within [f_min, f_max] into ``f_out`` (4,): the collective thrust is kept
    (clipped to what four rotors can give), then the roll/pitch torque is scaled down until it
    fits, then yaw. Returns the (roll/pitch, yaw) shares kept."""
    base = np.empty(4)
    rp = np.empty(4)
    yw = np.empty(4)
    b0 = min(max(thrust / 4.0, f_min), f_max)
    for i in range(4):
        base[i] = b0
        rp[i] = a_inv[i, 1] * tx + a_inv[i, 2] * ty
        yw[i] = a_inv[i, 3] * tz
    alpha = _fit(base, rp, f_min, f_max)
    for i in range(4):
        base[i] += alpha * rp[i]
    beta = _fit(base, yw, f_min, f_max)
    for i in range(4):
        f_out[i] = min(max(base[i] + beta * yw[i], f_min), f_max)
    return alpha, beta


@njit(cache=True)
def rotor_lag(w, cmd, dt: float, tau_up: float, tau_down: float, w_min: float, w_max: float) -> None:
    """Advance the rotor speeds ``w`` (4,) in place by dt toward ``cmd`` (clipped to [min, max]);
    exact for a first-order lag with a constant command over the step."""
    for i in range(w.shape[0]):
        c = min(max(cmd[i], w_min), w_max)
        tau = tau_up if c > w[i] else tau_down
        x = w[i] + (c - w[i]) * (1.0 - math.exp(-dt / tau))
        if abs(c - x) < 1e-3:        # settled (and a stopping rotor stops)
            x = c
        w[i] = min(max(x, w_min), w_max)


# --------------------------------------------------------------------------------------------
# the controller (see controller.py's module docstring for the design)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _leg_velocity(s, prm, p):
    """Path follower on the straight leg start -> target."""
    if s[S_LEG_PENDING] != 0.0:
        s[S_LEG_START:S_LEG_START + 3] = p
    tgt = s[S_TARGET:S_TARGET + 3]
    d_vec = tgt - s[S_LEG_START:S_LEG_START + 3]
    length = norm3(d_vec)
    to_go = tgt - p
    a_brake = prm[P_BRAKE_FRACTION] * prm[P_ACCEL_MAX]
    speed = s[S_SPEED]
    max_speed = prm[P_MAX_SPEED]
    if length < 1e-6:
        dist = norm3(to_go)
        spd = min(sqrt_profile(dist, prm[P_POS_P], a_brake), speed)
        v = to_go * (spd / dist) if dist > 1e-9 else np.zeros(3)
    else:
        u = d_vec / length
        along = to_go[0] * u[0] + to_go[1] * u[1] + to_go[2] * u[2]
        crs = to_go - along * u
        spd = math.copysign(min(sqrt_profile(abs(along), prm[P_POS_P], a_brake), speed), along)
        c = norm3(crs)
        v = spd * u
        if c > 1e-9:
            v = v + crs * (min(sqrt_profile(c, prm[P_POS_P], a_brake), max_speed) / c)
    sc = 1.0
    if v[2] > prm[P_MAX_ASCENT]:
        sc = prm[P_MAX_ASCENT] / v[2]
    elif v[2] < -prm[P_MAX_DESCENT]:
        sc = -prm[P_MAX_DESCENT] / v[2]
    h = math.hypot(v[0], v[1])
    if h * sc > max_speed:
        sc = max_speed / h
    return v * sc


@njit(cache=True)
def _attitude_rates(prm, q, R, q_sp):
    """Body rate set-point from the attitude error (PX4's scheme): the shortest rotation that
    aligns the thrust axis first, then the yaw about it weighted by att_p_yaw / att_p_rp."""
    ez = R[:, 2].copy()
    ez_sp = quat_to_matrix(q_sp)[:, 2].copy()
    q_red = quat_mul(quat_between(ez, ez_sp), q)
    if abs(q_red[0]) > 1 - 1e-5 or abs(q_red[1]) > 1 - 1e-5:
        q_red = q_sp                       # thrust axis upside down: full attitude control
    q_mix = quat_mul(quat_conj(q_red), q_sp)
    if q_mix[3] < 0:
        q_mix = -q_mix
    yaw_w = min(max(prm[P_ATT_P_YAW] / prm[P_ATT_P_RP], 0.0), 1.0)
    wz = min(max(q_mix[3], -1.0), 1.0)
    zz = min(max(q_mix[2], -1.0), 1.0)
    q_sp2 = quat_mul(q_red, np.array([0.0, 0.0, math.sin(yaw_w * math.asin(zz)), math.cos(yaw_w * math.acos(wz))]))
    qe = quat_mul(quat_conj(q), q_sp2)
    sgn = 2.0 if qe[3] >= 0 else -2.0
    return prm[P_ATT_P_RP] * sgn * qe[:3]


@njit(cache=True)
def control_step(s, prm, a_inv, p, v, q_in, w, contact: bool, dt: float, out) -> None:
    """One control step of dt seconds on controller state ``s``: writes the commanded rotor
    speeds (rad/s) to out[O_SPEEDS:O_SPEEDS + 4] and the set-points to the rest of ``out``.
    p, v: base_link position (ENU m) and velocity (m/s); q_in: attitude (x, y, z, w, normalised
    here); w: body rates (rad/s); contact: ground contact."""
    nq = math.sqrt(q_in[0] ** 2 + q_in[1] ** 2 + q_in[2] ** 2 + q_in[3] ** 2)
    q = q_in / nq
    mode = int(s[S_MODE])
    if mode == IDLE:
        s[S_YAW_SP] = math.nan
        out[:] = 0.0
        out[O_Q_SP + 3] = 1.0
        return
    if math.isnan(s[S_YAW_SP]):
        s[S_YAW_SP] = yaw_of(q)
        s[S_YAW_RATE_SP] = 0.0
        s[S_VEL_SP:S_VEL_SP + 3] = 0.0

    freeze = False
    if mode == TAKEOFF:
        if s[S_LEG_PENDING] != 0.0:
            s[S_TARGET] = p[0]
            s[S_TARGET + 1] = p[1]
            s[S_TAKEOFF_Z0] = p[2]
        freeze = p[2] < s[S_TAKEOFF_Z0] + prm[P_LIFT_CLEARANCE]
        v_target = _leg_velocity(s, prm, p)
        if norm3(s[S_TARGET:S_TARGET + 3] - p) < prm[P_ARRIVE_TOL]:
            mode = POSITION
            s[S_MODE] = POSITION
    elif mode == POSITION:
        v_target = _leg_velocity(s, prm, p)
    elif mode == VELOCITY:
        v_target = s[S_VEL_CMD:S_VEL_CMD + 3].copy()
    else:  # land
        if math.isnan(s[S_LAND_XY]):
            s[S_LAND_XY] = p[0]
            s[S_LAND_XY + 1] = p[1]
        v_target = np.zeros(3)
        v_target[0] = prm[P_POS_P] * (s[S_LAND_XY] - p[0])
        v_target[1] = prm[P_POS_P] * (s[S_LAND_XY + 1] - p[1])
        v_target[2] = -prm[P_LAND_SPEED]

    # yaw set-point: a rate- and acceleration-limited profile toward the target heading, or the
    # commanded rate (slewed); its rate is fed forward to the rate loop
    if mode == VELOCITY:
        want = s[S_YAW_RATE_CMD]
    elif not math.isnan(s[S_YAW_TARGET]):
        err = wrap_angle(s[S_YAW_TARGET] - s[S_YAW_SP])
        want = math.copysign(min(sqrt_profile(abs(err), prm[P_ATT_P_YAW], prm[P_YAW_ACCEL_MAX]),
                                 prm[P_MAX_YAW_RATE]), err)
    else:
        want = 0.0
    lim = prm[P_YAW_ACCEL_MAX] * dt
    s[S_YAW_RATE_SP] += min(max(want - s[S_YAW_RATE_SP], -lim), lim)
    s[S_YAW_SP] = wrap_angle(s[S_YAW_SP] + s[S_YAW_RATE_SP] * dt)
    yaw_sp = s[S_YAW_SP]
    yaw_rate_ff = s[S_YAW_RATE_SP]

    # velocity set-point: slew-limited, its rate of change fed forward
    vel_sp = s[S_VEL_SP:S_VEL_SP + 3]
    dv = v_target - vel_sp
    n = norm3(dv)
    lim = prm[P_ACCEL_MAX] * dt
    if n > lim:
        dv = dv * (lim / n)
    vel_sp += dv                     # in place: s holds it
    a_ff = dv / dt

    # velocity -> acceleration (PI) + drag feed-forward -> thrust vector
    mass = prm[P_MASS]
    e = vel_sp - v
    kp = np.array([prm[P_VEL_P_XY], prm[P_VEL_P_XY], prm[P_VEL_P_Z]])
    vel_int = s[S_VEL_INT:S_VEL_INT + 3]
    a = a_ff + kp * e + vel_int + prm[P_DRAG:P_DRAG + 3] * vel_sp / mass
    f = mass * a
    f[2] += mass * prm[P_GRAVITY]
    # thrust limits: vertical first, then the horizontal part to the tilt limit and what is left
    sat_z = False
    if f[2] < prm[P_THRUST_MIN]:
        f[2] = prm[P_THRUST_MIN]
        sat_z = True
    elif f[2] > prm[P_THRUST_MAX]:
        f[2] = prm[P_THRUST_MAX]
        sat_z = True
    h = math.hypot(f[0], f[1])
    h_max = min(f[2] * prm[P_TAN_TILT], math.sqrt(max(prm[P_THRUST_MAX] ** 2 - f[2] ** 2, 0.0)))
    sat_xy = h > h_max
    if sat_xy:
        f[0] *= h_max / h
        f[1] *= h_max / h
    if not freeze:
        di0 = prm[P_VEL_I_XY] * e[0] * dt
        di1 = prm[P_VEL_I_XY] * e[1] * dt
        di2 = prm[P_VEL_I_Z] * e[2] * dt
        if sat_xy and di0 * a[0] + di1 * a[1] > 0:
            di0 = 0.0
            di1 = 0.0
        if sat_z and di2 * a[2] > 0:
            di2 = 0.0
        vel_int[0] += di0
        vel_int[1] += di1
        vel_int[2] += di2
        imax = prm[P_VEL_I_MAX]
        nxy = math.hypot(vel_int[0], vel_int[1])
        if nxy > imax:
            vel_int[0] *= imax / nxy
            vel_int[1] *= imax / nxy
        vel_int[2] = min(max(vel_int[2], -imax), imax)

    # thrust vector + yaw -> attitude set-point
    zb = f / norm3(f)
    yc = np.array([-math.sin(yaw_sp), math.cos(yaw_sp), 0.0])
    xb = cross(yc, zb)
    xb = xb / norm3(xb)
    yb = cross(zb, xb)
    m = np.empty((3, 3))
    m[:, 0] = xb
    m[:, 1] = yb
    m[:, 2] = zb
    q_sp = matrix_to_quat(m)
    R = quat_to_matrix(q)
    thrust = f[0] * R[0, 2] + f[1] * R[1, 2] + f[2] * R[2, 2]
    thrust = min(max(thrust, prm[P_THRUST_MIN]), prm[P_THRUST_MAX])

    # attitude -> body rates, + the heading rate fed forward (world z in the body frame)
    rate_sp = _attitude_rates(prm, q, R, q_sp)
    for i in range(3):
        rate_sp[i] += R[2, i] * yaw_rate_ff
    mr = prm[P_MAX_RATE_RP]
    rate_sp[0] = min(max(rate_sp[0], -mr), mr)
    rate_sp[1] = min(max(rate_sp[1], -mr), mr)
    rate_sp[2] = min(max(rate_sp[2], -prm[P_MAX_YAW_RATE]), prm[P_MAX_YAW_RATE])

    # rates -> torques (PI, inertia-scaled, gyroscopic term cancelled)
    inertia = prm[P_INERTIA:P_INERTIA + 3]
    rate_int = s[S_RATE_INT:S_RATE_INT + 3]
    er = rate_sp - w
    alpha = prm[P_RATE_P:P_RATE_P + 3] * er + rate_int
    torque = inertia * alpha + cross(w, inertia * w)

    fr = np.empty(4)
    sc_rp, sc_yaw = mix_forces(thrust, torque[0], torque[1], torque[2], a_inv, prm[P_F_MIN], prm[P_F_MAX], fr)
    speeds = out[O_SPEEDS:O_SPEEDS + 4]
    for i in range(4):
        speeds[i] = min(max(math.sqrt(fr[i] / prm[P_KF]), prm[P_W_MIN]), prm[P_W_MAX])
    if not freeze:
        di = prm[P_RATE_I:P_RATE_I + 3] * er * dt
        # anti-windup: an axis the mixer had to scale down does not integrate further out
        if sc_rp < 1.0:
            for i in range(2):
                if di[i] * alpha[i] > 0:
                    di[i] = 0.0
        if sc_yaw < 1.0 and di[2] * alpha[2] > 0:
            di[2] = 0.0
        rmax = prm[P_RATE_I_MAX]
        for i in range(3):
            rate_int[i] = min(max(rate_int[i] + di[i], -rmax), rmax)

    # landing: touchdown = contact, or a stalled descent at below-hover thrust
    if mode == LAND:
        s[S_LAND_T] += dt
        stalled = (s[S_LAND_T] > 1.0 and v[2] > -0.3 * prm[P_LAND_SPEED]
                   and thrust < 0.9 * mass * prm[P_GRAVITY])
        s[S_TOUCHDOWN_T] = s[S_TOUCHDOWN_T] + dt if (contact or stalled) else 0.0
        if s[S_TOUCHDOWN_T] >= prm[P_TOUCHDOWN_TIME]:
            s[S_MODE] = IDLE
            s[S_LANDED] = 1.0
            s[S_VEL_INT:S_VEL_SP + 3] = 0.0    # integrators and velocity set-point reset
            speeds[:] = 0.0

    s[S_LEG_PENDING] = 0.0
    out[O_VEL_SP:O_VEL_SP + 3] = vel_sp if int(s[S_MODE]) != IDLE else s[S_VEL_SP:S_VEL_SP + 3]
    out[O_ACCEL_SP:O_ACCEL_SP + 3] = a
    out[O_THRUST_VEC:O_THRUST_VEC + 3] = f
    out[O_Q_SP:O_Q_SP + 4] = q_sp
    out[O_RATE_SP:O_RATE_SP + 3] = rate_sp
    out[O_THRUST] = thrust
    out[O_TORQUE:O_TORQUE + 3] = torque
    out[O_SAT_XY] = 1.0 if sat_xy else 0.0
    out[O_SAT_Z] = 1.0 if sat_z else 0.0
    out[O_SCALE_RP] = sc_rp
    out[O_SCALE_YAW] = sc_yaw


# --------------------------------------------------------------------------------------------
# free flight
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def body_state(rb, x, v, q, wb):
    """The controller's view from the rigid-body state: base_link position and velocity (the
    centre of mass minus its offset), attitude, body rates."""
    R = quat_to_matrix(q)
    com = rb[R_COM:R_COM + 3]
    off = mv3(R, com)
    p = x - off
    ww = mv3(R, wb)
    vb = v + cross(ww, -off)
    return p, vb, R


#: why :func:`fly` stopped (its ``status[0]``)
FLY_DONE, FLY_FLOOR, FLY_IDLE, FLY_NEAR = 0, 1, 2, 3


@njit(cache=True)
def near_obstacle(p, hmap, hx0: float, hy0: float, hres: float, below_m: float) -> bool:
    """Whether base_link position p (ENU m) is too close to a building for free flight: its
    lowest point (``below_m`` under p) at or below the clearance map's height there."""
    ix = int(math.floor((p[0] - hx0) / hres))
    iy = int(math.floor((p[1] - hy0) / hres))
    if iy < 0 or ix < 0 or iy >= hmap.shape[0] or ix >= hmap.shape[1]:
        return False
    return p[2] - below_m <= hmap[iy, ix]


@njit(cache=True)
def fly(n: int, dt: float, armed: bool, s, prm, a_inv, out, rb, x, v, q, wb, rotor_w, wind, floor_z: float,
        w_world, hmap, hx0: float, hy0: float, hres: float, below_m: float, use_map: bool, status) -> int:
    """Advance up to ``n`` physics steps of dt seconds in free flight; x, v, q, wb, rotor_w (the
    rigid-body and rotor state, see the module docstring) and the controller state ``s`` are
    updated in place, and ``w_world`` (3,) gets the world-frame angular velocity at the end.
    ``wind``: (3,) ENU m/s held over the call. Returns the steps done; ``status[0]`` says why it
    stopped: FLY_DONE (n steps), FLY_FLOOR (base_link below ``floor_z`` m), FLY_IDLE (the
    controller went idle) or, with ``use_map``, FLY_NEAR (:func:`near_obstacle` with the
    clearance map ``hmap`` (ny, nx) of cells ``hres`` m from (hx0, hy0)) before a step."""
    status[0] = FLY_DONE
    mass = rb[R_MASS]
    inertia = rb[R_INERTIA:R_INERTIA + 3]
    drag = rb[R_DRAG:R_DRAG + 3]
    g = rb[R_GRAVITY]
    kf = rb[R_KF]
    km = rb[R_KM]
    com = rb[R_COM:R_COM + 3]
    hubs = rb[R_HUBS:R_HUBS + 12].reshape((4, 3))
    spin = rb[R_SPIN:R_SPIN + 4]
    cmd = np.zeros(4)
    done = n
    for k in range(n):
        p, vb, R = body_state(rb, x, v, q, wb)
        if p[2] < floor_z:
            done = k
            status[0] = FLY_FLOOR
            break
        if use_map and near_obstacle(p, hmap, hx0, hy0, hres, below_m):
            done = k
            status[0] = FLY_NEAR
            break
        if armed and int(s[S_MODE]) != IDLE:
            # a runtime bool, not the literal False: numba would compile control_step a second time
            # for Literal[bool](False) (~3.5 s more at the first take-off)
            control_step(s, prm, a_inv, p, vb, q, wb, armed and not armed, dt, out)
            for i in range(4):
                cmd[i] = out[O_SPEEDS + i]
        else:
            cmd[:] = 0.0
        rotor_lag(rotor_w, cmd, dt, rb[R_TAU_UP], rb[R_TAU_DOWN], rb[R_W_MIN], rb[R_W_MAX])
        # wrench: thrust along body z at each hub, the rotors' drag torque, linear drag at the CoM
        fz = 0.0
        tb = np.zeros(3)
        for i in range(4):
            fi = kf * rotor_w[i] * rotor_w[i]
            fz += fi
            rx = hubs[i, 0] - com[0]
            ry = hubs[i, 1] - com[1]
            tb[0] += ry * fi           # (r x (0, 0, f))_x = r_y f
            tb[1] -= rx * fi           # (r x (0, 0, f))_y = -r_x f
            tb[2] += km * spin[i] * fi
        acc = R[:, 2] * (fz / mass) - drag * (v - wind) / mass
        acc[2] -= g
        # semi-implicit Euler: velocities first, positions with the new velocities
        wdot = (tb - cross(wb, inertia * wb)) / inertia
        wb += wdot * dt
        v += acc * dt
        x += v * dt
        ww = mv3(R, wb)
        ang = norm3(ww) * dt
        if ang > 1e-12:
            ax = ww / norm3(ww)
            sh = math.sin(0.5 * ang)
            dq = np.array([ax[0] * sh, ax[1] * sh, ax[2] * sh, math.cos(0.5 * ang)])
            qn = quat_mul(dq, q)
            nq = math.sqrt(qn[0] ** 2 + qn[1] ** 2 + qn[2] ** 2 + qn[3] ** 2)
            q[:] = qn / nq
        if int(s[S_MODE]) == IDLE:
            done = k + 1
            status[0] = FLY_IDLE
            break
    ww = mv3(quat_to_matrix(q), wb)
    w_world[0], w_world[1], w_world[2] = ww[0], ww[1], ww[2]
    return done
