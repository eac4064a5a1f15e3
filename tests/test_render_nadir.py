"""An exactly nadir camera renders (TinyRenderer once never returned from one).

Found flying portland-gateway-100 under the camera model: with the stabilised gimbal the camera
looks exactly down, and PyBullet's TinyRenderer hung in its rasteriser on this pose (step 202 of
an SC flight). The renderer now nudges an exactly vertical axis by 1e-4 rad (sim/camera.py
``_off_vertical``); the frame still reports the pose asked for.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from scmp_sim.sim.camera import NADIR_NUDGE_RAD, _off_vertical
from shared_worlds import REPO, data_dir

POSE = {"pos": [324.7203677867706, 405.6937636482004, 4.900032351048809],
        "rot": [[-0.00019553833576253218, -0.9999999808823794, 6.123233878675102e-17],
                [-0.9999999808823794, 0.00019553833576253218, -1.1973269850109274e-20],
                [0.0, -6.123233995736766e-17, -1.0]]}


def test_only_an_exactly_vertical_axis_is_nudged():
    r = np.array(POSE["rot"])
    n = _off_vertical(r)
    assert not np.array_equal(n, r) and abs(n[2, 2]) < 1.0
    assert np.degrees(np.arccos(-n[2, 2])) == pytest.approx(np.degrees(NADIR_NUDGE_RAD), rel=1e-6)
    tilted = n.copy()                                   # any rotation with |r22| < 1 is left alone
    assert np.array_equal(_off_vertical(tilted), tilted)


def test_the_pose_that_hung_renders():
    if not all((data_dir() / "portland" / f"1n2e34{s}.osm").is_file() for s in "abcd"):
        pytest.skip(f"Portland OSM files not under {data_dir()} (set SCMP_DATA_DIR)")
    code = textwrap.dedent(f"""
        import numpy as np, pybullet as p
        from scmp_sim.world.scenario import load_scenario
        from scmp_sim.sim.airframe import load_airframe
        from scmp_sim.sim.camera import Renderer, camera_intrinsics
        from scmp_sim.sim.scene import CityScene
        from scmp_sim.world.mesh import build_meshes
        sc = load_scenario("portland-gateway-100", {str(data_dir())!r})
        c = p.connect(p.DIRECT)
        scene = CityScene(sc.city, build_meshes(sc.city, None), c)
        k = camera_intrinsics(load_airframe(), (416, 416), hfov_deg=76.7)
        f = Renderer("tiny").capture(scene, np.array({POSE['pos']!r}), np.array({POSE['rot']!r}), k)
        assert np.allclose(f.rotation, np.array({POSE['rot']!r}))
        print("rendered", int(np.isfinite(f.depth).sum()))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0 and "rendered" in r.stdout, r.stderr[-2000:]
