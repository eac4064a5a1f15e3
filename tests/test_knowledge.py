"""Knowledge: planning costs patched in place on detection equal a rebuild from the fields."""

import numpy as np
import pytest

from planner.generate import random_world
from planner.model import CameraConfig, CameraMode
from planner.online import Knowledge

CAMERAS = [CameraConfig(),
           CameraConfig((CameraMode("a", 0.5), CameraMode("b", 0.3), CameraMode("c", 0.9), CameraMode("d", 1.0)), 0)]


@pytest.mark.parametrize("camera", CAMERAS, ids=["default", "four-modes"])
def test_patched_costs_equal_rebuilt(camera):
    rng = np.random.default_rng(3)
    world = random_world(rng, (30, 30, 8), 0.2, 0.1).world
    k = Knowledge(world, camera, np.zeros(world.n_regions, bool))
    k.cost_nominal(), k.cost_best()  # build the caches, so detections patch them
    for chunk in np.array_split(rng.permutation(world.n_regions), 40):
        k.detect(chunk)
        fresh = Knowledge(world, camera)
        fresh.risk = k.risk  # same fields, caches built from scratch
        np.testing.assert_array_equal(k.cost_nominal(), fresh.cost_nominal())
        (c1, m1), (c2, m2) = k.cost_best(), fresh.cost_best()
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_array_equal(m1, m2)
        assert np.all(np.isinf(c1[world.obstacles]))
    assert k.known.all()


def test_detect_reports_only_new_regions():
    world = random_world(np.random.default_rng(1), (8, 8, 4), 0.1, 0.1).world
    k = Knowledge(world, CameraConfig())
    assert list(k.detect(np.array([0, 1, 1]))) == [0, 1]
    assert list(k.detect(np.array([1, 2]))) == [2]
    assert len(k.detect(np.array([0, 1, 2]))) == 0
