"""Grid worlds given cell by cell (TOML): the ``grid`` source kind of a world file.

World files are read by :func:`scmp_sim.world.scenario.load_scenario`; a file with no
``[source]`` table (or ``kind = "grid"``) is parsed here.

Format (every table optional unless marked)::

    [grid]                        # required
    shape = [10, 10, 10]          # X, Y, Z cells
    start = [0, 0, 0]
    goal = [9, 9, 9]              # default: the corner opposite the start
    obstacles = [[4, 4, 0], ...]  # obstacle cells
    obstacle_boxes = [[x0, y0, z0, x1, y1, z1], ...]  # inclusive boxes of obstacle cells

    [[regions]]                   # one table per private region
    centre = [3, 5, 2]
    class = "sparse"              # a name from [risk_classes] (default table: sparse/medium/dense)
    known = true                  # in the prior map (default false: found by sensing)
    building = true               # the centre cell is a building, i.e. an obstacle (default true)

    [random]                      # instead of / besides explicit cells: a seeded random world
    obstacle_density = 0.3        # planner.generate's definitions
    private_density = 0.1
    exploration_rate = 0.5        # share of random regions known before flight
    seed = 0

    [budget]
    t_b = 32                      # steps; default: Manhattan(start, goal) * 32 / 27
    delta = 0.125
    eta = 1.0

    [sensing]
    view_radius = 3               # cells

    [camera]
    modes = [{name = "nominal", ws = 0.5}, {name = "privacy", ws = 1.0}]
    nominal = "nominal"

    [risk_classes.sparse]         # override or extend the class table
    h = 8
    r_low = 0.5
    r_high = 2

Top-level ``name``, ``description`` and ``[source] kind = "grid"`` are allowed too. The file is
checked against :data:`GRID_FILE` (:mod:`scmp_sim.schema`) first: an unknown table or key, or a
value of the wrong type, is an error naming the table, the key, the known names and the nearest
one. Any problem is reported as a :class:`GridFileError` with one line naming the file and field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.generate import prior_mask, random_world
from planner.model import (DEFAULT_RISK_CLASSES, BlockedEndpoint, CameraConfig, CameraMode, GridWorld,
                           PlannerInputError, TimeBudget, manhattan, nearest_free_cell, risk_classes_from_mapping)
from planner.online import Mission

from scmp_sim.schema import ANY_NUMBER, BOOLEAN, INTEGER, NUMBER, STRING, Table, TableArray, array_of, check, one_of


class GridFileError(ValueError):
    """A malformed grid mission file."""


#: An [x, y, z] cell, or a list of them; integrality and range are checked by the parser.
CELLS = array_of(one_of(ANY_NUMBER, array_of(ANY_NUMBER)), "an array of [x, y, z] cells")
#: [camera]: the planner's camera modes (``ws`` range checked by planner.model.CameraMode).
CAMERA = Table({"modes": TableArray(Table({"name": STRING, "ws": ANY_NUMBER})), "nominal": STRING})
#: [risk_classes]: any class name -> {h, r_low, r_high} (merged over the default row of that name).
RISK_CLASSES = Table(values=Table({"h": NUMBER, "r_low": NUMBER, "r_high": NUMBER}))
#: [grid] of a cell-by-cell world.
GRID = Table({"shape": array_of(INTEGER), "start": CELLS, "goal": CELLS, "obstacles": CELLS,
              "obstacle_boxes": array_of(array_of(ANY_NUMBER), "an array of [x0, y0, z0, x1, y1, z1] boxes")})
#: The whole grid file (a world file of source kind "grid").
GRID_FILE = Table({
    "name": STRING, "description": STRING,
    "source": Table({"kind": STRING}),
    "grid": GRID,
    "regions": TableArray(Table({"centre": CELLS, "class": STRING, "known": BOOLEAN, "building": BOOLEAN})),
    "random": Table({"obstacle_density": NUMBER, "private_density": NUMBER, "exploration_rate": NUMBER,
                     "seed": INTEGER}),
    "budget": Table({"t_b": NUMBER, "delta": NUMBER, "eta": NUMBER}),
    "sensing": Table({"view_radius": NUMBER}),
    "camera": CAMERA,
    "risk_classes": RISK_CLASSES,
})


@dataclass(frozen=True, eq=False)
class GridMission:
    mission: Mission
    prior: np.ndarray
    view_radius: float
    source: str
    #: start / goal cells that are not free (only when parsed with ``check_endpoints=False``)
    blocked: tuple[BlockedEndpoint, ...] = ()


def _cells(value, what: str, shape) -> np.ndarray:
    """``value`` (numbers or arrays of numbers, schema-checked) as (n, 3) int64 cells inside
    ``shape``; a length not a multiple of 3, a non-integer or a cell outside the grid is one line."""
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1, 3)
    except ValueError:   # ragged, or not a multiple of 3 numbers
        raise GridFileError(f"{what} must be a list of [x, y, z] cells") from None
    if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
        raise GridFileError(f"{what} must hold integer cells")
    arr = arr.astype(np.int64)
    if shape is not None and len(arr) and (np.any(arr < 0) or np.any(arr >= np.array(shape))):
        bad = arr[np.any((arr < 0) | (arr >= np.array(shape)), axis=1)][0]
        raise GridFileError(f"{what}: cell {tuple(int(v) for v in bad)} is outside the grid {tuple(shape)}")
    return arr


def risk_classes_from_doc(data: dict) -> tuple:
    """The default class table with the file's [risk_classes] rows overriding or extending it."""
    classes = DEFAULT_RISK_CLASSES
    if "risk_classes" in data:
        table = {c.name: {"h": c.h, "r_low": c.r_low, "r_high": c.r_high} for c in classes}
        rc = data["risk_classes"]
        check(rc, RISK_CLASSES, where="risk_classes", error=GridFileError)
        for name, row in rc.items():
            table[name] = {**table.get(name, {}), **row}
        classes = risk_classes_from_mapping(table)
    return classes


def camera_from_table(cam) -> CameraConfig:
    """[camera] modes = [{name, ws}, ...], nominal = name; default: nominal 0.5, privacy 1.0."""
    if cam is None:
        return CameraConfig()
    check(cam, CAMERA, where="camera", error=GridFileError)
    try:
        modes = tuple(CameraMode(str(m["name"]), m["ws"]) for m in cam.get("modes", []))
    except KeyError:   # a mode without its name or ws
        raise GridFileError("camera.modes must be a list of {name, ws} tables") from None
    if not modes:
        raise GridFileError("camera.modes is empty")
    nominal = cam.get("nominal", modes[0].name)
    mnames = [m.name for m in modes]
    if nominal not in mnames:
        raise GridFileError(f"camera.nominal {nominal!r} is not one of {mnames}")
    return CameraConfig(modes, mnames.index(nominal))


def parse_grid_mission(data: dict, source: str = "<mission>", check_endpoints: bool = True) -> GridMission:
    """A grid file's parsed TOML -> :class:`GridMission`. A start or goal that is an obstacle
    is a one-line GridFileError naming the entry that makes it one and the nearest free cell;
    with ``check_endpoints`` False it is kept in ``GridMission.blocked`` instead and the mission
    is only to be described (``Mission.describe_only``)."""
    try:
        return _parse(data, source, check_endpoints)
    except PlannerInputError as e:
        raise GridFileError(f"{source}: {e}") from None
    except GridFileError as e:
        raise GridFileError(f"{source}: {e}") from None


def _parse(data: dict, source: str, check_endpoints: bool = True) -> GridMission:
    # after the check every table present is a table and every value has its declared type;
    # below: required keys, array lengths, integrality and ranges
    check(data, GRID_FILE, error=GridFileError)
    grid = data.get("grid")
    if grid is None:
        raise GridFileError("missing [grid] table")
    shape = tuple(grid.get("shape", ()))
    if len(shape) != 3 or min(shape) < 1:
        raise GridFileError("grid.shape must be three positive integers")
    start = tuple(int(v) for v in _cells(grid.get("start", [0, 0, 0]), "grid.start", shape)[0])
    goal = tuple(int(v) for v in _cells(grid.get("goal", [k - 1 for k in shape]), "grid.goal", shape)[0])

    classes = risk_classes_from_doc(data)
    names = [c.name for c in classes]

    obstacles = np.zeros(shape, dtype=bool)
    obs = _cells(grid.get("obstacles", []), "grid.obstacles", shape)
    obstacles[obs[:, 0], obs[:, 1], obs[:, 2]] = True
    for k, box in enumerate(grid.get("obstacle_boxes", [])):
        if len(box) != 6:
            raise GridFileError(f"grid.obstacle_boxes[{k}] must be [x0, y0, z0, x1, y1, z1]")
        b = _cells(box, f"grid.obstacle_boxes[{k}]", shape)
        lo, hi = np.minimum(b[0], b[1]), np.maximum(b[0], b[1])
        obstacles[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = True

    centres, cls, known = [], [], []
    for k, r in enumerate(data.get("regions", [])):
        if "centre" not in r:
            raise GridFileError(f"regions[{k}] needs a centre = [x, y, z]")
        c = _cells(r["centre"], f"regions[{k}].centre", shape)[0]
        name = r.get("class", "medium")
        if name not in names:
            raise GridFileError(f"regions[{k}].class {name!r} is not one of {names}")
        centres.append(c)
        cls.append(names.index(name))
        known.append(bool(r.get("known", False)))
        if r.get("building", True):
            obstacles[tuple(c)] = True

    rnd = data.get("random")
    if rnd is not None:
        seed = int(rnd.get("seed", 0))
        rng = np.random.default_rng(seed)
        draw = random_world(rng, shape, float(rnd.get("obstacle_density", 0.3)),
                            float(rnd.get("private_density", 0.1)), start, goal, classes)
        obstacles |= draw.world.obstacles
        er = float(rnd.get("exploration_rate", 0.5))
        pm = prior_mask(rng, draw.world.n_regions, er)
        centres += list(draw.world.region_centres)
        cls += list(draw.world.region_classes)
        known += list(pm)
    budget_t = data.get("budget", {})
    d = manhattan(start, goal)
    budget = TimeBudget(float(budget_t.get("t_b", d * 32 / 27)), float(budget_t.get("delta", 0.125)),
                        float(budget_t.get("eta", 1.0)))
    view_radius = float(data.get("sensing", {}).get("view_radius", 3))
    if view_radius < 0:
        raise GridFileError(f"sensing.view_radius must be >= 0, got {view_radius}")

    camera = camera_from_table(data.get("camera"))

    blocked = tuple(BlockedEndpoint(what, c, f"is inside an obstacle: {_obstacle_entry(c, grid, data)}",
                                    nearest_free_cell(obstacles, c))
                    for what, c in (("start", start), ("goal", goal)) if obstacles[c])
    if blocked and check_endpoints:
        raise GridFileError(blocked[0].message(f"grid.{blocked[0].what}"))
    world = GridWorld(obstacles, np.array(centres, dtype=np.int64).reshape(-1, 3),
                      np.array(cls, dtype=np.int64), start, goal, classes)
    mission = Mission(world, budget, camera, describe_only=bool(blocked))
    return GridMission(mission, np.array(known, dtype=bool), view_radius, source, blocked)


def _obstacle_entry(cell: tuple, grid: dict, data: dict) -> str:
    """Which entry of a grid file makes ``cell`` an obstacle: a ``grid.obstacles`` cell, a
    ``grid.obstacle_boxes`` box, a region's building centre, else the ``[random]`` draw."""
    obs = _cells(grid.get("obstacles", []), "grid.obstacles", None)
    hit = np.flatnonzero(np.all(obs == np.array(cell), axis=1)) if len(obs) else []
    if len(hit):
        return f"grid.obstacles[{int(hit[0])}] lists it"
    for k, box in enumerate(grid.get("obstacle_boxes", [])):
        b = np.asarray(box, dtype=np.int64).reshape(2, 3)
        if np.all(np.minimum(b[0], b[1]) <= cell) and np.all(cell <= np.maximum(b[0], b[1])):
            return f"grid.obstacle_boxes[{k}] {list(box)} holds it"
    for k, r in enumerate(data.get("regions", [])):
        if r.get("building", True) and tuple(_cells(r["centre"], "", None)[0]) == tuple(cell):
            return f"it is the centre of regions[{k}], a building (building = true)"
    return "the [random] draw put one there"

