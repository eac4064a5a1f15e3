"""SimVehicle: the Vehicle protocol flown in a real PyBullet scene over real world meshes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.online import Knowledge, reference_plan
from scmp_sim.sim.airframe import GRAVITY
from scmp_sim.sim.vehicle import SimVehicle, sim_vehicle_for
from scmp_sim.vehicle import CameraFrame, Vehicle, VehicleError
from scmp_sim.world.scenario import load_scenario


@pytest.fixture(scope="module")
def random10(tmp_path_factory):
    return load_scenario("random-10"), tmp_path_factory.mktemp("meshes")


@pytest.fixture
def vehicle(random10):
    sc, cache = random10
    v = sim_vehicle_for(sc, cache_dir=cache)
    yield v
    v.close()


def obstacle_distance(sc, positions: np.ndarray) -> np.ndarray:
    """Distance (m) from each ENU point to the nearest obstacle voxel box of a grid world."""
    cs = sc.grid.spec.cell_size
    boxes = np.argwhere(sc.mission.world.obstacles).astype(float) * cs  # lower corners
    lo, hi = boxes[None, :, :], boxes[None, :, :] + cs
    p = positions[:, None, :]
    d = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.sqrt((d ** 2).sum(axis=2)).min(axis=1)


def test_is_a_vehicle_and_hovers(vehicle):
    assert isinstance(vehicle, Vehicle)
    a = vehicle.airframe
    with pytest.raises(VehicleError, match="not armed"):
        vehicle.takeoff(5.0)
    vehicle.arm()
    assert vehicle.takeoff(8.0)
    vehicle.step(int(3 / vehicle.dt))
    p0 = vehicle.state().position.copy()
    target_z = vehicle._ground_z + 8.0
    zs, xy, w = [], [], []
    for _ in range(int(10 / vehicle.dt)):
        vehicle.step()
        s = vehicle.state()
        zs.append(s.position[2])
        xy.append(np.linalg.norm(s.position[:2] - p0[:2]))
        w.append(s.rotor_speeds.mean())
    assert max(abs(z - target_z) for z in zs) < 0.2
    assert max(xy) < 0.3
    import pybullet as pb
    m_urdf = sum(pb.getDynamicsInfo(vehicle.body, j, physicsClientId=vehicle.client)[0]
                 for j in range(-1, pb.getNumJoints(vehicle.body, physicsClientId=vehicle.client)))
    assert abs(m_urdf / a.body.mass_kg - 1) < 0.01  # params mass plus the frame links' grams
    theory = math.sqrt(m_urdf * GRAVITY / (4 * a.rotor.thrust_coefficient))
    assert abs(np.mean(w) / theory - 1) < 0.02
    assert not vehicle.state().crashed and vehicle.state().airborne
    assert vehicle.land()  # the start column is free down to the ground
    s = vehicle.state()
    assert s.rotor_speeds.max() == 0.0 and not s.crashed and not s.airborne and not s.armed
    assert vehicle.events()[-1].kind == "landed"


def test_planner_path_through_cell_centres_touches_no_building(random10):
    sc, cache = random10
    ref = reference_plan(sc.mission, Knowledge(sc.mission.world, sc.mission.camera, sc.prior))
    v = sim_vehicle_for(sc, cache_dir=cache)
    try:
        v.arm()
        assert v.takeoff(sc.grid.cell_centre_local(ref.path[0])[2])
        track = []
        for cell in ref.path[1:]:
            centre = sc.grid.cell_centre_local(cell)
            end = v.t + 30.0
            v.controller.set_position_target(centre, sc.cruise_speed)
            while v.t < end and np.linalg.norm(v.state().position - centre) > 0.5:
                v.step(6)
                track.append(v.state().position.copy())
            assert np.linalg.norm(v.state().position - centre) <= 0.5, f"did not reach cell {tuple(cell)}"
        assert not v.crashed, v.events()
        assert [e.kind for e in v.events()] == ["takeoff"]
        track = np.array(track)
        clearance = obstacle_distance(sc, track)
        # cell centres are 5 m from voxel faces; the airframe is 0.33 m in radius
        assert clearance.min() > 1.0, clearance.min()
    finally:
        v.close()


def test_flying_into_a_building_is_a_crash_event(random10):
    sc, cache = random10
    w = sc.mission.world
    v = sim_vehicle_for(sc, cache_dir=cache)
    try:
        v.arm()
        v.takeoff(sc.grid.cell_centre_local(w.start)[2])
        # the nearest obstacle voxel at the start's layer, flown at straight through its centre
        obs = np.argwhere(w.obstacles[:, :, w.start[2]])
        k = obs[np.argmin(np.abs(obs - np.array(w.start[:2])).sum(axis=1))]
        target = sc.grid.cell_centre_local((int(k[0]), int(k[1]), w.start[2]))
        assert not v.goto(target, speed_m_s=4.0, timeout_s=60.0)
        assert v.crashed and v.state().crashed
        crash = [e for e in v.events() if e.kind == "crash"]
        assert len(crash) == 1 and "hit building" in crash[0].detail
        assert f"cell/{int(k[0])},{int(k[1])},{w.start[2]}" in crash[0].detail, crash[0].detail
        with pytest.raises(VehicleError, match="crashed"):
            v.goto(target)
    finally:
        v.close()


def test_gimbal_modes_limits_and_rate(vehicle):
    g = vehicle.airframe.gimbal
    vehicle.set_camera_mode("nominal")
    vehicle.step(int(1.0 / vehicle.dt))
    assert math.degrees(vehicle.state().gimbal_pitch) == pytest.approx(-90.0)
    t0 = vehicle.t
    vehicle.set_camera_mode("privacy")
    pitches = []
    while abs(math.degrees(vehicle.state().gimbal_pitch) - 30.0) > 1e-6 and vehicle.t - t0 < 3:
        vehicle.step()
        pitches.append(math.degrees(vehicle.state().gimbal_pitch))
    took = vehicle.t - t0
    assert took == pytest.approx(120.0 / g.max_rate_deg_s, abs=2 * vehicle.dt)  # -90 -> +30 at 120 deg/s
    assert np.max(np.abs(np.diff(pitches))) <= g.max_rate_deg_s * vehicle.dt + 1e-9
    assert not vehicle.set_gimbal(-120.0, 400.0)
    assert math.degrees(vehicle.state().gimbal_pitch) == pytest.approx(g.pitch_min_deg)
    assert math.degrees(vehicle.state().gimbal_yaw) == pytest.approx(g.yaw_max_deg)
    assert vehicle.events()[-1].kind == "limit"
    with pytest.raises(VehicleError, match="unknown camera mode"):
        vehicle.set_camera_mode("thermal")


def test_capture_sees_buildings_from_the_air(tmp_path):
    sc = load_scenario("synthetic-50")
    v = sim_vehicle_for(sc, cache_dir=tmp_path, resolution=(160, 160))
    try:
        v.arm()
        v.takeoff(40.0)
        assert v.goto((250.0, 250.0, 40.0), speed_m_s=10.0, timeout_s=90.0)
        v.set_gimbal(-90.0)
        f = v.capture()
        assert isinstance(f, CameraFrame) and f.rgb.shape == (160, 160, 3) and f.renderer in ("tiny", "egl")
        ids = {i for i in np.unique(f.segmentation).tolist() if i >= 0}     # buildings (not sky, ground, UAV, clutter)
        assert len(ids) >= 3
        pos, rot = v.camera_pose()
        np.testing.assert_allclose(f.position, pos, atol=1e-6)
        assert rot[:, 2] @ np.array([0, 0, -1.0]) > 0.99  # optical axis straight down
        # a labelled pixel lies on that building
        vv, uu = np.argwhere(f.segmentation == min(ids))[0]
        pt = f.unproject(int(uu), int(vv))
        b = sc.city.buildings[min(ids)]
        import shapely
        assert b.footprint.distance(shapely.Point(pt[0], pt[1])) < 1.0
    finally:
        v.close()


def test_bad_commands(vehicle):
    with pytest.raises(VehicleError, match="control_hz must divide"):
        SimVehicle(vehicle.scene.city, vehicle.scene.mesh_set, control_hz=7)
    vehicle.arm()
    with pytest.raises(VehicleError, match="must be finite"):
        vehicle.goto((float("nan"), 0.0, 5.0))
    with pytest.raises(VehicleError, match="outside the grid"):
        vehicle.goto_cell((99, 0, 0))
    with pytest.raises(VehicleError, match="take-off altitude"):
        vehicle.takeoff(-1.0)


def test_flying_into_the_ground_is_a_crash_but_landing_is_not(vehicle):
    vehicle.arm()
    assert vehicle.takeoff(10.0)
    vehicle.set_velocity((0.0, 0.0, -4.0), duration_s=6.0)  # the spec's max descent rate, into the ground
    assert vehicle.crashed
    crash = [e for e in vehicle.events() if e.kind == "crash"]
    assert len(crash) == 1 and "hit the ground" in crash[0].detail and "velocity mode" in crash[0].detail
    assert [e.kind for e in vehicle.events()].count("landed") == 0
