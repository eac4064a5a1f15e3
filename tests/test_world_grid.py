"""Discretising cities into planner grids, cell <-> GPS, and world files (scmp_sim.world)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import shapely

from scmp_sim.world.city import Building, BuildingClass, City, WorldDataError
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.grid import CODE, GridSpec, discretise
from scmp_sim.world.scenario import scenario_from_dict

FRAME = GeoFrame(45.5263, -122.5479, 30.0)


def city(*buildings: Building) -> City:
    return City("test", FRAME, tuple(buildings))


def box(e0, n0, e1, n1, h, cls, sid, base=0.0):
    return Building(shapely.box(e0, n0, e1, n1), h, cls, sid, base)


def test_layers_follow_height_and_footprint_covers_cell_centres():
    c = city(box(0, 0, 12, 12, 4.6, BuildingClass.SPARSE, "house"),          # covers centres (5,5) only
             box(20, 0, 41, 9, 18.0, BuildingClass.DENSE, "apartments"),    # 2 layers, x 20..41 -> cells 2,3,4 (25,35; 45 no)
             box(0, 30, 30, 60, 30.0, BuildingClass.OBSTACLE, "tower", base=10.0))  # layers 1..3
    g = discretise(c, GridSpec((0.0, 0.0), 10.0, (6, 6, 5)))
    assert g.cell_class[0, 0, 0] == CODE[BuildingClass.SPARSE] and g.cell_class[0, 0, 1] == 0
    assert g.cell_class[1, 0, 0] == 0  # (15, 5) is outside the 12 m house
    assert [g.cell_class[i, 0, 0] for i in range(2, 6)] == [CODE[BuildingClass.DENSE]] * 2 + [0, 0]
    assert g.cell_class[2, 0, 1] == CODE[BuildingClass.DENSE] and g.cell_class[2, 0, 2] == 0
    assert g.cell_class[0, 3, 0] == 0 and all(g.cell_class[0, 3, k] == CODE[BuildingClass.OBSTACLE] for k in (1, 2, 3))
    assert g.cell_class[0, 3, 4] == 0
    assert c.buildings[g.cell_building[2, 0, 1]].source_id == "apartments"
    st = g.stats()
    assert st["cells_per_class"] == {"obstacle": 27, "dense": 4, "medium": 0, "sparse": 1}
    assert st["lambda_o"] == pytest.approx(27 / 180) and st["lambda_p"] == pytest.approx(5 / 180)


def test_hole_is_not_covered_and_residential_wins_overlap():
    ring = shapely.Polygon([(0, 0), (30, 0), (30, 30), (0, 30)], [[(10, 10), (20, 10), (20, 20), (10, 20)]])
    c = city(Building(ring, 9.0, BuildingClass.OBSTACLE, "courtyard"),
             box(0, 0, 10, 10, 5.0, BuildingClass.MEDIUM, "duplex"))
    g = discretise(c, GridSpec((0.0, 0.0), 10.0, (3, 3, 2)))
    assert g.cell_class[1, 1, 0] == 0  # the courtyard
    assert g.cell_class[0, 0, 0] == CODE[BuildingClass.MEDIUM]  # overlap: residential beats obstacle
    assert int(np.sum(g.cell_class[:, :, 0] == CODE[BuildingClass.OBSTACLE])) == 7


def test_grid_world_regions_are_residential_cells_and_obstacles():
    c = city(box(0, 0, 20, 10, 15.0, BuildingClass.SPARSE, "h"), box(40, 40, 50, 50, 5, BuildingClass.OBSTACLE, "o"))
    g = discretise(c, GridSpec((0.0, 0.0), 10.0, (6, 6, 3)))
    w = g.grid_world((5, 0, 0), (0, 5, 0))
    assert w.n_regions == 4 and set(map(tuple, w.region_centres)) == {(0, 0, 0), (1, 0, 0), (0, 0, 1), (1, 0, 1)}
    assert all(w.risk_classes[k].name == "sparse" for k in w.region_classes)
    assert int(w.obstacles.sum()) == 5 and w.obstacles[4, 4, 0]
    with pytest.raises(WorldDataError, match=r"start \(0, 0, 1\) is inside building h \(sparse, 15.0 m\)"):
        g.grid_world((0, 0, 1), (5, 5, 0))
    with pytest.raises(WorldDataError, match="goal .* outside the grid"):
        g.grid_world((5, 5, 0), (6, 0, 0))


def test_cell_gps_round_trip_lands_in_the_same_cell():
    g = discretise(city(), GridSpec.centred((120.0, -340.0), 10.0, (100, 100, 10)))
    rng = np.random.default_rng(0)
    cells = np.stack([rng.integers(0, 100, 500), rng.integers(0, 100, 500), rng.integers(0, 10, 500)], axis=1)
    gps = g.cell_to_gps(cells)
    assert np.all(np.abs(gps[:, 0] - 45.5263) < 0.02) and np.all(np.abs(gps[:, 1] + 122.5479) < 0.02)
    assert np.allclose(gps[:, 2], FRAME.alt + (cells[:, 2] + 0.5) * 10)
    back = g.gps_to_cell(gps[:, 0], gps[:, 1], gps[:, 2])
    np.testing.assert_array_equal(back, cells)
    # 10 m east of a cell centre is the next cell east
    lat, lon, alt = g.cell_to_gps((10, 10, 2))
    e, n = FRAME.to_local(lon, lat)
    lon2, lat2 = FRAME.to_lonlat(e + 10.0, n)
    assert tuple(g.gps_to_cell(lat2, lon2, alt)) == (11, 10, 2)


def test_geoframe_is_metric_near_origin():
    e, n = FRAME.to_local(-122.5479, 45.5263 + 0.001)  # 0.001 deg of latitude is about 111.1 m
    assert abs(float(e)) < 1e-6 and 110.9 < float(n) < 111.3
    with pytest.raises(ValueError):
        GeoFrame(95.0, 0.0)


BOXES = {"source": {"kind": "boxes", "boxes": [{"min": [20, 20], "max": [40, 40], "height": 8, "class": "dense"}]},
         "grid": {"cell_size": 10.0, "shape": [6, 6, 3], "origin": [0.0, 0.0], "start": [0, 0, 0], "goal": [5, 5, 0]},
         "mission": {"t_b": 12, "exploration_rate": 1.0}}


def test_boxes_world_builds_a_mission():
    sc = scenario_from_dict(BOXES, "b", "<test>", None)
    w = sc.mission.world
    assert w.n_regions == 4 and sc.prior.all() and sc.mission.budget.t_b == 12
    assert sc.grid.stats()["cells_per_class"]["dense"] == 4


@pytest.mark.parametrize("patch, needle", [
    ({"source": {"kind": "lidar"}}, "source.kind 'lidar' is not one of"),
    ({"source": {"kind": "osm", "files": ["portland/1n2e34a.osm"]}}, "pass --data-dir DIR or set SCMP_DATA_DIR"),
    ({"source": {"kind": "osm"}}, "source.files must be a non-empty list"),
    ({"grid": {**BOXES["grid"], "start": [2, 2, 0]}}, "start (2, 2, 0) is inside building box/0"),
    ({"grid": {**BOXES["grid"], "cell_size": -1}}, "cell_size must be > 0"),
    ({"grid": {**BOXES["grid"], "shape": [6, 6]}}, "grid.shape must be three positive integers"),
    ({"mission": {"view_radius": -2}}, "view_radius must be >= 0"),
    ({"mission": {"cruise_speed": 0}}, "cruise_speed must be > 0"),
    ({"mission": {"t_b": "soon"}}, "mission.t_b must be a finite number"),
    ({"source": {"kind": "boxes", "boxes": [{"min": [5, 5], "max": [1, 1], "height": 3}]}}, "max must exceed min"),
    ({"source": {"kind": "boxes", "boxes": [{"min": [5, 5], "max": [9, 9], "height": 3, "class": "villa"}]}},
     "class 'villa' is not one of"),
    ({"frame": {"lat": 123.0, "lon": 0.0}}, "origin lat/lon out of range"),
])
def test_bad_world_tables(patch, needle):
    doc = {**BOXES, **patch}
    with pytest.raises((WorldDataError, ValueError)) as e:
        scenario_from_dict(doc, "b", "<test>", None)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_missing_data_file_is_named(tmp_path):
    doc = {**BOXES, "source": {"kind": "osm", "files": ["portland/nope.osm"]}}
    with pytest.raises(WorldDataError, match=r"data file portland/nope.osm not found under"):
        scenario_from_dict(doc, "b", "<test>", tmp_path)


def test_reclass_rule_turns_small_low_apartments_into_duplexes():
    from scmp_sim.world.mapping import TagMapping

    m = TagMapping.from_dict({"reclass": [{"value": "apartments", "to": "medium", "max_area_m2": 250,
                                           "max_levels": 2}]})
    apt = {"building": "apartments", "building:levels": "2"}
    assert m.classify(apt, 200.0).cls is BuildingClass.MEDIUM
    assert m.classify({**apt, "building:levels": "3"}, 200.0).cls is BuildingClass.DENSE
    assert m.classify(apt, 400.0).cls is BuildingClass.DENSE
    assert m.classify({"building": "apartments"}, 200.0).cls is BuildingClass.DENSE  # levels unknown: no
    assert TagMapping().classify(apt, 200.0).cls is BuildingClass.DENSE  # not without the rule
    for bad, needle in (([{"value": "x"}], "expected a table with value and to"),
                        ([{"value": "x", "to": "villa"}], "villa"),
                        ([{"value": "x", "to": "medium", "max_area": 3}], "unknown key 'max_area'")):
        with pytest.raises(WorldDataError, match=needle):
            TagMapping.from_dict({"reclass": bad})


DATA = Path(os.environ.get("SCMP_DATA_DIR", Path(__file__).resolve().parents[2] / "shared" / "data"))


@pytest.mark.skipif(not (DATA / "portland" / "1n2e34a.osm").is_file(),
                    reason=f"Portland OSM files not found under {DATA} (set SCMP_DATA_DIR)")
@pytest.mark.parametrize("name, n", [("portland-gateway-100", 100), ("portland-gateway-50", 50)])
def test_portland_grids_lie_inside_the_section_and_are_built_up(name, n):
    from scmp_sim.world.scenario import load_scenario

    sc = load_scenario(name, DATA)
    g = sc.grid
    assert g.shape == (n, n, 10) and g.spec.cell_size == 10.0
    e0, n0, e1, n1 = g.spec.extent
    b = sc.city.bounds()
    assert b[0] <= e0 and b[1] <= n0 and e1 <= b[2] and n1 <= b[3]  # every cell is covered by the data
    top = g.cell_class.max(axis=2)
    h = n // 2
    for qx in (slice(0, h), slice(h, n)):
        for qy in (slice(0, h), slice(h, n)):
            assert (top[qx, qy] > 0).mean() > 0.03  # buildings in every quadrant
    st = g.stats()
    assert st["cells_per_class"]["sparse"] > 0 and st["cells_per_class"]["obstacle"] > 0
    assert 0 < st["lambda_o"] < 0.05 and 0 < st["lambda_p"] < 0.05
    apartments = sum(1 for x in sc.city.buildings if x.tags.get("building") == "apartments")
    assert len(sc.city.of_class(BuildingClass.MEDIUM)) + len(sc.city.of_class(BuildingClass.DENSE)) == apartments
    assert len(sc.city.of_class(BuildingClass.MEDIUM)) > 0
    assert sc.mission.world.n_regions == sum(st["cells_per_class"][c] for c in ("sparse", "medium", "dense"))


def test_cells_a_building_reaches_into_are_not_free_to_fly():
    """A wall 2 m into a cell (its centre uncovered) blocks that cell for flight but makes no
    region of it; a footprint that only touches a cell's edge blocks nothing (box worlds)."""
    from shapely.geometry import box as sbox

    house = Building(sbox(10.0, 10.0, 22.0, 20.0), 6.0, BuildingClass.SPARSE, "h")   # covers (1,1); 2 m into (2,1)
    shed_free = Building(sbox(40.0, 40.0, 50.0, 50.0), 4.0, BuildingClass.OBSTACLE, "o")  # exactly cell (4,4)
    c = City("t", GeoFrame(45.5, -122.5, 0.0), (house, shed_free))
    g = discretise(c, GridSpec((0.0, 0.0), 10.0, (6, 6, 2)))
    assert g.cell_class[1, 1, 0] == CODE[BuildingClass.SPARSE] and g.cell_class[2, 1, 0] == 0
    assert g.partial[2, 1, 0] and not g.partial[2, 1, 1]          # 6 m high: layer 0 only
    assert not g.partial[3, 4, 0] and not g.partial[4, 3, 0] and not g.partial[5, 4, 0]   # touching is free
    w = g.grid_world((0, 0, 0), (5, 5, 0))
    assert w.obstacles[2, 1, 0] and w.n_regions == 1
    assert g.stats()["cells_partly_covered"] == 1
