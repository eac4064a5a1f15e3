"""Rotor and aerodynamic forces on the simulated M100 (PyBullet), and the wind.

PyBullet integrates the rigid body (mass and inertia from the URDF); this module adds, every
physics step, what PyBullet does not know about:

* each rotor's thrust kf w_i^2 along the body +z axis at the rotor hub (``rotor_positions``),
* the rotors' drag torque: rotors 0 and 1 spin CCW seen from above, so the body feels
  -km kf w^2 about its z axis; rotors 2 and 3 spin CW and give +km kf w^2,
* linear aerodynamic drag -c (v - wind) per world axis at the centre of mass
  (c = ``aero.linear_drag_n_per_m_s``).

The rotor speeds follow the commanded speeds with a first-order lag (``time_constant_up_s`` when
speeding up, ``time_constant_down_s`` when slowing down), integrated exactly over a step, and stay
within [min_speed_rad_s, max_speed_rad_s].

Frames: PyBullet reports (and ``LINK_FRAME`` forces on the base use) the base's *inertial* frame,
which need not be the URDF's base_link frame. Here every force is applied in ``WORLD_FRAME``
after converting the rotor positions from base_link to world with the inertial offset taken out
(``base_link_pose``), so a URDF with an offset or rotated inertial frame still gets its thrust at
the right place. External forces are cleared by every ``p.stepSimulation()``: call ``apply`` once
before every step.

Also call ``configure_body`` once after loading: PyBullet's default linear and angular damping
(0.04) would add a drag this module does not model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from .airframe import Airframe
from .controller import FlightState, Mixer, quat_to_matrix, rotor_positions


def _as3(v, what: str, one_ok: bool = False) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be numbers, got {v!r}") from None
    if one_ok and a.size == 1:
        a = np.array([a[0], a[0], 0.5 * a[0]])
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be 3 finite numbers{' (or one)' if one_ok else ''}, got {v!r}")
    return a


@dataclass(eq=False)
class Wind:
    """Wind velocity (ENU m/s) = ``mean`` + gusts.

    The gusts are first-order (Gauss-Markov) filtered white noise per axis, a first-order
    stand-in for the Dryden model: g_k+1 = g_k e^(-dt/T) + sigma sqrt(1 - e^(-2 dt/T)) n_k with
    n_k ~ N(0, 1), so each axis has standard deviation sigma and correlation time T
    (``gust_time_constant_s``). ``gust_std_m_s`` is one number (horizontal sigma; the vertical gets
    half, as Dryden's low-altitude intensities are ~2x larger horizontally) or three. ``seed`` makes
    the gust sequence reproducible; ``reset()`` restarts it. The default is calm air.
    """

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float | tuple[float, float, float] = 0.0
    gust_time_constant_s: float = 2.0
    seed: int = 0
    _gust: np.ndarray = field(init=False, repr=False)
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        self._mean = _as3(self.mean, "wind mean")
        self._std = _as3(self.gust_std_m_s, "gust intensity", one_ok=True)
        if np.any(self._std < 0):
            raise ValueError(f"gust intensity must be >= 0, got {self.gust_std_m_s!r}")
        if not (self.gust_time_constant_s > 0 and math.isfinite(self.gust_time_constant_s)):
            raise ValueError(f"gust time constant must be > 0 s, got {self.gust_time_constant_s!r}")
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._gust = self._std * self._rng.standard_normal(3)   # start in the stationary distribution

    @property
    def velocity(self) -> np.ndarray:
        """The current wind (mean + gust), ENU m/s."""
        return self._mean + self._gust

    def step(self, dt: float) -> np.ndarray:
        """Advance the gusts by dt seconds; returns the new wind velocity."""
        if np.any(self._std > 0):
            phi = math.exp(-dt / self.gust_time_constant_s)
            self._gust = phi * self._gust + self._std * math.sqrt(1 - phi * phi) * self._rng.standard_normal(3)
        return self.velocity


def configure_body(client: int, body: int) -> None:
    """Turn off PyBullet's built-in velocity damping on every link (drag is modelled here)."""
    for link in range(-1, p.getNumJoints(body, physicsClientId=client)):
        p.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=client)


def base_link_pose(client: int, body: int, inertial=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position (3,), rotation (3, 3), quaternion xyzw) of the URDF base_link frame in the world.

    PyBullet's base pose is that of the inertial frame; the base_link frame is that pose times the
    inverse of the local inertial frame (``getDynamicsInfo`` items 3 and 4; pass them as
    ``inertial`` = (position, orientation) to save the query)."""
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    if inertial is None:
        info = p.getDynamicsInfo(body, -1, physicsClientId=client)
        inertial = (info[3], info[4])
    lp, lo = inertial
    if max(abs(x) for x in lp) < 1e-12 and abs(lo[3]) > 1 - 1e-12:
        q = np.asarray(orn, dtype=float)
        return np.asarray(pos, dtype=float), quat_to_matrix(q), q
    ip, io = p.invertTransform(lp, lo)
    lpos, lorn = p.multiplyTransforms(pos, orn, ip, io)
    q = np.asarray(lorn, dtype=float)
    return np.asarray(lpos, dtype=float), quat_to_matrix(q), q


def read_state(client: int, body: int, ground: int | None = None, inertial=None) -> FlightState:
    """The controller's view of the body: base_link origin position and velocity (ENU), attitude
    (xyzw) and body-frame angular velocity; ``ground_contact`` if ``ground`` (a body id) touches.
    ``inertial``: see :func:`base_link_pose`."""
    pos, R, q = base_link_pose(client, body, inertial)
    com, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
    v, w = p.getBaseVelocity(body, physicsClientId=client)
    v = np.asarray(v, dtype=float)
    w = np.asarray(w, dtype=float)
    v = v + np.cross(w, pos - np.asarray(com))          # velocity of the base_link origin
    contact = bool(ground is not None and p.getContactPoints(body, ground, physicsClientId=client))
    return FlightState(pos, v, q, R.T @ w, contact)


class RotorDynamics:
    """Per-rotor speed state (rad/s) with first-order motor lag, and the forces it produces."""

    def __init__(self, airframe: Airframe):
        r = airframe.rotor
        self.airframe = airframe
        self.kf = r.thrust_coefficient
        self.km = r.moment_constant_m
        self.tau_up = r.time_constant_up_s
        self.tau_down = r.time_constant_down_s
        self.w_min = r.min_speed_rad_s
        self.w_max = r.max_speed_rad_s
        self.positions = rotor_positions(airframe)          # body frame, (4, 3)
        self.spin = Mixer(airframe).spin                     # -1 for CCW rotors 0, 1; +1 for CW 2, 3
        self.drag = np.asarray(airframe.aero.linear_drag_n_per_m_s, dtype=float)
        self.w = np.zeros(r.count)

    def reset(self, w=None) -> None:
        """Set the rotor speeds (default all stopped)."""
        self.w = np.zeros(len(self.w)) if w is None else np.clip(np.asarray(w, dtype=float), self.w_min, self.w_max)

    def step(self, dt: float, commanded_w) -> np.ndarray:
        """Advance the motor lag by dt toward the commanded speeds (clipped to [min, max]);
        exact for a first-order lag with a constant command over the step."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        c = np.asarray(commanded_w, dtype=float)
        if c.shape != self.w.shape or not np.all(np.isfinite(c)):
            raise ValueError(f"commanded rotor speeds must be {len(self.w)} finite numbers, got {c!r}")
        c = np.clip(c, self.w_min, self.w_max)
        tau = np.where(c > self.w, self.tau_up, self.tau_down)
        w = self.w + (c - self.w) * (1.0 - np.exp(-dt / tau))
        w = np.where(np.abs(c - w) < 1e-3, c, w)        # settled (and a stopping rotor stops)
        self.w = np.clip(w, self.w_min, self.w_max)
        return self.w

    @property
    def thrusts(self) -> np.ndarray:
        """Per-rotor thrust kf w^2 (N) at the current speeds."""
        return self.kf * self.w ** 2

    def apply(self, client: int, body: int, dt: float, commanded_w, wind_enu=None) -> np.ndarray:
        """Advance the rotors by dt, then apply thrust, yaw torque and drag to ``body``'s base for
        the next ``p.stepSimulation()``. Returns the rotor speeds (rad/s) used."""
        w = self.step(dt, commanded_w)
        pos, R, _ = base_link_pose(client, body)
        com, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
        v, _ = p.getBaseVelocity(body, physicsClientId=client)
        f = self.kf * w ** 2
        z = R[:, 2]
        hubs = pos + self.positions @ R.T
        for i in range(len(w)):
            if f[i] > 0.0:
                p.applyExternalForce(body, -1, (f[i] * z).tolist(), hubs[i].tolist(), p.WORLD_FRAME,
                                     physicsClientId=client)
        tz = float(self.km * np.dot(self.spin, f))
        if tz != 0.0:
            p.applyExternalTorque(body, -1, (tz * z).tolist(), p.WORLD_FRAME, physicsClientId=client)
        air = np.asarray(v, dtype=float) - (np.zeros(3) if wind_enu is None else np.asarray(wind_enu, dtype=float))
        drag = -self.drag * air
        p.applyExternalForce(body, -1, drag.tolist(), list(com), p.WORLD_FRAME, physicsClientId=client)
        return w
