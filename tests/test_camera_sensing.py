"""The camera sensing model (scmp_sim/world/camera_sensing.py, planner/sensing.py ``camera``).

Hand-computed cases on one box house (10 x 10 m footprint on cell (4, 4), 4 m tall, 10 m cells):
a nadir camera straight above it (the roof only faces it; the visible roof is the frame's
rectangle at the roof's depth), a nadir camera beside it (the roof and the one wall that faces
the camera), an oblique camera (pitch -45 deg, looking east: a strip of roof and the west wall),
the oblique case with a tall building in between (occluded), privacy mode over low houses (no
surface in its frame) and a tall block it does see (geometry, not a rule), the cache round trip,
the view table through the planner's sensor and the episode, and ``--sensing`` on the command line.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.episode import GroundTruth, run_episode
from planner.model import PlannerInputError, RegionViews
from planner.online import PLANNERS
from planner.sensing import SENSING_MODELS, make_sensor

from planner_contract import check_flight
from scmp_sim.cli import main
from scmp_sim.sensing.oracle import OraclePerception
from scmp_sim.vehicle.camera_modes import CameraModeSetting, SensingParams, load_camera_modes, load_sensing
from scmp_sim.world.camera_risk import CameraRisk
from scmp_sim.world.camera_sensing import (camera_views, compute_views, detector_focal_px, sample_surface,
                                           views_from_triples)
from scmp_sim.world.scenario import scenario_from_dict

CS = 10.0
HOUSE = {"min": [40.0, 40.0], "max": [50.0, 50.0], "height": 4.0, "class": "sparse"}
#: the house's surface (m^2): roof 10 x 10 and four walls 10 x 4
AREA = 100.0 + 4 * 10.0 * 4.0


def _doc(*boxes, shape=(11, 9, 10)) -> dict:
    return {"name": "one-house", "source": {"kind": "boxes", "boxes": list(boxes)},
            "grid": {"cell_size": CS, "shape": list(shape), "origin": [0.0, 0.0], "start": [0, 0, 1],
                     "goal": [shape[0] - 1, shape[1] - 1, 1]},
            "mission": {"view_radius": 3, "exploration_rate": 0.0, "seed": 0}}


def _scenario(*boxes, sensing="camera"):
    return scenario_from_dict(_doc(*boxes), "one-house", "<one house>", None, risk_model="camera", sensing=sensing)


def _nadir() -> CameraModeSetting:
    return load_camera_modes()["nominal"]


def _found(sc, setting: CameraModeSetting, cell, params: SensingParams) -> bool:
    """Whether the house's region is detectable from ``cell`` with one mode ``setting``."""
    model = CameraRisk(("m",), (setting,), sc.camera_risk.privacy)
    v = compute_views(sc.grid, sc.mission.world.region_centres, model, params)
    flat = int(np.ravel_multi_index(tuple(cell), v.shape))
    return 0 in v.found(0, flat).tolist()


def _tans(m: CameraModeSetting) -> tuple[float, float]:
    return math.tan(math.radians(m.hfov_deg) / 2), math.tan(math.radians(m.vfov_deg) / 2)


def test_the_surface_samples_cover_roof_and_walls_by_area():
    import shapely

    p, n, w = sample_surface(shapely.box(40, 40, 50, 50), 0.0, 4.0)
    assert w.sum() == pytest.approx(AREA, rel=1e-9)
    roof = n[:, 2] == 1.0
    assert w[roof].sum() == pytest.approx(100.0) and np.all(p[roof, 2] == 4.0)
    # every wall sample sits just outside its wall, its normal pointing away from the footprint
    walls = ~roof
    centre = np.array([45.0, 45.0])
    assert np.all(np.sum((p[walls, :2] - centre) * n[walls, :2], axis=1) > 0)
    assert np.all((p[walls, 2] > 0) & (p[walls, 2] < 4))


@pytest.mark.parametrize("layer", [1, 2, 4])
def test_nadir_above_the_house_sees_the_frames_rectangle_of_its_roof(layer):
    """Camera straight above the roof's centre: the walls face away, the roof's visible part is
    the frame's rectangle at depth d = altitude - 4 m (half-sizes d tan(hfov/2) across, d
    tan(vfov/2) along: at yaw 0 the image's top points east), clipped to the roof."""
    sc = _scenario(HOUSE)
    m = _nadir()
    th, tv = _tans(m)
    d = (layer + 0.5) * CS - 4.0
    seen = min(10.0, 2 * tv * d) * min(10.0, 2 * th * d)
    frac = seen / AREA
    cell = (4, 4, layer)
    assert _found(sc, m, cell, SensingParams(min_pixels=1.0, min_surface_fraction=0.9 * frac))
    if frac < 1 / 1.1:
        assert not _found(sc, m, cell, SensingParams(min_pixels=1.0, min_surface_fraction=1.1 * frac))
    # the pixel test: 10 m at depth d is 10 * focal_det / d px across in the detector's 416 px input
    focal = m.focal_px * 416 / m.resolution[0]
    assert detector_focal_px(CameraRisk(("m",), (m,), sc.camera_risk.privacy), SensingParams())[0] == \
        pytest.approx(focal)
    px = 10.0 * focal / d
    assert _found(sc, m, cell, SensingParams(min_pixels=0.95 * px, min_surface_fraction=0.01))
    assert not _found(sc, m, cell, SensingParams(min_pixels=1.05 * px, min_surface_fraction=0.01))


def test_nadir_at_5_m_over_the_roof_sees_too_little_of_it():
    """5 m up, the roof 1 m below: a 0.89 x 1.58 m patch, 0.5 % of the surface."""
    sc = _scenario(HOUSE)
    assert not _found(sc, _nadir(), (4, 4, 0), SensingParams(min_pixels=1.0, min_surface_fraction=0.01))


def test_nadir_beside_the_house_sees_its_roof_and_the_wall_that_faces_it():
    """Camera over cell (6, 4), 15-25 m east of the house. 95 m up the frame reaches 0.445 x 91 =
    40 m east-west: the roof (100 m^2) and the east wall (40 m^2) are in view, the other three
    walls face away: 140 / 260 of the surface, at a mean depth of (100 x 91 + 40 x 93) / 140 m.
    5 m up the frame reaches 2.2 m: nothing."""
    sc = _scenario(HOUSE)
    m = _nadir()
    frac = 140.0 / AREA
    assert _found(sc, m, (6, 4, 9), SensingParams(min_pixels=1.0, min_surface_fraction=0.95 * frac))
    assert not _found(sc, m, (6, 4, 9), SensingParams(min_pixels=1.0, min_surface_fraction=1.05 * frac))
    depth = (100 * 91.0 + 40 * 93.0) / 140
    px = 10.0 * m.focal_px * 416 / m.resolution[0] / depth
    assert _found(sc, m, (6, 4, 9), SensingParams(min_pixels=0.97 * px, min_surface_fraction=0.01))
    assert not _found(sc, m, (6, 4, 9), SensingParams(min_pixels=1.03 * px, min_surface_fraction=0.01))
    for layer in (0, 1):
        assert not _found(sc, m, (6, 4, layer), SensingParams(min_pixels=1.0, min_surface_fraction=0.01))


OBLIQUE = CameraModeSetting(pitch_deg=-45.0, yaw_deg=0.0)


def _oblique_fraction() -> float:
    """Camera at (15, 45, 15) m, pitch -45 deg east. A roof point dx m east (roof 11 m below) has
    depth (dx + 11) / sqrt 2 and image-down offset -(dx - 11) / sqrt 2: in the frame for dx <=
    11 (1 + t) / (1 - t), t = tan(vfov/2), so the roof strip dx in [25, that] is in view, its
    whole width; the west wall (dx = 25) is in view wherever 10 + z <= t (40 - z), all of it."""
    tv = _tans(OBLIQUE)[1]
    far = min(11 * (1 + tv) / (1 - tv), 35.0)
    assert 25.0 < far < 35.0
    assert (10 + 4.0) <= tv * (40 - 4.0)
    return (10.0 * (far - 25.0) + 40.0) / AREA


def test_an_oblique_camera_sees_a_strip_of_roof_and_the_wall_facing_it():
    sc = _scenario(HOUSE)
    frac = _oblique_fraction()
    assert _found(sc, OBLIQUE, (1, 4, 1), SensingParams(min_pixels=1.0, min_surface_fraction=0.95 * frac))
    assert not _found(sc, OBLIQUE, (1, 4, 1), SensingParams(min_pixels=1.0, min_surface_fraction=1.05 * frac))


def test_a_tall_building_between_camera_and_house_hides_it():
    tall = {"min": [25.0, 35.0], "max": [32.0, 55.0], "height": 30.0, "class": "obstacle"}
    frac = _oblique_fraction()
    params = SensingParams(min_pixels=1.0, min_surface_fraction=0.5 * frac)
    assert _found(_scenario(HOUSE), OBLIQUE, (1, 4, 1), params)
    assert not _found(_scenario(HOUSE, tall), OBLIQUE, (1, 4, 1), SensingParams(min_pixels=1.0,
                                                                                min_surface_fraction=0.01))


def test_privacy_mode_senses_nothing_of_houses_below_its_frame():
    """Privacy mode is pitched 30 deg up, its frame's lower edge 6 deg above the horizon: over
    houses lower than the camera no surface is in its frame, from any cell. The nadir modes do
    find them."""
    houses = [HOUSE, {"min": [70.0, 20.0], "max": [82.0, 32.0], "height": 4.5, "class": "sparse"},
              {"min": [20.0, 60.0], "max": [34.0, 72.0], "height": 4.0, "class": "medium"}]
    sc = _scenario(*houses)
    v = sc.mission.world.views
    k = sc.mission.camera.modes.index(next(m for m in sc.mission.camera.modes if m.name == "privacy"))
    assert v.ptr[k, -1] - v.ptr[k, 0] == 0
    nominal = sc.mission.camera.nominal
    assert v.ptr[nominal, -1] - v.ptr[nominal, 0] > 0
    sensor = make_sensor(sc.mission.world, 3.0, "camera")
    for cell in np.argwhere(~sc.mission.world.obstacles):
        assert len(sensor.sense(cell, k)) == 0


def test_a_frame_without_ground_senses_nothing_even_of_a_block_rising_into_it():
    """A 30 m block 20 m from a camera 5 m up rises 51 deg above it, well into the pitched-up
    frame: the geometry alone would find it, but a frame that shows no ground gives no detection
    (a box's ray to the building's base must meet the ground), so privacy mode senses nothing.
    The nadir modes, whose frames show ground, do find the block from above it."""
    from scmp_sim.world.camera_sensing import shows_ground
    from scmp_sim.world.exposure import mode_arrays
    block = {"min": [40.0, 40.0], "max": [60.0, 60.0], "height": 30.0, "class": "dense"}
    sc = _scenario(block)
    names = [m.name for m in sc.mission.camera.modes]
    axes, tans, _ = mode_arrays(sc.camera_risk.modes)
    assert [shows_ground(axes[m], tans[m]) for m in range(len(names))] == [n != "privacy" for n in names]
    v = sc.mission.world.views
    k = names.index("privacy")
    assert v.ptr[k, -1] - v.ptr[k, 0] == 0
    assert v.ptr[sc.mission.camera.nominal, -1] - v.ptr[sc.mission.camera.nominal, 0] > 0
    assert len(make_sensor(sc.mission.world, 3.0, "camera").sense((1, 5, 0), k)) == 0


def test_the_cache_round_trip(tmp_path):
    sc = _scenario(HOUSE, sensing="radius")
    model, params = sc.camera_risk, load_sensing()
    centres = sc.mission.world.region_centres
    a = camera_views(sc.grid, centres, model, params, cache=tmp_path)
    b = camera_views(sc.grid, centres, model, params, cache=tmp_path)
    assert not a.from_cache and b.from_cache and a.key == b.key
    assert b.views.modes == a.views.modes and b.views.shape == a.views.shape
    assert np.array_equal(a.views.ptr, b.views.ptr) and np.array_equal(a.views.regions, b.views.regions)
    assert len(a.views.regions) > 0
    # other constants are another entry; a broken entry is rebuilt
    c = camera_views(sc.grid, centres, model, SensingParams(min_pixels=20.0), cache=tmp_path)
    assert not c.from_cache and c.key != a.key
    (path,) = [p for p in tmp_path.glob(f"{a.key[:24]}*.npz")]
    path.write_bytes(b"not a zip")
    d = camera_views(sc.grid, centres, model, params, cache=tmp_path)
    assert not d.from_cache and np.array_equal(d.views.ptr, a.views.ptr)


def test_region_views_validate_subset_and_extend():
    v = views_from_triples(("a", "b"), (2, 1, 1), 3, np.array([[0, 0, 2], [0, 0, 0], [1, 1, 1], [0, 0, 2]]))
    assert v.found(0, 0).tolist() == [0, 2] and v.found(1, 1).tolist() == [1] and v.found(1, 0).tolist() == []
    s = v.subset(np.array([True, False, True]))
    assert s.n_regions == 2 and s.found(0, 0).tolist() == [0, 1] and s.found(1, 1).tolist() == []
    assert v.extended(2).n_regions == 5 and v.extended(2).found(0, 0).tolist() == [0, 2]
    with pytest.raises(PlannerInputError, match="region indices"):
        RegionViews(("a",), (1, 1, 1), 1, np.array([[0, 1]]), np.array([3]))
    with pytest.raises(PlannerInputError, match="ptr must be"):
        RegionViews(("a",), (1, 1, 2), 1, np.array([[0, 1]]), np.array([0]))


def test_the_world_carries_the_views_to_the_planner_and_the_oracle():
    sc = _scenario(HOUSE, {"min": [70.0, 20.0], "max": [82.0, 32.0], "height": 4.5, "class": "sparse"})
    w = sc.mission.world
    assert sc.mission.sensing == "camera" and isinstance(w.views, RegionViews)
    assert sc.sensing_build is not None and w.views is sc.sensing_build.views
    assert w.with_regions(np.ones(w.n_regions, bool)).views.n_regions == w.n_regions
    sensor = make_sensor(w, 3.0, "camera")
    # the continuous position is rounded to its cell
    flat = int(np.ravel_multi_index((4, 4, 2), w.shape))
    assert sensor.sense((4.3, 3.8, 2.2), 0).tolist() == w.views.found(0, flat).tolist()
    truth = GroundTruth(sc.mission)
    r = run_episode(sc.mission, PLANNERS["SC-MP"](), sc.prior, sc.view_radius, truth, record=True)
    check_flight("SC-MP", r, sc.mission, truth)
    # the oracle tells the mode from a frame's optical axis and width
    orc = OraclePerception(sc)

    class Frame:
        def __init__(self, axis, width):
            self.rotation = np.column_stack([np.zeros(3), np.zeros(3), axis])
            self.intrinsics = type("K", (), {"width": width})()

    names = [m.name for m in sc.mission.camera.modes]
    down = np.array([0.0, 0.0, -1.0])
    assert orc.mode_of(Frame(down, 3840)) == names.index("nominal")
    assert orc.mode_of(Frame(down, 416)) == names.index("reduced")
    up = np.array([math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))])
    assert orc.mode_of(Frame(up, 3840)) == names.index("privacy")
    # the default is the risk model's: radius under the sphere model, camera under the camera model
    assert scenario_from_dict(_doc(HOUSE), "h", "<h>", None).mission.sensing == "radius"
    assert scenario_from_dict(_doc(HOUSE), "h", "<h>", None, risk_model="camera").mission.sensing == "camera"
    doc = _doc(HOUSE)
    doc["mission"]["sensing"] = "disc"
    assert scenario_from_dict(doc, "h", "<h>", None, risk_model="camera").mission.sensing == "radius"
    assert replace(sc.mission, sensing="radius").sensing == "radius"


def test_a_world_files_unknown_sensing_model_is_one_line():
    from scmp_sim.world.city import WorldDataError

    doc = _doc(HOUSE)
    doc["mission"]["sensing"] = "camra"
    with pytest.raises(WorldDataError) as e:
        scenario_from_dict(doc, "h", "<h>", None)
    assert str(e.value) == "mission.sensing 'camra' is not one of radius (disc), camera, camera-detector; did you mean camera?"
    doc["mission"]["sensng"] = "radius"
    del doc["mission"]["sensing"]
    with pytest.raises(WorldDataError, match="sensng"):
        scenario_from_dict(doc, "h", "<h>", None)


def _world_file(tmp_path) -> str:
    p = tmp_path / "one-house.toml"
    p.write_text('name = "one-house"\n[source]\nkind = "boxes"\n[[source.boxes]]\nmin = [40.0, 40.0]\n'
                 'max = [50.0, 50.0]\nheight = 4.0\nclass = "sparse"\n[grid]\ncell_size = 10.0\n'
                 'shape = [11, 9, 4]\norigin = [0.0, 0.0]\nstart = [0, 0, 1]\ngoal = [10, 8, 1]\n'
                 '[risk]\nmodel = "camera"\n')
    return str(p)


def test_plan_takes_the_sensing_option(tmp_path, capsys):
    world = _world_file(tmp_path)
    assert main(["plan", world, "--planner", "pp"]) in (0, 1)
    assert "sensing camera" in capsys.readouterr().out           # the camera model's default
    assert main(["plan", world, "--planner", "pp", "--sensing", "DISC"]) in (0, 1)
    assert "sensing radius" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["plan", "grid_detour"], ["run", "grid_detour"], ["experiment", "table1"]])
def test_a_bad_sensing_name_is_one_line_and_exit_2(argv, capsys):
    assert main([*argv, "--sensing", "camra"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'camra'" in err and "radius (disc), camera" in err
    assert "did you mean camera?" in err
    # the camera model needs a city: a grid world and the paper's random worlds refuse it in one line
    assert main([*argv, "--sensing", "camera"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "camera" in err and "radius" in err
    assert SENSING_MODELS.canonical("disc") == "radius"


def test_the_sensing_constants_come_from_params_toml_and_bad_ones_are_one_line(tmp_path):
    from scmp_sim.resources import M100_PARAMS
    from scmp_sim.vehicle.camera_modes import CameraModeError

    p = load_sensing()
    assert (p.min_pixels, p.min_surface_fraction, p.detector_width_px) == (10.0, 0.1, 416)
    text = M100_PARAMS.read_text()
    for bad, msg in (("min_surface_fraction = 0.1", "min_surface_fraction must be in \\(0, 1\\], got 1.5"),
                     ("min_pixels = 10.0", "min_pixels must be > 0 px, got -1")):
        value = "1.5" if "fraction" in bad else "-1.0"
        f = tmp_path / f"{len(msg)}.toml"
        f.write_text(text.replace(bad, bad.split("=")[0] + "= " + value))
        with pytest.raises(CameraModeError, match=msg) as e:
            load_sensing(f)
        assert "\n" not in str(e.value) and "[sensing]" in str(e.value)
    f = tmp_path / "typo.toml"
    f.write_text(text.replace("min_pixels = 10.0", "min_pixel = 10.0"))
    with pytest.raises(CameraModeError, match="did you mean min_pixels"):
        load_sensing(f)
