"""The seeded synthetic city (scmp_sim.world.synthetic): deterministic, Portland-like shares and
sizes, no overlapping buildings, commercial along the arterials, ignored sheds recorded."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.strtree import STRtree

from scmp_sim.world.city import HEIGHT_RULES, BuildingClass
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.synthetic import (
    SHED_REASON,
    SyntheticParams,
    synthetic_city,
    synthetic_layout,
)

C = BuildingClass
SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def cities():
    return {s: synthetic_city(s) for s in SEEDS}


def wkbs(city):
    return [shapely.to_wkb(b.footprint) for b in city.buildings]


def test_deterministic_per_seed(cities):
    again = synthetic_city(0)
    a = cities[0]
    assert wkbs(again) == wkbs(a)
    assert [(b.height, b.cls, b.source_id, b.tags) for b in again.buildings] == \
           [(b.height, b.cls, b.source_id, b.tags) for b in a.buildings]
    assert wkbs(cities[1]) != wkbs(a)
    assert a.name == "synthetic-0" and a.synthetic and cities[1].name == "synthetic-1"
    assert a.frame == GeoFrame(45.5263, -122.5480)
    assert synthetic_city(0, (300, 300), frame=GeoFrame(10.0, 20.0)).frame == GeoFrame(10.0, 20.0)


def test_class_shares_like_portland(cities):
    for city in cities.values():
        n = len(city.buildings)
        assert 600 < n < 1400
        share = {k: v / n for k, v in city.counts().items()}
        assert 0.50 <= share["sparse"] <= 0.75, share
        assert 0.08 <= share["ignored"] <= 0.25, share
        assert 0.02 <= share["dense"] <= 0.10, share
        assert 0.08 <= share["obstacle"] <= 0.25, share
        assert 0.005 <= share["medium"] <= 0.08, share


def test_sizes_and_heights(cities):
    for city in cities.values():
        houses = city.of_class(C.SPARSE)
        h = np.array([b.height for b in houses])
        a = np.array([b.area for b in houses])
        assert abs(np.median(h) - 4.6) < 0.3
        assert 100 <= np.median(a) <= 150 and np.mean((a >= 99) & (a <= 151)) > 0.95
        assert h.min() >= 3.0 and h.max() <= 8.0
        dup = city.of_class(C.MEDIUM)
        assert all(149 <= b.area <= 251 and 6 <= b.height <= 8 for b in dup)
        apt = city.of_class(C.DENSE)
        assert max(b.height for b in apt) <= 18.0 and min(b.height for b in apt) >= 6.0
        assert all(399 <= b.area <= 1501 for b in apt)
        obs = city.of_class(C.OBSTACLE)
        assert all(4 <= b.height <= 12 for b in obs) and np.median([b.area for b in obs]) > 2 * np.median(a)
        assert {b.height_rule for b in city.buildings} == {"generated"} and "generated" in HEIGHT_RULES
    holes = sum(len(b.footprint.interiors) for c in cities.values() for b in c.of_class(C.DENSE))
    assert holes >= 1  # big apartment blocks with courtyards
    assert all(len(b.footprint.interiors) == 0 for c in cities.values() for b in c.buildings if b.cls is not C.DENSE)


def test_footprints_valid_rectangles_or_l_shapes_inside_the_size():
    city = synthetic_city(7, (800, 600))
    for b in city.buildings:
        fp = b.footprint
        assert fp.geom_type == "Polygon" and fp.is_valid and fp.exterior.is_ccw
        assert len(fp.exterior.coords) - 1 in (4, 6)
        x0, y0, x1, y1 = fp.bounds
        assert 0 <= x0 and 0 <= y0 and x1 <= 800 and y1 <= 600


def test_no_overlaps(cities):
    for city in cities.values():
        geoms = np.array([b.footprint for b in city.buildings], dtype=object)
        pairs = STRtree(geoms).query(geoms, predicate="intersects")
        others = pairs[:, pairs[0] != pairs[1]]
        assert others.shape[1] == 0, [(city.buildings[i].source_id, city.buildings[j].source_id)
                                      for i, j in others.T[:5]]


def test_commercial_and_apartments_along_arterials(cities):
    for seed, city in cities.items():
        layout = synthetic_layout(seed)
        assert 1 <= len(layout.arterials) <= 4
        assert all(24 <= s.width <= 30 for s in layout.arterials)
        assert all(12 <= s.width <= 20 for s in layout.streets if not s.arterial)

        def near(cls, city=city, layout=layout):
            return np.mean([layout.distance_to_arterial(*b.centroid) < 80 for b in city.of_class(cls)])
        assert near(C.OBSTACLE) >= 0.45 and near(C.OBSTACLE) > 3 * near(C.SPARSE)
        assert near(C.DENSE) >= 0.6
        assert near(C.SPARSE) <= 0.3


def test_ignored_sheds_present_with_reason(cities):
    for city in cities.values():
        ign = city.of_class(C.IGNORED)
        assert len(ign) > 50
        assert all(b.area < 30 and b.ignored_reason == SHED_REASON == "footprint < 30 m2" for b in ign)
        assert {b.tags["building"] for b in ign} <= {"garage", "shed"}
        assert all(b.area >= 30 for b in city.modelled())
        assert all(b.ignored_reason == "" for b in city.modelled())


def test_bad_params_and_sizes():
    with pytest.raises(ValueError):
        SyntheticParams(block_size=(120.0, 80.0))
    with pytest.raises(ValueError):
        SyntheticParams(shed_area=(10.0, 40.0))
    with pytest.raises(ValueError):
        SyntheticParams(shed_rate=-0.1)
    with pytest.raises(ValueError):
        synthetic_city(0, (20, 500))
    with pytest.raises(TypeError):
        synthetic_city("x")  # type: ignore[arg-type]
    no_sheds = synthetic_city(0, (300, 300), SyntheticParams(shed_rate=0.0))
    assert not no_sheds.of_class(C.IGNORED) and no_sheds.of_class(C.SPARSE)
