"""assets/m100/m100.urdf: structure, mass properties, rotor geometry, gimbal limits, standing on its
gear, and that build_m100.py regenerates it byte for byte."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

p = pytest.importorskip("pybullet")

from scmp_sim.sim.airframe import load_airframe

M100 = Path(__file__).resolve().parents[1] / "assets" / "m100"
URDF = M100 / "m100.urdf"
AF = load_airframe()

LINKS = ["rotor_0", "rotor_1", "rotor_2", "rotor_3", "gimbal_yaw", "gimbal_pitch", "camera_link"]
JOINTS = {"rotor_0_joint": p.JOINT_FIXED, "rotor_1_joint": p.JOINT_FIXED, "rotor_2_joint": p.JOINT_FIXED,
          "rotor_3_joint": p.JOINT_FIXED, "gimbal_yaw_joint": p.JOINT_REVOLUTE,
          "gimbal_pitch_joint": p.JOINT_REVOLUTE, "camera_joint": p.JOINT_FIXED}


@pytest.fixture
def sim():
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(URDF), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        joints = {}
        for j in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, j, physicsClientId=cid)
            joints[info[1].decode()] = (j, info)
        yield cid, body, joints
    finally:
        p.disconnect(cid)


def _link(joints, name):
    for j, info in joints.values():
        if info[12].decode() == name:
            return j
    raise KeyError(name)


def test_links_and_joints(sim):
    cid, body, joints = sim
    assert p.getBodyInfo(body, physicsClientId=cid)[0].decode() == "base_link"
    assert sorted(info[12].decode() for _, info in joints.values()) == sorted(LINKS)
    assert {n: info[2] for n, (_, info) in joints.items()} == JOINTS
    parent = {n: info[16] for n, (_, info) in joints.items()}
    assert parent["gimbal_pitch_joint"] == _link(joints, "gimbal_yaw")
    assert parent["camera_joint"] == _link(joints, "gimbal_pitch")


def test_mass_and_inertia(sim):
    cid, body, _ = sim
    n = p.getNumJoints(body, physicsClientId=cid)
    total = sum(p.getDynamicsInfo(body, i, physicsClientId=cid)[0] for i in range(-1, n))
    assert total == pytest.approx(AF.body.mass_kg, rel=0.01)
    base = p.getDynamicsInfo(body, -1, physicsClientId=cid)
    assert base[0] == pytest.approx(AF.body.mass_kg)
    assert base[2] == pytest.approx((AF.body.ixx_kg_m2, AF.body.iyy_kg_m2, AF.body.izz_kg_m2), rel=1e-6)
    assert base[3] == pytest.approx((0, 0, 0), abs=1e-9)     # centre of mass at the base origin


def test_rotor_positions(sim):
    cid, body, joints = sim
    a, h = AF.body.arm_length_m, AF.body.rotor_height_m
    signs = {0: (+1, -1), 1: (-1, +1), 2: (+1, +1), 3: (-1, -1)}   # FR, RL, FL, RR in FLU
    for i, (sx, sy) in signs.items():
        pos = np.array(p.getLinkState(body, _link(joints, f"rotor_{i}"), computeForwardKinematics=True,
                                      physicsClientId=cid)[4])
        assert math.hypot(pos[0], pos[1]) == pytest.approx(a, abs=1e-6)
        assert np.sign(pos[:2]).tolist() == [sx, sy]
        assert abs(pos[0]) == pytest.approx(abs(pos[1]), abs=1e-6)   # 45 deg diagonals
        assert pos[2] == pytest.approx(h, abs=1e-6)


def test_gimbal_limits_and_sign(sim):
    cid, body, joints = sim
    g = AF.gimbal
    _, yaw = joints["gimbal_yaw_joint"]
    _, pitch = joints["gimbal_pitch_joint"]
    assert (yaw[8], yaw[9]) == pytest.approx((math.radians(g.yaw_min_deg), math.radians(g.yaw_max_deg)), abs=1e-7)
    assert (pitch[8], pitch[9]) == pytest.approx((math.radians(g.pitch_min_deg), math.radians(g.pitch_max_deg)),
                                                abs=1e-7)
    assert yaw[11] == pytest.approx(math.radians(g.max_rate_deg_s), abs=1e-6)
    assert pitch[11] == pytest.approx(math.radians(g.max_rate_deg_s), abs=1e-6)
    cam = _link(joints, "camera_link")

    def optical_axis(yaw_angle, pitch_angle):
        p.resetJointState(body, yaw[0], yaw_angle, physicsClientId=cid)
        p.resetJointState(body, pitch[0], pitch_angle, physicsClientId=cid)
        q = p.getLinkState(body, cam, computeForwardKinematics=True, physicsClientId=cid)[5]
        return np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)[:, 0]

    assert optical_axis(0, 0) == pytest.approx((1, 0, 0), abs=1e-6)             # forward at 0, 0
    assert optical_axis(0, -math.pi / 2) == pytest.approx((0, 0, -1), abs=1e-6)  # -90 deg: straight down
    assert optical_axis(0, 0.3)[2] > 0                                           # positive pitch looks up
    assert optical_axis(0.3, 0)[1] > 0                                           # positive yaw pans left
    pos = p.getLinkState(body, yaw[0], computeForwardKinematics=True, physicsClientId=cid)[4]
    assert pos == pytest.approx(g.mount_offset_m, abs=1e-6)


def test_stands_on_its_gear(sim):
    cid, body, _ = sim
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    p.setTimeStep(1.0 / 240, physicsClientId=cid)
    p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
    p.resetBasePositionAndOrientation(body, (0, 0, 1.0), (0, 0, 0, 1), physicsClientId=cid)
    for _ in range(2 * 240):
        p.stepSimulation(physicsClientId=cid)
    pos, q = p.getBasePositionAndOrientation(body, physicsClientId=cid)
    up = np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)[:, 2]
    assert up[2] > math.cos(math.radians(2))                                     # upright
    assert pos[2] == pytest.approx(AF.body.landing_gear_height_m, abs=0.02)
    assert math.hypot(pos[0], pos[1]) < 0.02                                      # did not slide or tip
    v, w = p.getBaseVelocity(body, physicsClientId=cid)
    assert np.linalg.norm(v) < 0.01 and np.linalg.norm(w) < 0.05                  # at rest
    # only the skids touch the ground
    for c in p.getContactPoints(bodyA=body, physicsClientId=cid):
        assert c[5][2] < 0.005


def test_build_is_deterministic(tmp_path):
    subprocess.run([sys.executable, str(M100 / "build_m100.py"), "--out", str(tmp_path)], check=True,
                   capture_output=True, timeout=60)
    assert (tmp_path / "m100.urdf").read_bytes() == URDF.read_bytes()
    built = sorted(f.name for f in (tmp_path / "meshes").iterdir())
    assert built == sorted(f.name for f in (M100 / "meshes").glob("*.obj"))
    for name in built:
        assert (tmp_path / "meshes" / name).read_bytes() == (M100 / "meshes" / name).read_bytes(), name
    assert sum((M100 / "meshes" / n).stat().st_size for n in built) < 200_000


def test_flight_urdf_is_one_rigid_body_with_the_same_mass_and_inertia():
    import pybullet as pb

    c = pb.connect(pb.DIRECT)
    try:
        b = pb.loadURDF(str(M100 / "m100_flight.urdf"), flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_MERGE_FIXED_LINKS,
                        physicsClientId=c)
        assert pb.getNumJoints(b, physicsClientId=c) == 0
        info = pb.getDynamicsInfo(b, -1, physicsClientId=c)
        af = load_airframe()
        assert abs(info[0] / af.body.mass_kg - 1) < 0.01
        assert info[2] == pytest.approx((af.body.ixx_kg_m2, af.body.iyy_kg_m2, af.body.izz_kg_m2), rel=0.02)
    finally:
        pb.disconnect(c)
