"""Cascaded flight controller for the simulated M100 (no PyBullet in here: state in, rotor speeds out).

The cascade, outermost first (every loop runs at the physics rate, ``controller.physics_hz``)::

    position --P / sqrt profile--> velocity --PI + drag feed-forward--> acceleration
      -> thrust vector (tilt <= max_tilt_deg, thrust <= max_thrust_fraction of the rotors' maximum)
      -> attitude setpoint (thrust direction + heading; heading rate <= max_yaw_rate_deg_s)
      --P on the quaternion error (tilt first)--> body rates --PI x inertia--> torques
      -> mixer (X layout, thrust kept, yaw then roll/pitch given up at saturation) -> rotor speeds

Frames: world = local ENU metres (z up), body = FLU. Quaternions are (x, y, z, w), body -> world.

Modes (``FlightController.mode``):

* ``idle``      rotors commanded to 0; integrators reset. The state after construction and after
  a landing.
* ``takeoff``   climb vertically to ``takeoff(z)`` at ``Gains.takeoff_speed_m_s``; switches to
  ``position`` (hold) once within ``Gains.arrive_tolerance_m`` of it.
* ``position``  fly the straight leg from where the command was given to the target at the
  commanded cruise speed, then hold the target (waypoint / position hold).
* ``velocity``  track an ENU velocity and a yaw rate.
* ``land``      hold the horizontal position, descend at ``Gains.land_speed_m_s`` and cut the motors
  on touchdown (ground contact, or the descent stalled while the thrust is below hover).

Straight legs: the paper assumes the UAV covers each leg at a constant speed v. The position loop
is a path follower: the velocity setpoint is the leg direction times an along-track speed (the
cruise speed, reduced near the end by a sqrt(2 a d) braking profile, linear Kp d in the last metre
or so) plus a cross-track correction back onto the line (the same profile of the distance off it). The
setpoint is slew-limited to ``Gains.accel_max_m_s2`` and its rate of change is fed forward as
acceleration, so the vehicle accelerates at a bounded rate, cruises at v along the leg and brakes
onto the target without overshoot. A 3-D leg whose climb or sink rate would exceed the airframe's
``max_ascent_m_s`` / ``max_descent_m_s`` is flown slower as a whole (the vector is scaled, so the
path stays straight).

Bad commands: non-finite numbers, wrong shapes and non-positive speeds raise ``ValueError``.
Magnitudes beyond the airframe's limits saturate (documented on each method): a cruise speed above
``aero.max_speed_m_s``, a velocity command beyond the speed / ascent / descent limits, a yaw rate
beyond ``max_yaw_rate_deg_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .airframe import GRAVITY, Airframe

MODES = ("idle", "takeoff", "position", "velocity", "land")


# --------------------------------------------------------------------------------------------
# state and gains
# --------------------------------------------------------------------------------------------


def _cross(a, b) -> np.ndarray:
    """3-vector cross product (np.cross costs ~20 us a call; this runs every physics step)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


@dataclass(frozen=True)
class FlightState:
    """What the controller reads each step.

    position: (3,) ENU m of the body frame origin; velocity: (3,) ENU m/s; attitude: (4,) quaternion
    x, y, z, w (body FLU -> ENU); angular_velocity: (3,) body-frame rad/s; ground_contact: the
    simulator's contact flag (optional: the landing detector also works without it).
    """

    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray
    angular_velocity: np.ndarray
    ground_contact: bool = False


@dataclass(frozen=True)
class Gains:
    """Controller gains, tuned for the M100 numbers in params.toml (m = 2.355 kg,
    J = diag(0.155, 0.166, 0.208) kg m^2, kf = 1.85e-5, km = 0.016 m, tau = 12.5 / 25 ms, arm
    offset d = a / sqrt 2 = 0.23 m).

    The loops are designed from the inside out, each 2-3x slower than the one it drives:

    * Rate loop (``rate_p``): the torque is J (Kp e + Ki int e) + w x J w, so the inertia cancels
      and Kp [1/s] is (about) the loop's crossover frequency. What is left of the plant is 1/s,
      the motor lag (worst case tau_down = 25 ms, a pole at 40 rad/s) and one physics step of
      delay (4.2 ms): Kp = 22 crosses over at ~20 rad/s with a phase margin of ~59 deg (70 deg
      with tau_up). The roll/pitch torque around hover is at most d m g = 5.3 N m (one pair of
      rotors to 0, the other to twice the hover thrust), ~34 rad/s^2 on 0.155 kg m^2, so a
      1 rad/s rate error (22 rad/s^2) does not saturate. Yaw: the drag torque is at most
      km m g = 0.37 N m, 1.8 rad/s^2 on 0.208 kg m^2, so the yaw rate loop is 5 rad/s, the
      heading profile accelerates at ``yaw_accel_max_rad_s2`` = 1 rad/s^2 (about half of that)
      and the mixer gives yaw up first when it saturates. The small integrators take out steady
      torques (a centre-of-mass offset, a mixer mismatch); they stop growing on an axis the
      mixer had to scale down.
    * Attitude loop (``att_p_rp``): rates = Kp * (2 x the quaternion error vector) with
      Kp = 8 rad/s, ~1/3 of the rate loop (with the closed rate loop as a 20 rad/s first-order
      lag: crossover 7.5 rad/s, phase margin ~70 deg). Yaw uses ``att_p_yaw`` = 2.5 rad/s; the
      tilt is corrected first (the yaw part of the error is weighted by att_p_yaw / att_p_rp).
    * Velocity loop (``vel_p_xy``): horizontal acceleration comes from tilting, which lags by the
      attitude loop (~7.5 rad/s): Kp = 3 1/s (~1/2.5). Vertical acceleration comes straight from
      the collective thrust (only the motor lag), ``vel_p_z`` = 4 1/s. The integrators (zeros at
      Ki / Kp = 0.33 / 0.5 rad/s, well below crossover) remove the steady part of a wind and any
      thrust model error; the known linear drag c v / m is fed forward, so the integral only
      carries the wind's share (c w / m = 2 m/s^2 for a 5 m/s wind). Anti-windup: the integral is
      clamped to ``vel_i_max_m_s2`` and frozen on an axis group (horizontal / vertical) while that
      group's command is saturated (tilt or thrust limit) and the error would push it further.
    * Position loop (``pos_p``): 1.5 1/s (1/2 of the velocity loop), blended with a sqrt(2 a d)
      braking profile (``accel_max_m_s2`` times ``brake_fraction`` = 3 m/s^2) so a long step
      brakes at a constant deceleration, and the last ~1.3 m (a / Kp^2) close exponentially
      (time constant 0.67 s): a 10 m step at 5 m/s settles to 2 % in ~4 s without overshoot.
    """

    pos_p: float = 1.5                    # 1/s
    accel_max_m_s2: float = 4.0           # velocity setpoint slew limit (< g tan 35 deg = 6.9)
    brake_fraction: float = 0.75          # the braking profile uses this share of accel_max
    vel_p_xy: float = 3.0                 # 1/s
    vel_i_xy: float = 1.0                 # 1/s^2
    vel_p_z: float = 4.0                  # 1/s
    vel_i_z: float = 2.0                  # 1/s^2
    vel_i_max_m_s2: float = 4.0           # |integral| bound per axis group, m/s^2
    att_p_rp: float = 8.0                 # rad/s per rad
    att_p_yaw: float = 2.5                # rad/s per rad
    yaw_accel_max_rad_s2: float = 1.0     # heading profile (available at hover: ~1.8)
    max_rate_rp_rad_s: float = 3.5        # roll/pitch rate setpoint bound (200 deg/s)
    rate_p: tuple[float, float, float] = (22.0, 22.0, 5.0)   # 1/s
    rate_i: tuple[float, float, float] = (4.0, 4.0, 1.0)     # 1/s^2
    rate_i_max_rad_s2: float = 5.0        # |integral| bound, rad/s^2
    max_thrust_fraction: float = 0.9      # of 4 kf w_max^2; the rest is kept for attitude
    min_thrust_fraction: float = 0.1      # of the weight: keeps some roll/pitch authority
    default_speed_m_s: float = 5.0        # cruise speed when set_position_target gets none
    takeoff_speed_m_s: float = 2.0
    land_speed_m_s: float = 0.7           # gentle constant descent (touchdown at this speed)
    arrive_tolerance_m: float = 0.3       # take-off -> hold switch
    touchdown_time_s: float = 0.3         # ground contact / stalled descent this long = landed
    lift_clearance_m: float = 0.3         # integrators frozen in take-off until this high


# --------------------------------------------------------------------------------------------
# quaternion helpers (x, y, z, w)
# --------------------------------------------------------------------------------------------


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    t = r[0, 0] + r[1, 1] + r[2, 2]
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def quat_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation taking unit vector u onto unit vector v."""
    c = _cross(u, v)
    d = float(np.dot(u, v))
    if d < -1.0 + 1e-9:  # antiparallel: any axis perpendicular to u
        axis = _cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = _cross(u, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return np.array([axis[0], axis[1], axis[2], 0.0])
    q = np.array([c[0], c[1], c[2], 1.0 + d])
    return q / np.linalg.norm(q)


def yaw_of(q: np.ndarray) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _finite(v, n: int, what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be {n} numbers") from None
    if a.shape != (n,):
        raise ValueError(f"{what} must be {n} numbers, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got {a.tolist()}")
    return a


def _finite_scalar(v, what: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {v!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{what} must be finite, got {x}")
    return x


def sqrt_profile(d: float, kp: float, a: float) -> float:
    """Speed toward a target d >= 0 metres away: kp d near it, sqrt(2 a d)-shaped beyond, joined
    where both give the same speed and slope (ArduPilot's "sqrt controller")."""
    d_lin = a / (kp * kp)
    if d <= d_lin:
        return kp * d
    return math.sqrt(2.0 * a * (d - 0.5 * d_lin))


# --------------------------------------------------------------------------------------------
# mixer
# --------------------------------------------------------------------------------------------


class Mixer:
    """X-quad mixer: [T, tau_x, tau_y, tau_z] (N, N m, body FLU) <-> per-rotor thrust kf w^2.

    Rotor i at (x_i, y_i) thrusting f_i along +z gives tau_x = y_i f_i, tau_y = -x_i f_i; rotors 0 and
    1 spin CCW seen from above (drag torque -km f_i on the body), 2 and 3 CW (+km f_i).
    """

    def __init__(self, airframe: Airframe):
        r = airframe.rotor
        if r.count != 4 or r.layout.upper() != "X":
            raise ValueError(f"the mixer handles an X quad, not a {r.count}-rotor {r.layout}")
        self.kf = r.thrust_coefficient
        self.km = r.moment_constant_m
        self.positions = rotor_positions(airframe)
        self.spin = np.array([-1.0, -1.0, 1.0, 1.0])      # sign of each rotor's torque on the body
        x, y = self.positions[:, 0], self.positions[:, 1]
        self.A = np.vstack([np.ones(4), y, -x, self.km * self.spin])
        self.A_inv = np.linalg.inv(self.A)
        self.f_min = self.kf * r.min_speed_rad_s ** 2
        self.f_max = self.kf * r.max_speed_rad_s ** 2
        self.w_min, self.w_max = r.min_speed_rad_s, r.max_speed_rad_s
        self.last_scale = (1.0, 1.0)      # (roll/pitch, yaw) share kept by the last forces() call

    def forces(self, thrust: float, torque: np.ndarray) -> np.ndarray:
        """Per-rotor thrusts within [f_min, f_max]: the collective thrust is kept (clipped to what
        four rotors can give), then the yaw torque is scaled down until it fits, then roll/pitch
        (so yaw is given up first, roll/pitch next, thrust last)."""
        base = np.full(4, min(max(thrust / 4.0, self.f_min), self.f_max))
        rp = self.A_inv[:, 1:3] @ torque[:2]
        yw = self.A_inv[:, 3] * torque[2]
        alpha = self._fit(base, rp)
        base = base + alpha * rp
        beta = self._fit(base, yw)
        self.last_scale = (alpha, beta)
        return np.clip(base + beta * yw, self.f_min, self.f_max)

    def _fit(self, base: np.ndarray, delta: np.ndarray) -> float:
        """Largest s in [0, 1] with f_min <= base + s delta <= f_max."""
        s = 1.0
        for b, d in zip(base, delta):
            if d > 1e-12:
                s = min(s, (self.f_max - b) / d)
            elif d < -1e-12:
                s = min(s, (self.f_min - b) / d)
        return max(0.0, s)

    def speeds(self, thrust: float, torque: np.ndarray) -> np.ndarray:
        f = self.forces(thrust, torque)
        return np.clip(np.sqrt(f / self.kf), self.w_min, self.w_max)

    def wrench(self, w: np.ndarray) -> np.ndarray:
        """[T, tau_x, tau_y, tau_z] the rotor speeds w produce."""
        return self.A @ (self.kf * np.asarray(w, dtype=float) ** 2)


def rotor_positions(airframe: Airframe) -> np.ndarray:
    """(4, 3) rotor hub positions in the body frame (FLU): 0 front-right, 1 rear-left,
    2 front-left, 3 rear-right, at (+-a/sqrt2, +-a/sqrt2, rotor_height_m)."""
    d = airframe.body.arm_length_m / math.sqrt(2.0)
    h = airframe.body.rotor_height_m
    return np.array([[d, -d, h], [-d, d, h], [d, d, h], [-d, -d, h]])


# --------------------------------------------------------------------------------------------
# controller
# --------------------------------------------------------------------------------------------


@dataclass
class ControlOutput:
    """The last step's intermediate setpoints (for logs and tests)."""

    velocity_sp: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_sp: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thrust_vector: np.ndarray = field(default_factory=lambda: np.zeros(3))
    attitude_sp: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    rate_sp: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thrust: float = 0.0
    torque: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotor_speeds: np.ndarray = field(default_factory=lambda: np.zeros(4))
    saturated_xy: bool = False
    saturated_z: bool = False


class FlightController:
    """Cascaded position / velocity / attitude / rate controller with an X mixer.

    ``update(state, dt)`` -> commanded rotor speeds (4,) rad/s, to be fed to
    ``dynamics.RotorDynamics.apply`` every physics step. Commands: ``set_position_target``,
    ``set_velocity_target``, ``takeoff``, ``land``, ``idle``. See the module docstring.
    """

    def __init__(self, airframe: Airframe, gains: Gains | None = None):
        self.airframe = airframe
        self.gains = gains or Gains()
        self.mixer = Mixer(airframe)
        b = airframe.body
        self.mass = b.mass_kg
        self.inertia = np.array([b.ixx_kg_m2, b.iyy_kg_m2, b.izz_kg_m2])
        self.drag = np.asarray(airframe.aero.linear_drag_n_per_m_s, dtype=float)
        self.max_speed = airframe.aero.max_speed_m_s
        self.max_ascent = airframe.aero.max_ascent_m_s
        self.max_descent = airframe.aero.max_descent_m_s
        self.tan_tilt = math.tan(math.radians(airframe.controller.max_tilt_deg))
        self.max_yaw_rate = math.radians(airframe.controller.max_yaw_rate_deg_s)
        self.thrust_max = self.gains.max_thrust_fraction * 4 * self.mixer.f_max
        self.thrust_min = self.gains.min_thrust_fraction * self.mass * GRAVITY
        self.mode = "idle"
        self.landed = False            # set when a land() ended in a touchdown
        self.out = ControlOutput()
        self._target = np.zeros(3)
        self._leg_start = np.zeros(3)
        self._leg_start_pending = False
        self._speed = self.gains.default_speed_m_s
        self._vel_cmd = np.zeros(3)
        self._yaw_rate_cmd = 0.0
        self._yaw_target: float | None = None
        self._yaw_sp: float | None = None
        self._yaw_rate_sp = 0.0
        self._land_xy: np.ndarray | None = None
        self._takeoff_z0: float | None = None
        self._touchdown_t = 0.0
        self._land_t = 0.0
        self._reset_integrators()

    # ---------------------------------------------------------------- commands

    def idle(self) -> None:
        """Rotors to 0 (disarm-like). Safe in flight only if you mean to drop."""
        self.mode = "idle"
        self._reset_integrators()

    def set_position_target(self, position, speed: float | None = None, yaw: float | None = None) -> None:
        """Fly a straight leg from the current position to ``position`` (ENU m) at ``speed`` m/s
        (default ``Gains.default_speed_m_s``), then hold it. Issuing the same command again while
        flying it changes nothing (the leg keeps its start). ``yaw`` (rad, ENU: 0 = east, + = CCW)
        is approached at <= max_yaw_rate_deg_s and ``Gains.yaw_accel_max_rad_s2``; None keeps
        the current heading.

        Raises ValueError for a non-finite position or yaw, or a speed that is not a finite
        positive number. A speed above ``aero.max_speed_m_s`` saturates to it; a leg whose climb
        or sink rate would exceed the ascent / descent limits is flown slower as a whole.
        """
        p = _finite(position, 3, "position target")
        s = self.gains.default_speed_m_s if speed is None else _finite_scalar(speed, "cruise speed")
        if s <= 0:
            raise ValueError(f"cruise speed must be > 0 m/s, got {s}")
        y = None if yaw is None else _wrap(_finite_scalar(yaw, "yaw"))
        s = min(s, self.max_speed)
        if (self.mode == "position" and np.array_equal(p, self._target) and s == self._speed
                and y == self._yaw_target):
            return                         # the same command again: keep flying the same leg
        self._target = p
        self._speed = s
        self._yaw_target = y
        self._leg_start_pending = True     # latched from the state at the next update
        if self.mode == "idle":
            self._reset_integrators()
        self.mode = "position"
        self.landed = False

    def set_velocity_target(self, velocity, yaw_rate: float = 0.0) -> None:
        """Track an ENU velocity (m/s) and a yaw rate (rad/s, + = CCW seen from above).

        Raises ValueError for non-finite numbers. The horizontal speed saturates at
        ``aero.max_speed_m_s``, the vertical at max_ascent / max_descent, the yaw rate at
        ``controller.max_yaw_rate_deg_s``.
        """
        v = _finite(velocity, 3, "velocity target").copy()
        r = _finite_scalar(yaw_rate, "yaw rate")
        h = math.hypot(v[0], v[1])
        if h > self.max_speed:
            v[:2] *= self.max_speed / h
        v[2] = min(max(v[2], -self.max_descent), self.max_ascent)
        self._vel_cmd = v
        self._yaw_target = None
        self._yaw_rate_cmd = min(max(r, -self.max_yaw_rate), self.max_yaw_rate)
        if self.mode == "idle":
            self._reset_integrators()
        self.mode = "velocity"
        self.landed = False

    def takeoff(self, altitude_z: float, speed: float | None = None) -> None:
        """Climb vertically from where the vehicle is to ENU z = ``altitude_z`` (m, same frame as the
        position targets; the caller adds the ground height) at ``speed`` (default
        ``Gains.takeoff_speed_m_s``, saturating at max_ascent), then hold there.
        Raises ValueError for non-finite numbers or a non-positive speed."""
        z = _finite_scalar(altitude_z, "take-off altitude")
        s = self.gains.takeoff_speed_m_s if speed is None else _finite_scalar(speed, "take-off speed")
        if s <= 0:
            raise ValueError(f"take-off speed must be > 0 m/s, got {s}")
        self._target = np.array([math.nan, math.nan, z])   # x, y latched at the next update
        self._speed = min(s, self.max_ascent)
        self._leg_start_pending = True
        self._takeoff_z0 = None
        self._yaw_target = None
        self._reset_integrators()
        self.mode = "takeoff"
        self.landed = False

    def land(self) -> None:
        """Hold the horizontal position, descend at ``Gains.land_speed_m_s`` and cut the motors on
        touchdown (``mode`` -> idle, ``landed`` -> True)."""
        if self.mode == "idle":
            return
        self._land_xy = None
        self._touchdown_t = 0.0
        self._land_t = 0.0
        self._yaw_target = None
        self.mode = "land"

    @property
    def target(self) -> np.ndarray:
        return self._target.copy()

    # ---------------------------------------------------------------- the loop

    def update(self, state: FlightState, dt: float) -> np.ndarray:
        """One control step of dt seconds: returns the commanded rotor speeds (4,) rad/s.
        Raises ValueError for a non-positive dt or a non-finite state."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite number, got {dt}")
        p = np.asarray(state.position, dtype=float)
        v = np.asarray(state.velocity, dtype=float)
        q = np.asarray(state.attitude, dtype=float)
        w = np.asarray(state.angular_velocity, dtype=float)
        nq = float(np.linalg.norm(q)) if q.shape == (4,) else 0.0
        if (p.shape != (3,) or v.shape != (3,) or w.shape != (3,) or not nq > 0
                or not np.all(np.isfinite(np.concatenate([p, v, q, w])))):
            raise ValueError("flight state must hold finite position (3), velocity (3), "
                             "attitude quaternion (4, non-zero) and angular velocity (3)")
        q = q / nq
        g = self.gains
        yaw_now = yaw_of(q)
        if self.mode == "idle":
            self._yaw_sp = None
            self.out = ControlOutput()
            return np.zeros(4)
        if self._yaw_sp is None:
            self._yaw_sp = yaw_now
            self._yaw_rate_sp = 0.0
            self._vel_sp = np.zeros(3)

        freeze = False
        if self.mode == "takeoff":
            if self._leg_start_pending:
                self._target[:2] = p[:2]
                self._takeoff_z0 = float(p[2])
            freeze = p[2] < self._takeoff_z0 + g.lift_clearance_m
            v_target = self._leg_velocity(p)
            if np.linalg.norm(self._target - p) < g.arrive_tolerance_m:
                self.mode = "position"
        elif self.mode == "position":
            v_target = self._leg_velocity(p)
        elif self.mode == "velocity":
            v_target = self._vel_cmd.copy()
        else:  # land
            if self._land_xy is None:
                self._land_xy = p[:2].copy()
            v_target = np.zeros(3)
            v_target[:2] = g.pos_p * (self._land_xy - p[:2])
            v_target[2] = -g.land_speed_m_s

        # yaw setpoint: a rate- and acceleration-limited profile toward the target heading, or
        # the commanded rate (slewed); its rate is fed forward to the rate loop
        if self.mode == "velocity":
            want = self._yaw_rate_cmd
        elif self._yaw_target is not None:
            err = _wrap(self._yaw_target - self._yaw_sp)
            want = math.copysign(min(sqrt_profile(abs(err), g.att_p_yaw, g.yaw_accel_max_rad_s2),
                                     self.max_yaw_rate), err)
        else:
            want = 0.0
        lim = g.yaw_accel_max_rad_s2 * dt
        self._yaw_rate_sp += min(max(want - self._yaw_rate_sp, -lim), lim)
        self._yaw_sp = _wrap(self._yaw_sp + self._yaw_rate_sp * dt)
        yaw_rate_ff = self._yaw_rate_sp

        # velocity setpoint: slew-limited, its rate of change fed forward
        dv = v_target - self._vel_sp
        n = float(np.linalg.norm(dv))
        lim = g.accel_max_m_s2 * dt
        if n > lim:
            dv *= lim / n
        self._vel_sp = self._vel_sp + dv
        a_ff = dv / dt

        # velocity -> acceleration (PI), + drag feed-forward, -> thrust vector
        e = self._vel_sp - v
        kp = np.array([g.vel_p_xy, g.vel_p_xy, g.vel_p_z])
        a = a_ff + kp * e + self._vel_int + self.drag * self._vel_sp / self.mass
        f = self.mass * (a + np.array([0.0, 0.0, GRAVITY]))
        f, sat_xy, sat_z = self._limit_thrust(f)
        if not freeze:
            ki = np.array([g.vel_i_xy, g.vel_i_xy, g.vel_i_z])
            di = ki * e * dt
            if sat_xy and float(np.dot(di[:2], a[:2])) > 0:
                di[:2] = 0.0
            if sat_z and di[2] * (a[2]) > 0:
                di[2] = 0.0
            self._vel_int = self._vel_int + di
            nxy = math.hypot(self._vel_int[0], self._vel_int[1])
            if nxy > g.vel_i_max_m_s2:
                self._vel_int[:2] *= g.vel_i_max_m_s2 / nxy
            self._vel_int[2] = min(max(self._vel_int[2], -g.vel_i_max_m_s2), g.vel_i_max_m_s2)

        # thrust vector + yaw -> attitude setpoint
        zb = f / np.linalg.norm(f)
        yc = np.array([-math.sin(self._yaw_sp), math.cos(self._yaw_sp), 0.0])
        xb = _cross(yc, zb)
        xb /= np.linalg.norm(xb)
        yb = _cross(zb, xb)
        q_sp = matrix_to_quat(np.column_stack([xb, yb, zb]))
        R = quat_to_matrix(q)
        thrust = float(np.dot(f, R[:, 2]))
        thrust = min(max(thrust, self.thrust_min), self.thrust_max)

        # attitude -> body rates (tilt first, then yaw with a reduced weight)
        rate_sp = self._attitude_rates(q, R, q_sp)
        rate_sp += quat_to_matrix(quat_conj(q)) @ np.array([0.0, 0.0, yaw_rate_ff])
        rate_sp[:2] = np.clip(rate_sp[:2], -g.max_rate_rp_rad_s, g.max_rate_rp_rad_s)
        rate_sp[2] = min(max(rate_sp[2], -self.max_yaw_rate), self.max_yaw_rate)

        # rates -> torques (PI, inertia-scaled, gyroscopic term cancelled)
        er = rate_sp - w
        alpha = np.asarray(g.rate_p) * er + self._rate_int
        torque = self.inertia * alpha + _cross(w, self.inertia * w)

        speeds = self.mixer.speeds(thrust, torque)
        if not freeze:
            di = np.asarray(g.rate_i) * er * dt
            # anti-windup: an axis the mixer had to scale down does not integrate further out
            if self.mixer.last_scale[0] < 1.0:
                di[:2] = np.where(di[:2] * alpha[:2] > 0, 0.0, di[:2])
            if self.mixer.last_scale[1] < 1.0 and di[2] * alpha[2] > 0:
                di[2] = 0.0
            self._rate_int = np.clip(self._rate_int + di, -g.rate_i_max_rad_s2, g.rate_i_max_rad_s2)

        # landing: touchdown = contact, or a stalled descent at below-hover thrust
        if self.mode == "land":
            self._land_t += dt
            stalled = (self._land_t > 1.0 and v[2] > -0.3 * g.land_speed_m_s
                       and thrust < 0.9 * self.mass * GRAVITY)
            self._touchdown_t = self._touchdown_t + dt if (state.ground_contact or stalled) else 0.0
            if self._touchdown_t >= g.touchdown_time_s:
                self.mode = "idle"
                self.landed = True
                self._reset_integrators()
                speeds = np.zeros(4)

        self._leg_start_pending = False
        self.out = ControlOutput(self._vel_sp.copy(), a, f, q_sp, rate_sp, thrust, torque, speeds, sat_xy, sat_z)
        return speeds

    # ---------------------------------------------------------------- pieces

    def _reset_integrators(self) -> None:
        self._vel_int = np.zeros(3)
        self._rate_int = np.zeros(3)
        self._vel_sp = np.zeros(3)

    def _leg_velocity(self, p: np.ndarray) -> np.ndarray:
        """Path follower on the straight leg start -> target (see the module docstring)."""
        g = self.gains
        if self._leg_start_pending:
            self._leg_start = p.copy()
        tgt = self._target
        d_vec = tgt - self._leg_start
        length = float(np.linalg.norm(d_vec))
        to_go = tgt - p
        if length < 1e-6:
            u = None
        else:
            u = d_vec / length
        a_brake = g.brake_fraction * g.accel_max_m_s2
        if u is None:
            dist = float(np.linalg.norm(to_go))
            spd = min(sqrt_profile(dist, g.pos_p, a_brake), self._speed)
            v = to_go * (spd / dist) if dist > 1e-9 else np.zeros(3)
        else:
            along = float(np.dot(to_go, u))          # metres still to go along the leg
            cross = to_go - along * u                # from the vehicle back onto the line
            spd = math.copysign(min(sqrt_profile(abs(along), g.pos_p, a_brake), self._speed), along)
            c = float(np.linalg.norm(cross))
            vc = cross * (min(sqrt_profile(c, g.pos_p, a_brake), self.max_speed) / c) if c > 1e-9 else 0.0
            v = spd * u + vc
        # keep the climb / sink rate within the airframe's limits, scaling the whole vector
        s = 1.0
        if v[2] > self.max_ascent:
            s = self.max_ascent / v[2]
        elif v[2] < -self.max_descent:
            s = -self.max_descent / v[2]
        h = math.hypot(v[0], v[1])
        if h * s > self.max_speed:
            s = self.max_speed / h
        return v * s

    def _limit_thrust(self, f: np.ndarray) -> tuple[np.ndarray, bool, bool]:
        """Vertical first: clip f_z to [thrust_min, thrust_max]; then the horizontal part to the
        tilt limit and to what is left of thrust_max."""
        f = f.copy()
        sat_z = False
        if f[2] < self.thrust_min:
            f[2], sat_z = self.thrust_min, True
        elif f[2] > self.thrust_max:
            f[2], sat_z = self.thrust_max, True
        h = math.hypot(f[0], f[1])
        h_max = min(f[2] * self.tan_tilt, math.sqrt(max(self.thrust_max ** 2 - f[2] ** 2, 0.0)))
        sat_xy = h > h_max
        if sat_xy:
            f[:2] *= h_max / h
        return f, sat_xy, sat_z

    def _attitude_rates(self, q: np.ndarray, R: np.ndarray, q_sp: np.ndarray) -> np.ndarray:
        """Body rate setpoint from the attitude error (the PX4 scheme): first the shortest
        rotation that aligns the thrust axis, then the yaw about it weighted by
        att_p_yaw / att_p_rp, then rates = att_p_rp * 2 * vector part of q^-1 q_sp."""
        g = self.gains
        ez = R[:, 2]
        ez_sp = quat_to_matrix(q_sp)[:, 2]
        q_red = quat_mul(quat_between(ez, ez_sp), q)
        if abs(q_red[0]) > 1 - 1e-5 or abs(q_red[1]) > 1 - 1e-5:
            q_red = q_sp                       # thrust axis upside down: full attitude control
        q_mix = quat_mul(quat_conj(q_red), q_sp)
        if q_mix[3] < 0:
            q_mix = -q_mix
        yaw_w = min(max(g.att_p_yaw / g.att_p_rp, 0.0), 1.0)
        wz = min(max(q_mix[3], -1.0), 1.0)
        zz = min(max(q_mix[2], -1.0), 1.0)
        q_sp2 = quat_mul(q_red, np.array([0.0, 0.0, math.sin(yaw_w * math.asin(zz)),
                                          math.cos(yaw_w * math.acos(wz))]))
        qe = quat_mul(quat_conj(q), q_sp2)
        eq = 2.0 * (qe[:3] if qe[3] >= 0 else -qe[:3])
        return g.att_p_rp * eq
