"""Conformance tests of every extension axis (as rotorpy's tests run every controller): each
registered planner, grid sensing model, risk model, presence model, perception kind and link is
built from its registry and exercised on a small world or mission against its axis's contract,
so a new entry (one factory and one registration) is covered without editing this file.

Also: the registry mechanics (names, aliases, one-line errors), the command-family defaults
(every default names a registered entry), a toy planner registered at run time flown by
``scmp-sim plan``, the same planner spellings in plan / run / experiment, and a scan of the
source for literal comparisons with an axis's names outside its registry.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from planner.choices import Choices
from planner.episode import GroundTruth, run_episode
from planner.generate import prior_mask, random_world
from planner.model import PlannerInputError, TimeBudget, manhattan
from planner.online import PLANNERS, SC, Knowledge, Mission, Trajectory, reference_plan
from planner.registry import Registry
from planner.risk import true_fields
from planner.sensing import SENSING_MODELS, make_sensor

from perception.api import RegionUpdate
from perception.types import needs_images

from mavlink_helpers import endpoint, free_udp_port, make_world
from planner_contract import check_flight
from scmp_sim import command_defaults
from scmp_sim.cli import main
from scmp_sim.errors import UserError
from scmp_sim.links import LINKS, open_vehicle
from scmp_sim.mission.config import MissionError, planner_name
from scmp_sim.mission.loop import check_sensing
from scmp_sim.sensing.factory import PERCEPTIONS, load_model, make_perception
from scmp_sim.sensing.oracle import OraclePerception
from scmp_sim.vehicle import Vehicle, VehicleError, has_camera
from scmp_sim.world.city import WorldDataError
from scmp_sim.world.noise import NOISE_MODELS
from scmp_sim.world.presence import PRESENCE_MODELS
from scmp_sim.world.risk_model import RISK_MODELS, risk_model_traits
from scmp_sim.world.scenario import load_scenario, scenario_from_dict

REPO = Path(__file__).resolve().parents[1]

#: Every axis: its registry and the modules that hold it and its entries (where a literal
#: comparison with one of its names is the definition, not a special case).
AXES = {
    "planner": (PLANNERS, ("planner/online.py",)),
    "sensing model": (SENSING_MODELS, ("planner/sensing.py",)),
    "risk model": (RISK_MODELS, ("scmp_sim/world/risk_model.py", "scmp_sim/world/exposure.py")),
    "presence model": (PRESENCE_MODELS, ("scmp_sim/world/presence.py",)),
    "noise model": (NOISE_MODELS, ("scmp_sim/world/noise.py",)),
    "perception": (PERCEPTIONS, ("scmp_sim/sensing/factory.py", "scmp_sim/sensing/oracle.py")),
    "link": (LINKS, ("scmp_sim/links.py",)),
}

#: A small city of three houses, a shop and a block of flats (boxes), 10 m cells.
CITY = {
    "name": "registry-city",
    "source": {"kind": "boxes", "boxes": [
        {"min": [30.0, 30.0], "max": [42.0, 42.0], "height": 7.0, "class": "sparse"},
        {"min": [60.0, 25.0], "max": [72.0, 37.0], "height": 7.0, "class": "sparse"},
        {"min": [30.0, 62.0], "max": [44.0, 74.0], "height": 9.0, "class": "medium"},
        {"min": [62.0, 60.0], "max": [78.0, 78.0], "height": 14.0, "class": "obstacle"},
        {"min": [82.0, 30.0], "max": [96.0, 46.0], "height": 18.0, "class": "dense"}]},
    "grid": {"cell_size": 10.0, "shape": [11, 11, 4], "origin": [0.0, 0.0], "start": [0, 0, 1], "goal": [10, 10, 1]},
    "mission": {"view_radius": 3, "exploration_rate": 0.5, "seed": 1},
}


def _city(risk_model: str | None = None, **risk) -> object:
    doc = {**CITY, **({"risk": risk} if risk else {})}
    return scenario_from_dict(doc, "registry-city", "<registry test city>", None, risk_model=risk_model)


def _missions() -> list[tuple[Mission, np.ndarray, float]]:
    """Small missions the planner contract is checked on: the hand-made detour cell world and
    seeded random worlds of the paper's generator (risk classes, densities 0.2 / 0.1)."""
    sc = load_scenario("grid_detour")
    out = [(sc.mission, sc.prior, sc.view_radius)]
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        shape = (7, 7, 4)
        budget = TimeBudget(manhattan((0, 0, 0), tuple(s - 1 for s in shape)) + 4, 0.125)
        wd = random_world(rng, shape, 0.2, 0.1, max_moves=int(budget.t_plan))
        out.append((Mission(wd.world, budget), prior_mask(rng, wd.world.n_regions, 0.3), 2.0))
    return out


MISSIONS = _missions()


# ----------------------------------------------------------------------------- the registry


def test_registry_names_aliases_and_one_line_errors():
    class Oops(ValueError):
        pass

    reg = Registry("gadget", Oops, "--gadget")
    reg.register("Alpha-1", lambda x=1: ("a", x), "the first", aliases=("a1",))
    reg.register("beta", lambda x=1: ("b", x), "the second")
    assert list(reg) == ["Alpha-1", "beta"] and reg.names == ("Alpha-1", "beta") and len(reg) == 2
    for spelling in ("Alpha-1", "alpha-1", " ALPHA-1 ", "a1", "A1"):
        assert reg.canonical(spelling) == "Alpha-1" and spelling in reg
    assert reg.create("a1", 5) == ("a", 5) and reg["beta"]() == ("b", 1)
    assert reg.parse_list("a1, beta,alpha-1") == ("Alpha-1", "beta")
    with pytest.raises(Oops) as e:
        reg.get("alpha1")
    msg = str(e.value)
    assert msg == "--gadget: unknown gadget 'alpha1'; choose from Alpha-1 (a1), beta; did you mean Alpha-1?"
    with pytest.raises(Oops, match="no gadget given"):
        reg.parse_list(" , ")
    with pytest.raises(ValueError, match="already registered"):
        reg.register("BETA", lambda: None, "a clash in another case")
    with pytest.raises(ValueError, match="one non-empty line"):
        reg.register("gamma", lambda: None, "two\nlines")
    with reg.registered("gamma", lambda: "g", "for a while", aliases=("g",)) as entry:
        assert reg.create("G") == "g" and entry.label() == "gamma (g)"
    assert "gamma" not in reg and reg.find("g") is None
    typed = Registry("thing", capabilities=int)
    with pytest.raises(ValueError, match="capabilities must be a int"):
        typed.register("x", lambda: None, "no capabilities given")


@pytest.mark.parametrize("axis", list(AXES))
def test_every_entry_is_well_formed(axis):
    reg, _ = AXES[axis]
    assert len(reg) >= 1
    seen: set[str] = set()
    for entry in reg.entries():
        assert entry.description and "\n" not in entry.description
        assert isinstance(entry.capabilities, reg.capability_type), entry.name
        for s in entry.spellings:
            assert s.lower() not in seen
            seen.add(s.lower())
            assert reg.find(s.upper()) is entry and reg.find(f" {s} ") is entry
        assert entry.label() in reg.names_text() and entry.description in reg.help_text()
    with pytest.raises(reg.error) as e:
        reg.get("no-such-entry")
    msg = str(e.value)
    assert "\n" not in msg and all(n in msg for n in reg.names)


def test_command_family_defaults_name_registered_entries():
    for family, d in command_defaults.FAMILIES.items():
        assert d.planners and all(p in PLANNERS.names for p in d.planners), family
        assert d.perception is None or d.perception in PERCEPTIONS.names, family
        assert d.link is None or d.link in LINKS.names, family
        assert d.risk_model is None or d.risk_model in RISK_MODELS.names, family
        assert d.noise_model is None or d.noise_model in NOISE_MODELS.names, family
        assert d.sensing is None or d.sensing in SENSING_MODELS.names, family
    # a world's own sensing default is its risk model's: a registered model, one that a world of
    # that risk model can build (a model that needs views needs the camera modes' settings)
    for name, entry in RISK_MODELS.items():
        sensing = SENSING_MODELS[entry.capabilities.sensing]
        assert sensing.name == entry.capabilities.sensing, name
        assert not sensing.capabilities.needs_views or entry.capabilities.needs_camera_modes, name
    assert set(command_defaults.CITY_SIM_PLANNERS) <= set(command_defaults.CITY_EXPERIMENT.planners)
    # the grid experiments fly random voxel worlds, which have no yards
    assert not RISK_MODELS[command_defaults.GRID_EXPERIMENT.risk_model].capabilities.needs_city


# ----------------------------------------------------------------------------- planners


@pytest.mark.parametrize("name", PLANNERS.names)
def test_planner_contract(name):
    """Every planner, built from the registry, flies every small mission within the contract of
    tests/planner_contract.py; its traits hold of what it flew."""
    entry = PLANNERS[name]
    traits = entry.capabilities
    reached = 0
    for mission, prior, radius in MISSIONS:
        truth = GroundTruth(mission)
        r = run_episode(mission, entry(), prior, radius, truth, record=True)
        check_flight(name, r, mission, truth)
        reached += r.reached
        nominal = mission.camera.nominal
        if not traits.reconfigures_camera:
            assert np.all(r.modes == nominal), f"{name} says it never reconfigures the camera"
        if not traits.replans_path and len(r.reference):
            assert np.array_equal(r.path, r.reference[:len(r.path)]), f"{name} says it flies the reference"
        if traits.takes_choices:
            # the authors' code's replanning choices reach it (the trigger here), and it stays in contract
            r2 = run_episode(mission, entry(Choices(trigger="next")), prior, radius, truth, record=True)
            check_flight(name, r2, mission, truth)
    assert reached >= len(MISSIONS) - 1, f"{name} reached the goal of only {reached} of {len(MISSIONS)} missions"


def test_a_toy_planner_registered_at_run_time_is_flown_by_plan(capsys):
    """A new planner is one class and one registration: `scmp-sim plan` flies it by name or alias."""

    class Straight(SC):
        """SC's reference path with the camera nominal throughout."""

        name = "STRAIGHT"

        def step(self, t, traj, knowledge):
            new, info = super().step(t, traj, knowledge)
            return Trajectory(new.cells, np.full_like(new.modes, self.mission.camera.nominal)), info

    with PLANNERS.registered("STRAIGHT", lambda choices=None: Straight(), "the reference, camera nominal",
                             aliases=("toy",), capabilities=dataclasses.replace(PLANNERS["SC"].capabilities,
                                                                                reconfigures_camera=False)):
        assert planner_name("toy") == "STRAIGHT"
        rc = main(["plan", "grid_detour", "--planner", "toy,pp"])
        out = capsys.readouterr().out
        assert rc in (0, 1) and "\nSTRAIGHT: " in out and "\nPP: " in out
        test_planner_contract("STRAIGHT")
    assert "toy" not in PLANNERS
    assert main(["plan", "grid_detour", "--planner", "toy"]) == 2
    assert "unknown planner 'toy'" in capsys.readouterr().err


@pytest.mark.parametrize("spelling", ["scmp", "SC-MP", "sc-mp", "Pp", "exact-nocam"])
def test_plan_run_and_experiment_take_the_same_planner_names(spelling, tmp_path, capsys):
    canonical = PLANNERS.canonical(spelling)
    assert main(["plan", "grid_detour", "--planner", spelling]) in (0, 1)
    assert f"\n{canonical}: " in capsys.readouterr().out
    out = tmp_path / "t1"
    rc = main(["experiment", "table1", "--runs", "1", "--planners", f"{spelling},SC", "--jobs", "1",
               "--no-progress", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert canonical in capsys.readouterr().out
    # run: the name is checked (and normalised) before anything flies
    from scmp_sim.assembly import RunSpec
    assert RunSpec(planner=spelling, perception="oracle").planner == canonical


@pytest.mark.parametrize("argv", [["plan", "grid_detour"], ["run", "grid_detour"], ["experiment", "table1"],
                                  ["bench", "sil"]])
def test_an_unknown_planner_lists_the_registry_in_one_line(argv, capsys):
    flag = "--planners" if argv[0] == "experiment" else "--planner"
    assert main([*argv, flag, "astar", *(["--out", "-"] if argv[0] == "bench" else [])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown planner 'astar'" in err
    assert PLANNERS.names_text() in err


def test_the_mission_loop_refuses_an_unknown_planner_as_a_mission_error():
    with pytest.raises(MissionError, match="choose from SC-MP"):
        planner_name("astar")


# ----------------------------------------------------------------------------- grid sensing models


def _sensing_missions(name: str) -> tuple[list[tuple[Mission, np.ndarray, float]], object]:
    """The missions a sensing model's contract is checked on, and the small city its oracle is
    checked on. A model built from a view table (``needs_views``) gets its data the way a run
    does: the small city loaded with it, which computes the table from the buildings and the
    camera modes; the grid missions have none, and building it there is a one-line error."""
    if SENSING_MODELS[name].capabilities.needs_views:
        sc = scenario_from_dict(CITY, "registry-city", "<registry test city>", None, risk_model="camera", sensing=name)
        assert sc.mission.sensing == name and sc.mission.world.views is not None
        for mission, _, radius in MISSIONS:
            with pytest.raises(PlannerInputError) as e:
                make_sensor(mission.world, radius, name)
            assert "\n" not in str(e.value)
        return [(sc.mission, sc.prior, sc.view_radius)], sc
    return MISSIONS, _city()


@pytest.mark.parametrize("name", SENSING_MODELS.names)
def test_sensing_model_contract(name):
    traits = SENSING_MODELS[name].capabilities
    missions, sc = _sensing_missions(name)
    for mission, prior, radius in missions:
        w = mission.world
        n = w.n_regions
        rng = np.random.default_rng(7)
        for _ in range(30):
            pos = rng.integers(0, w.shape)
            by_mode = []
            for mode in range(len(mission.camera.modes)):
                got = make_sensor(w, radius, name).sense(pos, mode)
                assert got.dtype.kind == "i" and np.all(np.diff(got) > 0) and np.all((got >= 0) & (got < n))
                wider = make_sensor(w, radius + 1.5, name).sense(pos, mode)
                assert set(got.tolist()) <= set(wider.tolist()), "a wider view radius senses less"
                by_mode.append(got.tolist())
            if not traits.uses_camera_mode:
                assert all(m == by_mode[0] for m in by_mode)
            # mode not known: what some mode senses
            assert set(make_sensor(w, radius, name).sense(pos).tolist()) == {r for m in by_mode for r in m}
        truth = GroundTruth(mission)
        r = run_episode(mission, PLANNERS["SC-MP"](), prior, radius, truth, record=True, sensing=name)
        check_flight("SC-MP", r, mission, truth)
    # the SIL oracle senses through the same model: at a cell centre it senses what the grid does
    orc = OraclePerception(sc, 2.5, report="visible", sensing=name)
    sensor = make_sensor(sc.mission.world, 2.5, name)
    for cell in ([0, 0, 1], [4, 4, 1], [8, 3, 2]):
        got = orc.observe_position(sc.grid.cell_centre_local(np.array(cell)), 0.0)
        assert sorted(u.track_id for u in got) == sensor.sense(np.array(cell)).tolist()
        for mode in range(len(sc.mission.camera.modes)):
            got = orc.observe_position(sc.grid.cell_centre_local(np.array(cell)), 0.0, mode)
            assert sorted(u.track_id for u in got) == sensor.sense(np.array(cell), mode).tolist()


# ----------------------------------------------------------------------------- risk models


@pytest.mark.parametrize("name", RISK_MODELS.names)
def test_risk_model_contract(name):
    entry = RISK_MODELS[name]
    traits = entry.capabilities
    sc = _city(name)
    assert sc.risk_model == name and risk_model_traits(name) is traits
    w, cam = sc.mission.world, sc.mission.camera
    fields = true_fields(w, cam)
    assert fields.shape == (len(cam.modes), *w.shape)
    assert not np.any(np.isnan(fields)) and np.all(fields >= 0)        # a risk, or inf where denied
    # the risk is where the regions are: every region's own cell is denied (r_low), some cells carry risk
    for c in w.region_centres:
        assert np.isinf(fields[cam.nominal][tuple(c)])
    assert np.any(np.isfinite(fields) & (fields > 0))
    if traits.needs_camera_modes:
        assert sc.camera_risk is not None and sc.camera_risk.mode_names == tuple(m.name for m in cam.modes)
    if sc.camera_build is not None:
        assert w.stencils is not None and set(w.stencils.modes) >= {m.name for m in cam.modes}
    ref = reference_plan(sc.mission, Knowledge(w, cam, sc.prior))
    assert hasattr(ref, "path"), f"no reference path under {name}: {ref}"
    truth = GroundTruth(sc.mission)
    for planner in ("SC-MP", "PP"):
        r = run_episode(sc.mission, PLANNERS[planner](), sc.prior, sc.view_radius, truth, record=True)
        check_flight(planner, r, sc.mission, truth)
    grid = load_scenario("grid_detour").source
    if traits.needs_city:
        with pytest.raises(WorldDataError) as e:
            load_scenario(grid, risk_model=name)
        assert "\n" not in str(e.value) and name in str(e.value) and "needs a city" in str(e.value)
    else:
        assert load_scenario(grid, risk_model=name).risk_model == name


def test_an_unknown_risk_model_is_one_line_naming_the_registry():
    with pytest.raises(WorldDataError) as e:
        _city("camra")
    assert str(e.value) == "--risk-model 'camra' is not one of sphere, camera; did you mean camera?"


# ----------------------------------------------------------------------------- presence models


@pytest.mark.parametrize("name", PRESENCE_MODELS.names)
def test_presence_model_contract(name):
    entry = PRESENCE_MODELS[name]
    sc = _city("camera", presence=name)
    areas = sc.private_areas()
    gmap = sc.grid
    for r, poly in enumerate(areas.polygons):
        cells = entry(poly, gmap, 5.0)
        assert cells.ndim == 2 and cells.shape[1] == 3 and cells.dtype.kind == "i"
        assert np.all((cells >= 0) & (cells < np.array(gmap.shape)))
        assert len(entry(poly, gmap, 0.0)) == 0, "r_low 0 m denies nothing"
        if not entry.capabilities.uses_area:
            assert len(entry(None, gmap, 5.0)) == len(cells)
        # the denied cells are inf in every mode of the camera model's field
        fields = true_fields(sc.mission.world, sc.mission.camera)
        centre = sc.mission.world.region_centres[r]
        if len(cells):
            assert np.all(np.isinf(fields[:, cells[:, 0], cells[:, 1], cells[:, 2]]))
        assert np.all(np.isinf(fields[:, centre[0], centre[1], centre[2]]))


@pytest.mark.parametrize("name", NOISE_MODELS.names)
def test_noise_model_contract(name):
    """Every noise model plans on the small city under both risk models: its build (or None) is
    one cost row per region, >= 0 and finite, and the planners fly J = risk + cost."""
    entry = NOISE_MODELS[name]
    traits = entry.capabilities
    for risk in ("sphere", "camera"):
        sc = scenario_from_dict(CITY, "registry-city", "<registry test city>", None, risk_model=risk, noise_model=name)
        w = sc.mission.world
        assert sc.noise_model == name and (sc.noise_build is not None) == traits.prices_presence
        if sc.noise_build is not None:
            st = w.cost_stencils
            assert st is sc.noise_build.stencils and st.n_regions == w.n_regions and len(st.modes) == 1
            assert np.all(np.isfinite(st.values)) and np.all(st.values >= 0) and st.values.max() > 0
            assert sc.noise_build.levels.shape == w.shape
        else:
            assert w.cost_stencils is None
        truth = GroundTruth(sc.mission)
        for planner in ("SC-MP", "PP"):
            r = run_episode(sc.mission, PLANNERS[planner](), sc.prior, sc.view_radius, truth, record=True)
            check_flight(planner, r, sc.mission, truth)
    grid = load_scenario("grid_detour").source
    if traits.needs_city:
        with pytest.raises(WorldDataError) as e:
            load_scenario(grid, noise_model=name)
        assert "\n" not in str(e.value) and name in str(e.value) and "needs a city" in str(e.value)
    else:
        assert load_scenario(grid, noise_model=name).noise_model == name


def test_an_unknown_presence_model_is_one_line():
    with pytest.raises(WorldDataError) as e:
        _city("camera", presence="yrad")
    msg = str(e.value)
    assert "\n" not in msg and "'yrad'" in msg and "centre, yard" in msg and "did you mean yard?" in msg


# ----------------------------------------------------------------------------- perception kinds


@pytest.fixture(scope="module")
def city_frames(tmp_path_factory):
    """Two real camera frames of the simulated M100 over the small city (nadir, 25 m up), and a
    pose-only copy of one (what a vehicle without a video stream gives)."""
    from scmp_sim.sim.vehicle import sim_vehicle_for

    sc = _city("camera")
    with sim_vehicle_for(sc, cache_dir=tmp_path_factory.mktemp("cache")) as v:
        v.arm()
        assert v.takeoff(25.0)
        v.goto((40.0, 40.0, 25.0))
        frames = [v.capture()]
        v.goto((60.0, 50.0, 25.0))
        frames.append(v.capture())
    pose_only = dataclasses.replace(frames[0], rgb=None, depth=None, segmentation=None)
    return sc, frames, pose_only


@pytest.mark.parametrize("kind", PERCEPTIONS.names)
def test_perception_contract(kind, city_frames):
    sc, frames, pose_only = city_frames
    entry = PERCEPTIONS[kind]
    traits = entry.capabilities
    model = load_model(kind)
    assert (model is None) == (traits.load_model is None)
    per = make_perception(kind, sc, detector=model)
    assert needs_images(per) == traits.needs_images
    seen: dict[int, RegionUpdate] = {}
    for f in frames:
        ups = per.observe(f)
        assert isinstance(ups, list)
        for u in ups:
            assert isinstance(u, RegionUpdate)
            assert all(0 <= c < s for cell in u.cells for c, s in zip(cell, sc.mission.world.shape))
            seen[u.track_id] = u
    assert all(isinstance(u, RegionUpdate) and 0.0 <= u.confidence <= 1.0 for u in per.regions())
    assert {u.kind for u in seen.values()} <= {"private", "obstacle"}
    if traits.needs_images:
        with pytest.raises(MissionError, match="needs camera images"):
            check_sensing(per, camera=False, perception_name=kind)
    else:
        fresh = make_perception(kind, sc, detector=model)
        assert isinstance(fresh.observe(pose_only), list)      # senses from the pose alone
        check_sensing(fresh, camera=False, perception_name=kind)
    if traits.needs_grid:
        gridless = load_scenario("grid_detour")
        with pytest.raises(UserError, match="no grid map"):
            make_perception(kind, gridless, detector=model)
    # a second Perception over the same shared model starts with no regions of its own
    assert make_perception(kind, sc, detector=model).regions() == []


# ----------------------------------------------------------------------------- links


@pytest.mark.parametrize("name", LINKS.names)
def test_link_contract(name, tmp_path):
    """Every link opens a vehicle on the small boxes world that satisfies the Vehicle protocol,
    has camera images as its traits say, arms, takes off, flies and lands; a link that needs a
    connection string refuses to open without one. A link that connects is given the simulator
    behind MAVLink (`scmp-sim sitl`'s endpoint) on loopback."""
    traits = LINKS[name].capabilities
    world = make_world(tmp_path)
    cache = tmp_path / "cache"
    ep = None
    kw: dict = {"cache_dir": cache, "control_hz": 60}
    if traits.needs_connect:
        with pytest.raises(VehicleError, match="needs --connect") as e:
            open_vehicle(name, world)
        assert "\n" not in str(e.value)
        port = free_udp_port()
        ep = endpoint(world, cache, port, video_port=0, video_fps=10.0)
        kw["connect"] = f"udpin:127.0.0.1:{port}"
    try:
        for video in ((None, ep.video_url) if traits.video_option else (None,)):
            v = open_vehicle(name, world, **kw, **({"video": video} if traits.video_option else {}))
            try:
                assert isinstance(v, Vehicle)
                images = not traits.video_option or video is not None
                assert has_camera(v) == images
                if not images:
                    continue                  # without a stream: pose-only frames, nothing to fly here
                v.arm()
                assert v.takeoff(15.0, timeout_s=30.0)
                assert v.goto((20.0, 10.0, 15.0), speed_m_s=5.0, timeout_s=30.0)
                st = v.state()
                assert st.airborne and not st.crashed and np.linalg.norm(st.position - [20.0, 10.0, 15.0]) < 1.0
                assert v.capture().rgb is not None
                assert v.land()
            finally:
                v.close()
    finally:
        if ep is not None:
            ep.close()


# ----------------------------------------------------------------------------- no name special-cased


def _string_constants(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return [s for e in node.elts for s in _string_constants(e)]
    return []


def name_comparisons(path: Path, spellings: set[str]) -> list[str]:
    """``==`` / ``!=`` against a literal spelling, or ``in`` / ``not in`` a literal collection
    holding one, in a Python file."""
    hits = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not isinstance(node, ast.Compare):
            continue
        for op, left, right in zip(node.ops, [node.left, *node.comparators], node.comparators):
            if isinstance(op, (ast.Eq, ast.NotEq)):
                lits = _string_constants(left) if isinstance(left, ast.Constant) else []
                lits += _string_constants(right) if isinstance(right, ast.Constant) else []
            elif isinstance(op, (ast.In, ast.NotIn)) and isinstance(right, (ast.Tuple, ast.List, ast.Set)):
                lits = _string_constants(right)
            else:
                continue
            hits += [f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)}" for s in lits
                     if s.lower() in spellings]
    return hits


#: Comparisons with a string that is spelt like an axis's name but is something else.
NOT_AXIS_NAMES = {
    # an experiment row's mode: its grid episode or its SIL mission, not the simulator link
    "scmp_sim/experiments/simulated.py": ("r['mode'] == 'sim'",),
    # 'none' is also the noise model that prices nothing; these are other settings' 'none':
    # SCMP_THREAD_POLICY=none (the libraries' own thread pools) and the SITL's failsafe action
    "scmp_sim/__init__.py": ("os.environ.get('SCMP_THREAD_POLICY', '').strip().lower() != 'none'",),
    "scmp_sim/threads.py": ("os.environ.get(OFF_ENV, '').strip().lower() != 'none'",),
    "scmp_sim/mavlink/sitl.py": ("cfg.failsafe_action not in ('rtl', 'land', 'none')", "cfg.failsafe_action == 'none'"),
    "scmp_sim/mavlink/sitl_flight.py": ("cfg.failsafe_action == 'none'",),
}


def test_the_scan_finds_a_special_cased_name(tmp_path):
    f = REPO / "tests" / "_scan_probe.py"
    try:
        f.write_text("def f(p, m):\n    return p == 'SC' or m in ('camera', 'x') or 'yolo' != p or m in q\n")
        hits = name_comparisons(f, {"sc", "camera", "yolo"})
        assert len(hits) == 3, hits
    finally:
        f.unlink()


@pytest.mark.parametrize("axis", list(AXES))
def test_no_literal_comparison_of_an_axis_name_outside_its_registry(axis):
    reg, homes = AXES[axis]
    spellings = {s.lower() for e in reg.entries() for s in e.spellings}
    hits = []
    for pkg in ("scmp_sim", "planner", "perception"):
        for p in sorted((REPO / pkg).rglob("*.py")):
            rel = str(p.relative_to(REPO))
            if rel in homes or rel == "planner/registry.py":
                continue
            hits += [h for h in name_comparisons(p, spellings)
                     if not any(h.endswith(ok) for ok in NOT_AXIS_NAMES.get(rel, ()))]
    assert hits == [], f"{axis} names compared as literals (ask the entry's capabilities instead)"
