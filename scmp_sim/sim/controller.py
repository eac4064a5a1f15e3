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

from . import fastloop as fl
from .airframe import GRAVITY, Airframe

MODES = ("idle", "takeoff", "position", "velocity", "land")


# --------------------------------------------------------------------------------------------
# state and gains
# --------------------------------------------------------------------------------------------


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
# quaternion helpers (x, y, z, w): the compiled kernel's, so Python and kernel share one copy
# --------------------------------------------------------------------------------------------

quat_mul = fl.quat_mul
quat_conj = fl.quat_conj
quat_to_matrix = fl.quat_to_matrix
matrix_to_quat = fl.matrix_to_quat
quat_between = fl.quat_between
yaw_of = fl.yaw_of
sqrt_profile = fl.sqrt_profile
_wrap = fl.wrap_angle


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
        four rotors can give), then the roll/pitch torque is scaled down until it fits, then yaw
        (so yaw is given up first, roll/pitch next, thrust last). ``fastloop.mix_forces``."""
        f = np.empty(4)
        t = np.asarray(torque, dtype=float)
        self.last_scale = fl.mix_forces(float(thrust), float(t[0]), float(t[1]), float(t[2]), self.A_inv,
                                        self.f_min, self.f_max, f)
        return f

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

    The loop itself is ``fastloop.control_step`` (compiled); this class holds its state array
    ``state_array`` (layout ``fastloop.S_*``) and parameters ``params`` (``fastloop.P_*``), so
    the simulator's compiled free-flight loop runs the very same controller.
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
        self.params = self._pack_params()
        self.a_inv = np.ascontiguousarray(self.mixer.A_inv, dtype=float)
        self.state_array = np.zeros(fl.S_SIZE)
        s = self.state_array
        s[fl.S_SPEED] = self.gains.default_speed_m_s
        s[[fl.S_YAW_TARGET, fl.S_YAW_SP, fl.S_LAND_XY, fl.S_LAND_XY + 1, fl.S_TAKEOFF_Z0]] = math.nan
        self._out = np.zeros(fl.O_SIZE)
        self._out[fl.O_Q_SP + 3] = 1.0

    def _pack_params(self) -> np.ndarray:
        g, m = self.gains, self.mixer
        prm = np.zeros(fl.P_SIZE)
        for i, v in ((fl.P_POS_P, g.pos_p), (fl.P_ACCEL_MAX, g.accel_max_m_s2), (fl.P_BRAKE_FRACTION, g.brake_fraction),
                     (fl.P_VEL_P_XY, g.vel_p_xy), (fl.P_VEL_I_XY, g.vel_i_xy), (fl.P_VEL_P_Z, g.vel_p_z),
                     (fl.P_VEL_I_Z, g.vel_i_z), (fl.P_VEL_I_MAX, g.vel_i_max_m_s2), (fl.P_ATT_P_RP, g.att_p_rp),
                     (fl.P_ATT_P_YAW, g.att_p_yaw), (fl.P_YAW_ACCEL_MAX, g.yaw_accel_max_rad_s2),
                     (fl.P_MAX_RATE_RP, g.max_rate_rp_rad_s), (fl.P_RATE_I_MAX, g.rate_i_max_rad_s2),
                     (fl.P_LAND_SPEED, g.land_speed_m_s), (fl.P_ARRIVE_TOL, g.arrive_tolerance_m),
                     (fl.P_TOUCHDOWN_TIME, g.touchdown_time_s), (fl.P_LIFT_CLEARANCE, g.lift_clearance_m),
                     (fl.P_MASS, self.mass), (fl.P_MAX_SPEED, self.max_speed), (fl.P_MAX_ASCENT, self.max_ascent),
                     (fl.P_MAX_DESCENT, self.max_descent), (fl.P_TAN_TILT, self.tan_tilt),
                     (fl.P_MAX_YAW_RATE, self.max_yaw_rate), (fl.P_THRUST_MAX, self.thrust_max),
                     (fl.P_THRUST_MIN, self.thrust_min), (fl.P_F_MIN, m.f_min), (fl.P_F_MAX, m.f_max),
                     (fl.P_W_MIN, m.w_min), (fl.P_W_MAX, m.w_max), (fl.P_KF, m.kf), (fl.P_GRAVITY, GRAVITY)):
            prm[i] = v
        prm[fl.P_RATE_P:fl.P_RATE_P + 3] = g.rate_p
        prm[fl.P_RATE_I:fl.P_RATE_I + 3] = g.rate_i
        prm[fl.P_INERTIA:fl.P_INERTIA + 3] = self.inertia
        prm[fl.P_DRAG:fl.P_DRAG + 3] = self.drag
        prm[fl.P_A_INV:fl.P_A_INV + 16] = m.A_inv.reshape(-1)
        return prm

    # ---------------------------------------------------------------- state views

    @property
    def mode(self) -> str:
        return MODES[int(self.state_array[fl.S_MODE])]

    def _set_mode(self, name: str) -> None:
        self.state_array[fl.S_MODE] = MODES.index(name)

    @property
    def landed(self) -> bool:
        """Set when a land() ended in a touchdown."""
        return bool(self.state_array[fl.S_LANDED])

    @property
    def target(self) -> np.ndarray:
        return self.state_array[fl.S_TARGET:fl.S_TARGET + 3].copy()

    @property
    def out(self) -> ControlOutput:
        """The last step's intermediate set-points."""
        o = self._out
        return ControlOutput(o[fl.O_VEL_SP:fl.O_VEL_SP + 3].copy(), o[fl.O_ACCEL_SP:fl.O_ACCEL_SP + 3].copy(),
                             o[fl.O_THRUST_VEC:fl.O_THRUST_VEC + 3].copy(), o[fl.O_Q_SP:fl.O_Q_SP + 4].copy(),
                             o[fl.O_RATE_SP:fl.O_RATE_SP + 3].copy(), float(o[fl.O_THRUST]),
                             o[fl.O_TORQUE:fl.O_TORQUE + 3].copy(), o[fl.O_SPEEDS:fl.O_SPEEDS + 4].copy(),
                             bool(o[fl.O_SAT_XY]), bool(o[fl.O_SAT_Z]))

    @property
    def output_array(self) -> np.ndarray:
        """The kernel's raw output array (``fastloop.O_*``), for the compiled loop."""
        return self._out

    def _reset_integrators(self) -> None:
        self.state_array[fl.S_VEL_INT:fl.S_VEL_SP + 3] = 0.0

    # ---------------------------------------------------------------- commands

    def idle(self) -> None:
        """Rotors to 0 (disarm-like). Safe in flight only if you mean to drop."""
        self._set_mode("idle")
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
        sp = self.gains.default_speed_m_s if speed is None else _finite_scalar(speed, "cruise speed")
        if sp <= 0:
            raise ValueError(f"cruise speed must be > 0 m/s, got {sp}")
        y = math.nan if yaw is None else _wrap(_finite_scalar(yaw, "yaw"))
        sp = min(sp, self.max_speed)
        s = self.state_array
        same_yaw = (math.isnan(y) and math.isnan(s[fl.S_YAW_TARGET])) or y == s[fl.S_YAW_TARGET]
        if self.mode == "position" and np.array_equal(p, self.target) and sp == s[fl.S_SPEED] and same_yaw:
            return                         # the same command again: keep flying the same leg
        s[fl.S_TARGET:fl.S_TARGET + 3] = p
        s[fl.S_SPEED] = sp
        s[fl.S_YAW_TARGET] = y
        s[fl.S_LEG_PENDING] = 1.0          # latched from the state at the next update
        if self.mode == "idle":
            self._reset_integrators()
        self._set_mode("position")
        s[fl.S_LANDED] = 0.0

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
        s = self.state_array
        s[fl.S_VEL_CMD:fl.S_VEL_CMD + 3] = v
        s[fl.S_YAW_TARGET] = math.nan
        s[fl.S_YAW_RATE_CMD] = min(max(r, -self.max_yaw_rate), self.max_yaw_rate)
        if self.mode == "idle":
            self._reset_integrators()
        self._set_mode("velocity")
        s[fl.S_LANDED] = 0.0

    def takeoff(self, altitude_z: float, speed: float | None = None) -> None:
        """Climb vertically from where the vehicle is to ENU z = ``altitude_z`` (m, same frame as the
        position targets; the caller adds the ground height) at ``speed`` (default
        ``Gains.takeoff_speed_m_s``, saturating at max_ascent), then hold there.
        Raises ValueError for non-finite numbers or a non-positive speed."""
        z = _finite_scalar(altitude_z, "take-off altitude")
        sp = self.gains.takeoff_speed_m_s if speed is None else _finite_scalar(speed, "take-off speed")
        if sp <= 0:
            raise ValueError(f"take-off speed must be > 0 m/s, got {sp}")
        s = self.state_array
        s[fl.S_TARGET:fl.S_TARGET + 3] = (math.nan, math.nan, z)   # x, y latched at the next update
        s[fl.S_SPEED] = min(sp, self.max_ascent)
        s[fl.S_LEG_PENDING] = 1.0
        s[fl.S_TAKEOFF_Z0] = math.nan
        s[fl.S_YAW_TARGET] = math.nan
        self._reset_integrators()
        self._set_mode("takeoff")
        s[fl.S_LANDED] = 0.0

    def land(self) -> None:
        """Hold the horizontal position, descend at ``Gains.land_speed_m_s`` and cut the motors on
        touchdown (``mode`` -> idle, ``landed`` -> True)."""
        if self.mode == "idle":
            return
        s = self.state_array
        s[fl.S_LAND_XY:fl.S_LAND_XY + 2] = math.nan
        s[fl.S_TOUCHDOWN_T] = 0.0
        s[fl.S_LAND_T] = 0.0
        s[fl.S_YAW_TARGET] = math.nan
        self._set_mode("land")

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
        return self.update_arrays(p, v, q, w, bool(state.ground_contact), dt)

    def update_arrays(self, p: np.ndarray, v: np.ndarray, q: np.ndarray, w: np.ndarray, contact: bool,
                      dt: float) -> np.ndarray:
        """``update`` without the checks, on float64 arrays (the simulator's hot path)."""
        fl.control_step(self.state_array, self.params, self.a_inv, p, v, q, w, contact, dt, self._out)
        return self._out[fl.O_SPEEDS:fl.O_SPEEDS + 4].copy()
