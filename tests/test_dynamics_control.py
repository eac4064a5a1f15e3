"""Rotor dynamics (scmp_sim.sim.dynamics) and the cascaded flight controller (scmp_sim.sim.controller)
in a real PyBullet DIRECT scene: ground plane, 240 Hz, the M100 URDF (or a stand-in body with the
same mass and inertia while the URDF is missing)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from scmp_sim.sim.airframe import ASSETS, GRAVITY, load_airframe
from scmp_sim.sim.controller import FlightController, FlightState, Gains, Mixer, yaw_of
from scmp_sim.sim.dynamics import (
    RotorDynamics,
    Wind,
    base_link_pose,
    configure_body,
    read_state,
)

AF = load_airframe()
HZ = AF.controller.physics_hz
DT = 1.0 / HZ
URDF = ASSETS / "m100.urdf"
W_HOVER = AF.hover_rotor_speed_rad_s


def _stand_in(c: int, start) -> int:
    """A box with the airframe's mass and inertia, its bottom at the landing-gear height."""
    b = AF.body
    sx, sy, sz = b.centre_size_m
    bottom = -(b.landing_gear_height_m + sz / 2)
    half = [sx / 2, sy / 2, (sz / 2 - bottom) / 2]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, collisionFramePosition=[0, 0, (sz / 2 + bottom) / 2],
                                 physicsClientId=c)
    body = p.createMultiBody(baseMass=b.mass_kg, baseCollisionShapeIndex=col, baseInertialFramePosition=[0, 0, 0],
                             basePosition=start, physicsClientId=c)
    p.changeDynamics(body, -1, localInertiaDiagonal=[b.ixx_kg_m2, b.iyy_kg_m2, b.izz_kg_m2], physicsClientId=c)
    return body


class Scene:
    """One PyBullet world: ground plane, the vehicle, rotor dynamics, controller, optional wind."""

    def __init__(self, start=(0.0, 0.0, 10.0), rotors=W_HOVER, wind: Wind | None = None, gains: Gains | None = None):
        self.c = p.connect(p.DIRECT)
        p.setGravity(0, 0, -GRAVITY, physicsClientId=self.c)
        p.setTimeStep(DT, physicsClientId=self.c)
        p.setRealTimeSimulation(0, physicsClientId=self.c)
        self.plane = p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.c),
                                       physicsClientId=self.c)
        if URDF.exists():
            self.body = p.loadURDF(str(URDF), list(start), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.c)
        else:  # pragma: no cover - only while the URDF is being written
            self.body = _stand_in(self.c, list(start))
        configure_body(self.c, self.body)
        self.rotors = RotorDynamics(AF)
        self.rotors.reset([rotors] * 4)
        self.ctl = FlightController(AF, gains)
        self.wind = wind
        self.t = 0.0

    def place_on_ground(self) -> float:
        """Drop the vehicle so its lowest point touches the plane; returns the base z there."""
        lo, _ = p.getAABB(self.body, -1, physicsClientId=self.c)
        z_lo = min([lo[2]] + [p.getAABB(self.body, j, physicsClientId=self.c)[0][2]
                              for j in range(p.getNumJoints(self.body, physicsClientId=self.c))])
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.c)
        p.resetBasePositionAndOrientation(self.body, [pos[0], pos[1], pos[2] - z_lo + 0.002], orn,
                                          physicsClientId=self.c)
        return pos[2] - z_lo + 0.002

    def state(self) -> FlightState:
        return read_state(self.c, self.body, self.plane)

    def run(self, seconds: float, until=None) -> dict[str, np.ndarray]:
        """Step the closed loop; returns the logged t, pos, vel, quat, w (rotor speeds), cmd, mode."""
        n = round(seconds * HZ)
        log = {k: [] for k in ("t", "pos", "vel", "quat", "w", "cmd", "idle")}
        for _ in range(n):
            s = self.state()
            cmd = self.ctl.update(s, DT)
            wind = self.wind.step(DT) if self.wind is not None else None
            w = self.rotors.apply(self.c, self.body, DT, cmd, wind)
            p.stepSimulation(physicsClientId=self.c)
            self.t += DT
            for k, v in (("t", self.t), ("pos", s.position), ("vel", s.velocity), ("quat", s.attitude),
                         ("w", w.copy()), ("cmd", cmd), ("idle", self.ctl.mode == "idle")):
                log[k].append(v)
            if until is not None and until(self):
                break
        return {k: np.array(v) for k, v in log.items()}

    def close(self):
        p.disconnect(self.c)


@pytest.fixture
def scene():
    made = []

    def make(**kw) -> Scene:
        s = Scene(**kw)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def _settling(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """Time (from t[0]) after which |err| stays within band."""
    out = np.nonzero(np.abs(err) > band)[0]
    return 0.0 if out.size == 0 else float(t[out[-1]] - t[0] + DT)


# ------------------------------------------------------------------------------------------------


def test_hover_holds_and_rotor_speed_matches_theory(scene):
    s = scene(start=(0.0, 0.0, 10.0), rotors=0.0)       # spawned in the air, rotors at rest
    s.ctl.set_position_target([0.0, 0.0, 10.0], speed=5.0)
    s.run(3.0)                                            # settle
    log = s.run(10.0)
    pos = log["pos"]
    assert np.abs(pos[:, 2] - 10.0).max() <= 0.2
    assert np.hypot(pos[:, 0], pos[:, 1]).max() <= 0.3
    w_mean = log["w"].mean()
    theory = math.sqrt(AF.body.mass_kg * GRAVITY / (4 * AF.rotor.thrust_coefficient))
    assert theory == pytest.approx(W_HOVER)
    assert w_mean == pytest.approx(theory, rel=0.02)
    assert log["w"].max() <= AF.rotor.max_speed_rad_s


@pytest.mark.parametrize("axis", [0, 2], ids=["horizontal", "vertical"])
def test_10m_step_settles_within_5s_with_small_overshoot(scene, axis):
    s = scene(start=(0.0, 0.0, 10.0))
    s.ctl.set_position_target([0.0, 0.0, 10.0], speed=5.0)
    s.run(2.0)
    start = s.state().position.copy()
    target = start.copy()
    target[axis] += 10.0
    s.ctl.set_position_target(target, speed=5.0)
    log = s.run(8.0)
    x = log["pos"][:, axis] - start[axis]
    overshoot = (x.max() - 10.0) / 10.0
    assert overshoot < 0.20
    assert _settling(log["t"], x - 10.0, 0.2) <= 5.0          # 2 % band
    others = [i for i in range(3) if i != axis]
    assert np.abs(log["pos"][:, others] - start[others]).max() < 0.3
    assert log["w"].max() <= AF.rotor.max_speed_rad_s


def test_straight_leg_cross_track_and_constant_speed(scene):
    s = scene(start=(0.0, 0.0, 10.0))
    s.ctl.set_position_target([0.0, 0.0, 10.0], speed=5.0)
    s.run(1.0)
    a = s.state().position.copy()
    heading = math.radians(30.0)                           # not along an axis
    u = np.array([math.cos(heading), math.sin(heading), 0.0])
    b = a + 60.0 * u
    s.ctl.set_position_target(b, speed=5.0)
    log = s.run(20.0, until=lambda sc: np.linalg.norm(sc.state().position - b) < 0.1
                 and np.linalg.norm(sc.state().velocity) < 0.1)
    r = log["pos"] - a
    along = r @ u
    cross = np.linalg.norm(r - np.outer(along, u), axis=1)
    assert math.sqrt(float(np.mean(cross ** 2))) <= 0.5
    mid = (along > 15.0) & (along < 45.0)
    speed = log["vel"][mid] @ u
    assert mid.sum() > HZ                                  # at least a second of cruise
    assert np.all(np.abs(speed - 5.0) <= 0.5)
    assert np.linalg.norm(log["pos"][-1] - b) < 0.3


def test_motor_lag_time_constants_and_limits():
    r = AF.rotor
    for dt in (DT, 1e-4):
        rot = RotorDynamics(AF)
        for w0, w1, tau in ((W_HOVER, 800.0, r.time_constant_up_s), (W_HOVER, 300.0, r.time_constant_down_s)):
            rot.reset([w0] * 4)
            t, w = [0.0], [w0]
            while t[-1] < 5 * tau:
                w.append(rot.step(dt, [w1] * 4)[0])
                t.append(t[-1] + dt)
            frac = (np.array(w) - w0) / (w1 - w0)
            t63 = float(np.interp(1 - math.exp(-1), frac, t))
            assert t63 == pytest.approx(tau, rel=0.10), (dt, w1)
    rot = RotorDynamics(AF)
    rot.reset([W_HOVER] * 4)
    for _ in range(200):
        w = rot.step(DT, [5000.0, -50.0, 1e9, 0.0])
        assert np.all(w <= r.max_speed_rad_s) and np.all(w >= r.min_speed_rad_s)
    assert w[0] == pytest.approx(r.max_speed_rad_s) and w[1] == r.min_speed_rad_s
    with pytest.raises(ValueError):
        rot.step(DT, [np.nan, 0, 0, 0])
    with pytest.raises(ValueError):
        rot.step(0.0, [0, 0, 0, 0])


def test_rotor_forces_and_mixer_signs(scene):
    """Commanding a body torque through the mixer turns the body the right way in PyBullet
    (checks the X layout, the spin directions and the force frames together)."""
    mixer = Mixer(AF)
    inertia = np.array([AF.body.ixx_kg_m2, AF.body.iyy_kg_m2, AF.body.izz_kg_m2])
    weight = AF.body.mass_kg * GRAVITY
    assert mixer.wrench(mixer.speeds(weight, np.zeros(3))) == pytest.approx([weight, 0, 0, 0], abs=1e-9)
    for axis, tau in ((0, 0.5), (1, 0.5), (2, 0.2), (2, -0.2)):
        torque = np.zeros(3)
        torque[axis] = tau
        w_cmd = mixer.speeds(weight, torque)
        assert mixer.wrench(w_cmd) == pytest.approx([weight, *torque], abs=1e-9)
        s = scene(start=(0.0, 0.0, 10.0))
        p.resetBasePositionAndOrientation(s.body, [0, 0, 10], p.getQuaternionFromEuler([0.3, -0.2, 1.0]),
                                          physicsClientId=s.c)
        s.rotors.reset(w_cmd)
        for _ in range(24):                                # 0.1 s
            s.rotors.apply(s.c, s.body, DT, w_cmd)
            p.stepSimulation(physicsClientId=s.c)
        rate = s.state().angular_velocity
        expect = tau / inertia[axis] * 0.1
        assert rate[axis] == pytest.approx(expect, rel=0.05)
        assert np.abs(np.delete(rate, axis)).max() < 0.05 * abs(expect)


def test_offset_inertial_frame_pose_and_hold():
    """A base whose inertial frame is offset and rotated from its link frame: the base_link pose
    is recovered, and the controller still holds position (the rate integrators take the torque
    of the 2 cm centre-of-mass offset)."""
    c = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        p.setTimeStep(DT, physicsClientId=c)
        b = AF.body
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.14, 0.14, 0.045], physicsClientId=c)
        q0 = p.getQuaternionFromEuler([0.1, -0.05, 0.3])
        body = p.createMultiBody(b.mass_kg, col, -1, [1.0, 2.0, 10.0], q0, baseInertialFramePosition=[0.02, 0.0, -0.02],
                                 baseInertialFrameOrientation=p.getQuaternionFromEuler([0.0, 0.0, 0.4]),
                                 physicsClientId=c)
        p.changeDynamics(body, -1, localInertiaDiagonal=[b.ixx_kg_m2, b.iyy_kg_m2, b.izz_kg_m2], physicsClientId=c)
        configure_body(c, body)
        pos, _, q = base_link_pose(c, body)
        assert pos == pytest.approx([1.0, 2.0, 10.0], abs=1e-6)
        assert abs(float(np.dot(q, q0))) == pytest.approx(1.0, abs=1e-6)
        rot, ctl = RotorDynamics(AF), FlightController(AF)
        rot.reset([W_HOVER] * 4)
        ctl.set_position_target([1.0, 2.0, 10.0], speed=5.0)
        dev = []
        for k in range(6 * HZ):
            s = read_state(c, body)
            rot.apply(c, body, DT, ctl.update(s, DT))
            p.stepSimulation(physicsClientId=c)
            if k > 3 * HZ:
                dev.append(np.linalg.norm(s.position - [1.0, 2.0, 10.0]))
        assert max(dev) < 0.3
    finally:
        p.disconnect(c)


def test_wind_steady_plus_gusts_position_hold(scene):
    wind = Wind(mean=(3.0, 4.0, 0.0), gust_std_m_s=1.5, gust_time_constant_s=2.0, seed=7)
    s = scene(start=(0.0, 0.0, 10.0))
    s.ctl.set_position_target([0.0, 0.0, 10.0], speed=5.0)
    s.run(1.0)
    s.wind = wind                                          # the wind sets in suddenly
    log = s.run(25.0)
    dev = np.linalg.norm(log["pos"] - [0.0, 0.0, 10.0], axis=1)
    assert dev.max() <= 1.5
    late = log["t"] > log["t"][0] + 10.0
    assert np.linalg.norm(log["pos"][late].mean(axis=0) - [0.0, 0.0, 10.0]) < 0.3   # integrator took it out
    assert log["w"].max() <= AF.rotor.max_speed_rad_s
    # the gusts are seeded and have the asked intensity
    a, b = Wind(gust_std_m_s=1.5, seed=1), Wind(gust_std_m_s=1.5, seed=1)
    ga = np.array([a.step(0.1) for _ in range(3000)])
    assert np.array_equal(ga, np.array([b.step(0.1) for _ in range(3000)]))
    assert ga[:, 0].std() == pytest.approx(1.5, rel=0.25)
    assert np.array_equal(Wind().step(DT), np.zeros(3))


def test_takeoff_and_land(scene):
    s = scene(start=(2.0, -3.0, 1.0), rotors=0.0)
    z_ground = s.place_on_ground()
    s.run(0.5)                                             # idle on the ground
    st = s.state()
    assert st.ground_contact and s.ctl.mode == "idle"
    z0 = st.position[2]
    assert z0 == pytest.approx(z_ground, abs=0.01)
    s.ctl.takeoff(z0 + 5.0)
    log = s.run(8.0, until=lambda sc: sc.ctl.mode == "position")
    assert s.ctl.mode == "position"
    s.run(2.0)
    st = s.state()
    assert st.position[2] == pytest.approx(z0 + 5.0, abs=0.2)
    assert np.hypot(*(st.position[:2] - [2.0, -3.0])) < 0.2
    assert log["pos"][:, 2].max() < z0 + 5.0 + 0.5
    s.ctl.land()
    log = s.run(15.0, until=lambda sc: sc.ctl.mode == "idle")
    assert s.ctl.landed and s.ctl.mode == "idle"
    assert -log["vel"][:, 2].min() <= 1.1 * s.ctl.gains.land_speed_m_s   # gentle
    s.run(0.5)
    st = s.state()
    assert st.ground_contact
    assert st.position[2] == pytest.approx(z0, abs=0.02)
    assert np.hypot(*(st.position[:2] - [2.0, -3.0])) < 0.3
    assert np.all(s.rotors.w == 0.0)
    assert np.linalg.norm(st.attitude[:2]) < 0.02          # upright


def test_velocity_command_and_yaw_limits(scene):
    s = scene(start=(0.0, 0.0, 20.0))
    s.ctl.set_velocity_target([3.0, 0.0, 0.0], yaw_rate=0.5)
    yaw0 = yaw_of(s.state().attitude)
    log = s.run(4.0)
    assert log["vel"][-HZ:, 0].mean() == pytest.approx(3.0, rel=0.05)
    assert np.abs(log["vel"][-HZ:, 1:]).max() < 0.2
    turned = (yaw_of(log["quat"][-1]) - yaw0) % (2 * math.pi)
    assert turned == pytest.approx(0.5 * 4.0, abs=0.15)
    # a heading change is rate limited to the spec's 150 deg/s
    here = s.state().position
    s.ctl.set_position_target(here, speed=5.0, yaw=yaw_of(s.state().attitude) + math.pi * 0.9)
    log = s.run(3.0)
    yaw = np.unwrap([yaw_of(q) for q in log["quat"]])
    assert np.abs(np.diff(yaw)).max() / DT <= math.radians(AF.controller.max_yaw_rate_deg_s) * 1.1
    assert abs(yaw[-1] - yaw[0]) == pytest.approx(math.pi * 0.9, abs=0.05)
    # magnitudes beyond the airframe's limits saturate
    s.ctl.set_velocity_target([100.0, 0.0, 100.0])
    log = s.run(3.0)
    assert np.hypot(log["vel"][:, 0], log["vel"][:, 1]).max() <= AF.aero.max_speed_m_s * 1.05
    assert log["vel"][:, 2].max() <= AF.aero.max_ascent_m_s * 1.05
    assert log["w"].max() <= AF.rotor.max_speed_rad_s


def test_bad_commands_raise():
    ctl = FlightController(AF)
    bad = [
        lambda: ctl.set_position_target([np.nan, 0.0, 10.0], 5.0),
        lambda: ctl.set_position_target([0.0, 0.0, np.inf], 5.0),
        lambda: ctl.set_position_target([0.0, 0.0], 5.0),
        lambda: ctl.set_position_target([0.0, 0.0, 10.0], -1.0),
        lambda: ctl.set_position_target([0.0, 0.0, 10.0], 0.0),
        lambda: ctl.set_position_target([0.0, 0.0, 10.0], np.nan),
        lambda: ctl.set_position_target([0.0, 0.0, 10.0], 5.0, yaw=np.nan),
        lambda: ctl.set_position_target("here", 5.0),
        lambda: ctl.set_velocity_target([1.0, np.nan, 0.0]),
        lambda: ctl.set_velocity_target([1.0, 0.0, 0.0], yaw_rate=np.inf),
        lambda: ctl.takeoff(np.nan),
        lambda: ctl.takeoff(5.0, speed=-2.0),
        lambda: Wind(mean=(np.nan, 0, 0)),
        lambda: Wind(gust_std_m_s=-1.0),
        lambda: Wind(gust_time_constant_s=0.0),
    ]
    for i, f in enumerate(bad):
        with pytest.raises(ValueError):
            f()
            pytest.fail(f"case {i} did not raise")
    assert ctl.mode == "idle"                               # nothing half-applied
    st = FlightState(np.zeros(3), np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(3))
    with pytest.raises(ValueError):
        ctl.update(st, 0.0)
    with pytest.raises(ValueError):
        ctl.update(st, np.nan)
    with pytest.raises(ValueError):
        ctl.update(FlightState(np.array([0, 0, np.nan]), np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(3)), DT)
    with pytest.raises(ValueError):
        ctl.update(FlightState(np.zeros(3), np.zeros(3), np.zeros(4), np.zeros(3)), DT)
    assert np.array_equal(ctl.update(st, DT), np.zeros(4))  # idle: rotors stopped
