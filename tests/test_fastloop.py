"""The compiled free-flight loop (scmp_sim.sim.fastloop) against PyBullet's own integration, and
the clearance map that decides where it may skip PyBullet's contact queries."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point

from scmp_sim.sim.clearance import clearance_map
from scmp_sim.sim.vehicle import CLEARANCE_MARGIN_M, SimVehicle, sim_vehicle_for
from scmp_sim.vehicle import VehicleError
from scmp_sim.world.scenario import load_scenario


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return load_scenario("synthetic-50"), tmp_path_factory.mktemp("meshes")


def _fly_leg(sc, cache, integrator: str, wind=None):
    """Take off, fly a 60 m diagonal leg 40 m up, sampling the state at 20 Hz; land."""
    v = sim_vehicle_for(sc, cache_dir=cache, integrator=integrator, wind=wind)
    try:
        samples = []
        v.arm()
        assert v.takeoff(40.0)
        v.add_listener(lambda s: samples.append(np.concatenate([[s.t], s.position, s.velocity])), 20)
        start = v.state().position
        assert v.goto(start + np.array([45.0, 40.0, 0.0]), speed_m_s=6.0, timeout_s=40.0)
        assert v.land()
        return np.array(samples), v.kernel_steps, [e.kind for e in v.events()]
    finally:
        v.close()


def test_compiled_and_bullet_integrators_fly_the_same_leg(synthetic):
    sc, cache = synthetic
    a, ka, ea = _fly_leg(sc, cache, "compiled")
    b, kb, eb = _fly_leg(sc, cache, "bullet")
    assert ka > 2000 and kb == 0          # the compiled loop really flew the leg
    assert ea == eb == ["takeoff", "landed"]
    n = min(len(a), len(b))
    assert abs(len(a) - len(b)) <= 2      # same flight time to within 0.1 s
    assert np.allclose(a[:n, 0], b[:n, 0], atol=1e-6)    # samples at the same simulated times
    err = np.abs(a[:n, 1:4] - b[:n, 1:4]).max()
    assert err < 0.05, f"position differs by {err:.3f} m"
    assert np.abs(a[:n, 4:] - b[:n, 4:]).max() < 0.05


def test_compiled_integrator_in_gusty_wind_stays_on_the_leg(synthetic):
    from scmp_sim.sim.dynamics import Wind

    sc, cache = synthetic
    a, k, ev = _fly_leg(sc, cache, "compiled", wind=Wind(mean=(3.0, -2.0, 0.0), gust_std_m_s=1.5, seed=4))
    assert k > 2000 and ev == ["takeoff", "landed"]
    d = a[-1, 1:3] - a[0, 1:3]
    assert np.linalg.norm(d) > 50


def test_clearance_map_never_underestimates_a_roof(synthetic):
    sc, _ = synthetic
    m = clearance_map(sc.city, margin_m=CLEARANCE_MARGIN_M)
    rng = np.random.default_rng(0)
    checked = 0
    for b in sc.city.modelled():
        top = b.base + b.height
        ring = b.footprint.buffer(CLEARANCE_MARGIN_M - 0.05)       # every point this close must see it
        for t in rng.uniform(0, 1, 5):
            pt = ring.exterior.interpolate(t, normalized=True)
            assert m.at(pt.x, pt.y) >= top - 1e-4, (b.source_id, pt)
            checked += 1
        c = b.footprint.representative_point()
        assert m.at(c.x, c.y) >= top - 1e-4
    assert checked > 100
    # and far from every building there is nothing
    far = Point(*np.array(sc.city.modelled()[0].footprint.bounds[:2]) - 500)
    assert m.at(far.x, far.y) == -np.inf


def test_crash_into_a_building_under_the_compiled_loop(synthetic):
    sc, cache = synthetic
    m = clearance_map(sc.city, margin_m=CLEARANCE_MARGIN_M)

    def approach(b):
        """A point east of b at half its height with nothing within 3 m of the line from it to b."""
        c, z, east = b.footprint.representative_point(), b.base + 0.5 * b.height, b.footprint.bounds[2]
        for x in np.arange(east + 8.0, east + 40.0, 1.0):
            if all(m.at(xx, c.y) < z - 3.0 for xx in np.arange(east + 4.5, x + 3.0, 0.5)):
                return c, z, x
        return None

    b, (c, z, x0) = next((b, a) for b in sorted(sc.city.modelled(), key=lambda b: -b.height)
                         if b.height > 8.0 and (a := approach(b)) is not None)
    v = sim_vehicle_for(sc, cache_dir=cache)   # compiled is the default
    try:
        v.arm()
        assert v.takeoff(b.base + b.height + 15.0)
        assert v.goto((x0, c.y, b.base + b.height + 15.0), speed_m_s=12.0, timeout_s=120.0)
        assert v.goto((x0, c.y, z), timeout_s=60.0)
        free = v.kernel_steps
        assert not v.goto((c.x, c.y, z), speed_m_s=8.0, timeout_s=40.0)
        assert v.crashed
        assert free > 2000 and v.kernel_checked_steps > 0
        crash = [e for e in v.events() if e.kind == "crash"]
        assert len(crash) == 1 and "hit building" in crash[0].detail
        assert b.source_id in crash[0].detail, crash[0].detail
        # found at the wall: the centre is within the airframe's radius + one batch's travel of it
        d = b.footprint.distance(Point(crash[0].position[0], crash[0].position[1]))
        assert d < 0.49 + 8.0 * 4 / 240 + 0.1, d
        with pytest.raises(VehicleError, match="crashed"):
            v.goto((0.0, 0.0, 30.0))
    finally:
        v.close()


def test_bad_integrator_is_one_line(synthetic):
    sc, cache = synthetic
    with pytest.raises(VehicleError, match="integrator"):
        sim_vehicle_for(sc, cache_dir=cache, integrator="rk4")
    assert SimVehicle.__init__.__defaults__ is not None
