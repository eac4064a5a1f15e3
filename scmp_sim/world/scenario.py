"""World files (``worlds/*.toml``): everything one run needs, loaded into a :class:`Scenario`.

Schema (tables and keys; every key has a default, ``source.kind`` ``"grid"``). It is enforced:
a world file (or a dict given to :func:`scenario_from_dict`) is checked against
:func:`world_schema` of its kind before anything is read, so an unknown table or key, a key of
another source kind or a value of the wrong type is a one-line :class:`WorldDataError` naming the
file, the table, the key, the known names and the nearest one (``did you mean
obstacle_density?``)::

    name = "portland-gateway-100"
    description = "..."

    [source]
    kind = "osm"              # random | synthetic | osm | geojson | boxes | grid
    files = ["portland/1n2e34a.osm"]   # osm/geojson: relative to the data directory
    # random:    obstacle_density, private_density, seed       (planner.generate)
    # synthetic: seed, size_m = [east, north]                  (scmp_sim.world.synthetic)
    # boxes:     [[source.boxes]] min = [e, n], max = [e, n], height = m, class = "sparse", base = 0
    # grid:      the cell-level tables of scmp_sim/world/gridfile.py ([grid] obstacles, [[regions]], ...)
    [source.mapping]          # osm/geojson: overrides of scmp_sim.world.mapping.TagMapping
    min_area_m2 = 30          #   (class table, class heights, level height, [[source.mapping.reclass]] ...)

    [source.fields]           # geojson only: which feature properties hold what, a
    class_field = "zoning"    #   scmp_sim.world.mapping.FieldMapping (default: OSM-style
    height_fields = ["average_roof_height"]   # 'building' / 'height' / 'building:levels', then
    height_unit = "ft"        #   Portland-style BLDG_TYPE, MAX_HEIGHT, AVG_HEIGHT, NUM_STORY)
    levels_fields = ["number_of_stories"]
    id_field = "property_id"  # source id when a feature has no 'id'
    [source.fields.values]    # raw value -> class name or OSM building value; quote keys with a dot
    R5 = "sparse"
    "R2.5" = "medium"
    R1 = "dense"
    [source.fields.skip]      # property -> values of features that are not buildings (skipped, warned)
    feature_type = ["Region"]
    CS = "obstacle"

    [frame]                   # origin of the local ENU frame (default: centre of the data)
    lat = 45.5263
    lon = -122.5479
    alt = 0.0

    [grid]
    cell_size = 10.0          # metres
    shape = [100, 100, 10]
    centre = [0.0, 0.0]       # grid centre, local metres (default: centre of the buildings)
    start = [0, 0, 2]         # cells; default (0, 0, 0) and the opposite corner
    goal = [99, 99, 2]

    [mission]
    t_b = 240                 # steps; default Manhattan(start, goal) * 32 / 27 (the paper's ratio)
    delta = 0.125
    eta = 1.0
    view_radius = 3           # cells
    sensing = "camera"        # grid sensing model (planner.sensing.SENSING_MODELS); default: the
                              #   risk model's (sphere: radius, camera: camera)
    exploration_rate = 0.5    # ER: share of regions known before flight
    seed = 0                  # draws the prior map
    cruise_speed = 5.0        # m/s; one step = cell_size / cruise_speed seconds
    time_of_day = "day"       # day | night: the noise limit (scmp_sim.world.noise; --time-of-day)
    reference_via = [[5, 5, 2]]   # cells the offline reference must pass through (default none)

    [camera]                  # as in scmp_sim/world/gridfile.py
    [risk_classes.sparse]     # as in scmp_sim/world/gridfile.py

``worlds/assessor-example.toml`` is a worked example of ``[source.fields]`` over an
assessor-style GeoJSON export (zoning codes, storeys, roof heights in feet).

The data directory comes from ``--data-dir`` or the environment variable ``SCMP_DATA_DIR``;
worlds never hold copies of data files. Errors are :class:`WorldDataError`, one line naming the
world file (and the data file and feature where there is one).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import shapely

from planner.generate import prior_mask, random_world
from planner.model import BlockedEndpoint, CameraConfig, CameraMode, PlannerInputError, TimeBudget, manhattan
from planner.online import Mission
from planner.sensing import SENSING_MODELS

from scmp_sim.resources import WORLDS_DIR, data_dir
from scmp_sim.schema import INTEGER, NUMBER, STRING, Table, TableArray, array_of, check, read_toml, variants
from scmp_sim.vehicle.camera_modes import CameraModeError, load_camera_modes, load_privacy, load_sensing
from scmp_sim.world.city import Building, BuildingClass, City, WorldDataError
from scmp_sim.world.detector_table import load_table
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.geojson import load_geojson
from scmp_sim.world.grid import GridMap, GridSpec, discretise
from scmp_sim.world.gridfile import (CAMERA, GRID_FILE, RISK_CLASSES, GridFileError, camera_from_table,
                                     parse_grid_mission, risk_classes_from_doc)
from scmp_sim.vehicle.acoustics import DEFAULT_TIME_OF_DAY, NoiseParamError, check_time_of_day, load_noise
from scmp_sim.world.noise import NOISE_MODELS, default_noise_model
from scmp_sim.world.presence import check_presence
from scmp_sim.world.private_areas import cached_private_areas
from scmp_sim.world.risk_model import DEFAULT_RISK_MODEL, RISK_MODELS, CameraRisk
from scmp_sim.world.mapping import FIELD_MAPPING, TAG_MAPPING, FieldMapping, TagMapping

REPO_WORLDS = WORLDS_DIR
#: Origin used by worlds with no real location (random, synthetic, boxes): Portland Gateway.
DEFAULT_FRAME = GeoFrame(45.5263, -122.5479, 0.0)
KINDS = ("random", "synthetic", "osm", "geojson", "boxes", "grid")

_FILES = array_of(STRING)
_SOURCE_COMMON = {"kind": STRING}
#: [source] per kind: the keys each kind reads.
_SOURCES = variants({
    "random": Table({**_SOURCE_COMMON, "obstacle_density": NUMBER, "private_density": NUMBER, "seed": INTEGER}),
    "synthetic": Table({**_SOURCE_COMMON, "seed": INTEGER, "size_m": array_of(NUMBER)}),
    "osm": Table({**_SOURCE_COMMON, "files": _FILES, "mapping": TAG_MAPPING}),
    "geojson": Table({**_SOURCE_COMMON, "files": _FILES, "mapping": TAG_MAPPING, "fields": FIELD_MAPPING}),
    "boxes": Table({**_SOURCE_COMMON, "boxes": TableArray(Table({
        "min": array_of(NUMBER), "max": array_of(NUMBER), "height": NUMBER, "class": STRING, "base": NUMBER}))}),
    "grid": GRID_FILE.keys["source"],
}, "kind")
_CELL = array_of(INTEGER, "an array of integers [x, y, z]")
#: [grid] of a city world (every kind but grid).
CITY_GRID = Table({"cell_size": NUMBER, "shape": array_of(INTEGER), "centre": array_of(NUMBER),
                   "origin": array_of(NUMBER), "start": _CELL, "goal": _CELL})
FRAME = Table({"lat": NUMBER, "lon": NUMBER, "alt": NUMBER})
MISSION = Table({"t_b": NUMBER, "delta": NUMBER, "eta": NUMBER, "view_radius": NUMBER, "exploration_rate": NUMBER,
                 "seed": INTEGER, "cruise_speed": NUMBER, "sensing": STRING, "time_of_day": STRING,
                 "reference_via": array_of(array_of(INTEGER), "an array of [x, y, z] cells")})
#: [risk]: which risk model the planner plans against, and the camera model's constants
#: (defaults: assets/m100/params.toml [privacy]).
RISK = Table({"model": STRING, "yard_m": NUMBER, "r_low_m": NUMBER, "presence": STRING,
              "dori_levels": array_of(STRING, "an array of level names"),
              "dori_px_per_m": array_of(NUMBER, "an array of pixel densities (px/m)"),
              "dori_weights": array_of(NUMBER, "an array of weights")})
_GRIDS = variants({k: (GRID_FILE.keys["grid"] if k == "grid" else CITY_GRID) for k in KINDS}, "kind")
_WORLDS = variants({
    k: (Table({**GRID_FILE.keys, "source": _SOURCES[k], "grid": _GRIDS[k]}) if k == "grid" else
        Table({"name": STRING, "description": STRING, "source": _SOURCES[k], "frame": FRAME, "grid": _GRIDS[k],
               "mission": MISSION, "camera": CAMERA, "risk_classes": RISK_CLASSES, "risk": RISK}))
    for k in KINDS}, "kind")


def world_schema(kind: str) -> Table:
    """The schema (:class:`scmp_sim.schema.Table`) of a world file of source kind ``kind``."""
    return _WORLDS[kind]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A loaded world: the city (None for pure grid worlds), its grid, and the mission on it."""

    name: str
    kind: str
    source: str
    description: str
    mission: Mission
    prior: np.ndarray
    view_radius: float
    cell_size: float
    cruise_speed: float
    city: City | None = None
    grid: GridMap | None = None
    warnings: tuple[str, ...] = field(default_factory=tuple)
    #: the risk model planned with (a name of scmp_sim.world.risk_model.RISK_MODELS); camera_risk:
    #: the camera model's modes and constants (set for city worlds, whichever model plans).
    risk_model: str = DEFAULT_RISK_MODEL
    camera_risk: object | None = None
    #: the camera model's build (stencils, private areas, seconds, cache hit), if it plans
    camera_build: object | None = None
    #: the start / goal cells that are not free to fly, each with its cause and the nearest free
    #: cell: only a world loaded with ``check_endpoints=False`` (``world info``, ``world map``) has
    #: any, and its mission is then only to be described (``Mission.describe_only``)
    blocked_endpoints: tuple[BlockedEndpoint, ...] = ()
    #: the noise model planned with (a name of scmp_sim.world.noise.NOISE_MODELS), the mission's
    #: time of day (its limit) and the model's build (scmp_sim.world.noise.NoiseBuild: the
    #: planner's cost stencils, the terms alone, the level field), None for ``none``
    noise_model: str = "none"
    time_of_day: str = DEFAULT_TIME_OF_DAY
    noise_build: object | None = None
    #: the camera sensing model's view table build (scmp_sim.world.camera_sensing.CameraViews:
    #: views, seconds, cache hit) when the mission senses with a model that needs views
    sensing_build: object | None = None

    @property
    def sensing(self) -> str:
        """The grid sensing model the mission senses with (``mission.sensing``)."""
        return self.mission.sensing

    @property
    def step_seconds(self) -> float:
        return self.cell_size / self.cruise_speed

    def private_areas(self):
        """The private area of every region (scmp_sim.world.private_areas.PrivateAreas), None for
        a pure grid world. From the camera model's build when there is one, else computed once."""
        if self.grid is None:
            return None
        if self.camera_build is not None:
            return self.camera_build.areas
        cached = self.__dict__.get("_areas")
        if cached is None:
            yard = self.camera_risk.privacy.yard_m if self.camera_risk is not None else 10.0
            cached = cached_private_areas(self.grid, yard)
            object.__setattr__(self, "_areas", cached)
        return cached


def resolve_world(world: str | Path) -> Path:
    """A world name under worlds/ (with or without .toml), or a path."""
    p = Path(world)
    if p.suffix == ".toml" and p.exists():
        return p
    for cand in (p, Path("worlds") / p, REPO_WORLDS / p):
        for c in (cand, cand.with_name(cand.name + ".toml")):
            if c.is_file():
                return c
    names = sorted(x.stem for x in REPO_WORLDS.glob("*.toml")) if REPO_WORLDS.is_dir() else []
    raise WorldDataError(f"no world {str(world)!r}: give a path or one of {', '.join(names)}")




# The readers below see a document :func:`scmp_sim.schema.check` has passed: every table present
# is a table and every value present has its declared type (a NUMBER is a finite int or float, an
# INTEGER an int, an array holds its declared items). What they check is what a schema does not
# say: keys that must be given, array lengths, ranges.


def _num(t: dict, key: str, default, where: str, lo: float | None = None) -> float:
    """``t[key]`` (a finite number, schema-checked) or ``default`` as a float; a key that must be
    given (``default`` None) and is not, or a value below ``lo``, is a one-line WorldDataError."""
    v = t.get(key, default)
    if v is None:
        raise WorldDataError(f"{where}.{key} must be a finite number, got None")
    if lo is not None and v < lo:
        raise WorldDataError(f"{where}.{key} must be >= {lo:g}, got {v!r}")
    return float(v)


def _cell(t: dict, key: str, default) -> tuple[int, int, int]:
    """``t[key]`` (an array of integers, schema-checked) or ``default`` as an (x, y, z) cell."""
    v = t.get(key, default)
    if len(v) != 3:
        raise WorldDataError(f"grid.{key} must be three integers [x, y, z], got {v!r}")
    return tuple(v)  # type: ignore[return-value]


def load_scenario(world: str | Path, data: str | Path | None = None, risk_model: str | None = None, *,
                  check_endpoints: bool = True, sensing: str | None = None, noise_model: str | None = None,
                  noise_weight: float | None = None, time_of_day: str | None = None) -> Scenario:
    """The world ``world`` (a name under worlds/ or a path) with its data files under ``data``
    (default ``$SCMP_DATA_DIR``); ``risk_model``, ``sensing``, ``check_endpoints`` and the noise settings as in
    :func:`scenario_from_dict`. Bad input is a one-line WorldDataError naming the world file."""
    path = resolve_world(world)
    doc = read_toml(path, WorldDataError)
    try:
        return scenario_from_dict(doc, path.stem, str(path), data_dir(data), risk_model=risk_model,
                                  check_endpoints=check_endpoints, sensing=sensing, noise_model=noise_model,
                                  noise_weight=noise_weight, time_of_day=time_of_day)
    except (WorldDataError, PlannerInputError, ValueError) as e:
        msg = str(e)
        raise WorldDataError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None


def _files(src: dict, ddir: Path | None, name: str) -> list[Path]:
    files = src.get("files")
    if not files:
        raise WorldDataError("source.files must be a non-empty list of file names")
    if ddir is None:
        raise WorldDataError(f"world {name!r} reads {files[0]} from a data directory: "
                             "pass --data-dir DIR or set SCMP_DATA_DIR")
    out = []
    for f in files:
        p = Path(f) if Path(f).is_absolute() else ddir / f
        if not p.is_file():
            raise WorldDataError(f"data file {f} not found under {ddir}")
        out.append(p)
    return out


def _frame(doc: dict, default: GeoFrame | None) -> GeoFrame | None:
    fr = doc.get("frame", {})
    if not fr:
        return default
    try:
        return GeoFrame(_num(fr, "lat", None, "frame"), _num(fr, "lon", None, "frame"), _num(fr, "alt", 0.0, "frame"))
    except ValueError as e:
        raise WorldDataError(f"frame: {e}") from None


def _boxes_city(src: dict, frame: GeoFrame, name: str) -> City:
    boxes = src.get("boxes")
    if not boxes:
        raise WorldDataError("source.boxes must be a non-empty array of tables ([[source.boxes]])")
    out = []
    for k, b in enumerate(boxes):
        where = f"source.boxes[{k}]"
        try:
            (e0, n0), (e1, n1) = b["min"], b["max"]
            e0, n0, e1, n1 = float(e0), float(n0), float(e1), float(n1)
        except (KeyError, ValueError):   # absent, or not two numbers
            raise WorldDataError(f"{where} needs min = [east, north] and max = [east, north] in metres") from None
        if not (e1 > e0 and n1 > n0):
            raise WorldDataError(f"{where}: max must exceed min")
        try:
            cls = BuildingClass(b.get("class", "obstacle"))
        except ValueError:
            raise WorldDataError(f"{where}.class {b.get('class')!r} is not one of "
                                 f"{[c.value for c in BuildingClass if c is not BuildingClass.IGNORED]}") from None
        h = _num(b, "height", None, where, lo=0.0)
        out.append(Building(shapely.box(e0, n0, e1, n1), h, cls, f"box/{k}", _num(b, "base", 0.0, where, lo=0.0),
                            "height"))
    return City(name, frame, tuple(out), source="inline boxes")


def scenario_from_dict(doc: dict, name: str, source: str, ddir: Path | None,
                       risk_model: str | None = None, *, check_endpoints: bool = True,
                       sensing: str | None = None, noise_model: str | None = None,
                       noise_weight: float | None = None, time_of_day: str | None = None) -> Scenario:
    """A world file's parsed TOML (or the same as a dict) -> :class:`Scenario`. ``source`` names
    the file in messages; ``ddir``: the data directory for osm/geojson files; ``risk_model``
    overrides the file's ``[risk] model`` (``--risk-model``), ``sensing`` its ``[mission] sensing``
    (``--sensing``; neither given: the risk model's, :class:`RiskModelTraits` ``sensing``). A
    sensing model that needs views (the camera's) has them built here (cached), which needs a
    city and physical camera modes. The document is checked against
    :func:`world_schema` of its kind first. A start or goal that is not free to fly is a
    one-line error naming the cause and the nearest free cell; with ``check_endpoints`` False
    the world is loaded all the same, to be described (``Scenario.blocked_endpoints``).
    ``noise_model`` (``--noise-model``; default :func:`scmp_sim.world.noise.default_noise_model`
    of the risk model: on where it needs a city), ``noise_weight`` (``--noise-weight``; default
    params.toml [noise] weight) and ``time_of_day`` (``--time-of-day``, over ``[mission]
    time_of_day``, default day) set the noise model."""
    src = doc.get("source", {})
    if not isinstance(src, dict):   # read before the schema check, which depends on the kind
        raise WorldDataError("[source] must be a table")
    kind = src.get("kind", "grid")
    if kind not in KINDS:
        raise WorldDataError(f"source.kind {kind!r} is not one of {', '.join(KINDS)}")
    schema = world_schema(kind)
    if "source" not in doc:  # say why a file is read as a grid world
        schema = replace(schema, context="for kind 'grid' (no [source] table)")
    check(doc, schema, file=source, error=WorldDataError)
    name = str(doc.get("name", name))
    description = str(doc.get("description", ""))

    risk_t = doc.get("risk", {})
    model_name = risk_model or risk_t.get("model", DEFAULT_RISK_MODEL)
    model = RISK_MODELS.find(model_name)
    if model is None:
        where = "--risk-model" if risk_model else "risk.model"
        raise WorldDataError(f"{where} {model_name!r} is not one of {', '.join(RISK_MODELS)}"
                             f"{RISK_MODELS.hint(model_name)}")
    model_name, traits = model.name, model.capabilities
    noise_entry = NOISE_MODELS.find(noise_model or default_noise_model(traits.needs_city))
    if noise_entry is None:
        raise WorldDataError(NOISE_MODELS.unknown_message(noise_model))
    if noise_weight is not None and not (np.isfinite(noise_weight) and noise_weight >= 0):
        raise WorldDataError(f"--noise-weight must be a finite number >= 0, got {noise_weight:g}")
    try:
        tod = check_time_of_day(time_of_day, "--time-of-day") if time_of_day is not None else \
            check_time_of_day(doc.get("mission", {}).get("time_of_day", DEFAULT_TIME_OF_DAY), "mission.time_of_day")
    except NoiseParamError as e:
        raise WorldDataError(str(e)) from None
    m = doc.get("mission", {})
    sensing_name = sensing or m.get("sensing") or traits.sensing
    sensing_entry = SENSING_MODELS.find(sensing_name)
    if sensing_entry is None:
        where = "--sensing" if sensing else "mission.sensing"
        raise WorldDataError(f"{where} {sensing_name!r} is not one of {SENSING_MODELS.names_text()}"
                             f"{SENSING_MODELS.hint(sensing_name)}")
    sensing_name = sensing_entry.name

    if kind == "grid":
        if traits.needs_city:
            cityless = ", ".join(m for m in RISK_MODELS if not RISK_MODELS[m].capabilities.needs_city)
            raise WorldDataError(f"the {model_name} risk model needs a city (buildings and their yards); "
                                 f"a grid world has cells only: use {cityless}")
        if noise_entry.capabilities.needs_city:
            raise WorldDataError(f"the {noise_entry.name} noise model needs a city (buildings and their yards); "
                                 f"a grid world has cells only: use --noise-model "
                                 f"{', '.join(n for n in NOISE_MODELS if not NOISE_MODELS[n].capabilities.needs_city)}")
        if sensing_entry.capabilities.needs_views:
            raise WorldDataError(f"the {sensing_name} sensing model needs a city (buildings the camera sees); "
                                 f"a grid world has cells only: use {_viewless()}")
        try:
            gm = parse_grid_mission(doc, source, check_endpoints)
        except GridFileError as e:
            raise WorldDataError(str(e)) from None
        return Scenario(name, kind, source, description, replace(gm.mission, sensing=sensing_name), gm.prior,
                        gm.view_radius, 10.0, 5.0, blocked_endpoints=gm.blocked, noise_model=noise_entry.name,
                        time_of_day=tod)

    g = doc.get("grid", {})
    cell = _num(g, "cell_size", 10.0, "grid")
    if cell <= 0:
        raise WorldDataError(f"grid.cell_size must be > 0 m, got {cell:g}")
    shape_v = g.get("shape", [10, 10, 10])
    if not (len(shape_v) == 3 and all(x >= 1 for x in shape_v)):
        raise WorldDataError(f"grid.shape must be three positive integers, got {shape_v!r}")
    shape = tuple(shape_v)
    start = _cell(g, "start", [0, 0, 0])
    goal = _cell(g, "goal", [shape[0] - 1, shape[1] - 1, shape[2] - 1])
    seed = int(m.get("seed", 0))
    warnings: tuple[str, ...] = ()

    if kind == "random":
        frame = _frame(doc, DEFAULT_FRAME)
        lo = _num(src, "obstacle_density", 0.3, "source")
        lp = _num(src, "private_density", 0.1, "source")
        rng = np.random.default_rng(int(src.get("seed", 0)))
        world = random_world(rng, shape, lo, lp, start, goal).world
        from scmp_sim.world.mesh import grid_city  # trimesh: heavy, only for voxel worlds

        city = grid_city(world, cell, frame)
        spec = GridSpec((0.0, 0.0), cell, shape)
    else:
        if kind == "synthetic":
            size = src.get("size_m", [shape[0] * cell, shape[1] * cell])
            frame = _frame(doc, DEFAULT_FRAME)
            from scmp_sim.world.synthetic import synthetic_city  # shapely/trimesh: heavy, per kind

            city = synthetic_city(int(src.get("seed", 0)), (float(size[0]), float(size[1])), frame=frame)
        elif kind in ("osm", "geojson"):
            files = _files(src, ddir, name)
            frame = _frame(doc, None)
            mapping_t = src.get("mapping")
            mapping = TagMapping.from_dict(mapping_t, where="source.mapping") if mapping_t else None
            if kind == "osm":
                from scmp_sim.world.osm import load_osm  # osmium: heavy, only for OSM worlds

                city = load_osm(files, frame=frame, mapping=mapping, name=name)
            else:
                fields_t = src.get("fields")
                fields = FieldMapping.from_dict(fields_t, where="source.fields") if fields_t else None
                city = load_geojson(files, frame=frame, mapping=mapping, fields=fields, name=name)
            warnings = tuple(city.warnings)
        else:  # boxes
            frame = _frame(doc, DEFAULT_FRAME)
            city = _boxes_city(src, frame, name)
        if "centre" in g:
            c = g["centre"]
            if len(c) != 2:
                raise WorldDataError("grid.centre must be [east, north] metres")
            centre = (float(c[0]), float(c[1]))
            spec = GridSpec.centred(centre, cell, shape)
        elif "origin" in g:
            o = g["origin"]
            if len(o) != 2:
                raise WorldDataError("grid.origin must be [east, north] metres")
            spec = GridSpec((float(o[0]), float(o[1])), cell, shape)
        else:
            b = city.bounds()
            spec = GridSpec.centred(((b[0] + b[2]) / 2, (b[1] + b[3]) / 2), cell, shape)

    gmap = discretise(city, spec)
    if kind != "random" and not city.modelled():
        raise WorldDataError("the world has no buildings to fly among")
    classes = risk_classes_from_doc(doc)
    world = gmap.grid_world(start, goal, classes, check=check_endpoints)
    blocked = tuple(b for b in (gmap.blocked_endpoint("start", start), gmap.blocked_endpoint("goal", goal))
                    if b is not None)
    d = manhattan(start, goal)
    budget = TimeBudget(_num(m, "t_b", d * 32 / 27, "mission", lo=0.0), _num(m, "delta", 0.125, "mission", lo=0.0),
                        _num(m, "eta", 1.0, "mission"))
    camera_t = doc.get("camera")
    if traits.needs_camera_modes and camera_t is None:
        camera = camera_model_config()
    else:
        camera = camera_from_table(camera_t)
    camera_risk = camera_risk_of(camera, risk_t, required=traits.needs_camera_modes)
    build = model(gmap, world, camera_risk)
    if build is not None:
        world = replace(world, stencils=build.stencils)
    speed = _num(m, "cruise_speed", 5.0, "mission")
    if speed <= 0:
        raise WorldDataError(f"mission.cruise_speed must be > 0 m/s, got {speed:g}")
    noise_build = None
    if noise_entry.capabilities.prices_presence:
        try:
            noise_params = load_noise()
        except NoiseParamError as e:
            raise WorldDataError(str(e)) from None
        if build is not None:
            areas = build.areas
        else:
            yard = camera_risk.privacy.yard_m if camera_risk is not None else load_privacy().yard_m
            areas = cached_private_areas(gmap, yard)
        noise_build = noise_entry(gmap, world, areas, noise_params, tod, noise_weight, cell / speed)
    if noise_build is not None:
        world = replace(world, cost_stencils=noise_build.stencils)
    views = None
    if sensing_entry.capabilities.needs_views:
        if camera_risk is None:
            raise WorldDataError(f"the {sensing_name} sensing model needs every camera mode's physical setting "
                                 f"(assets/m100/params.toml [camera_modes]); this world's modes lack one: use "
                                 f"{_viewless()}")
        from scmp_sim.world.camera_sensing import camera_views  # numba: only for the camera sensing model

        try:
            views = camera_views(gmap, world.region_centres, camera_risk, load_sensing())
        except CameraModeError as e:
            raise WorldDataError(str(e)) from None
        if sensing_entry.capabilities.draws:
            # the detector's measured rates (its sensing table beside the shipped weights; a stale
            # table is one line naming the command that regenerates it)
            from scmp_sim.world.camera_sensing import detection_probabilities  # numba: as above

            rated = detection_probabilities(views.views, gmap, world.region_centres, camera_risk, load_sensing(),
                                            load_table())
            views = replace(views, views=rated)
        world = replace(world, views=views.views)
    via_v = m.get("reference_via", [])
    if not all(len(c) == 3 for c in via_v):
        raise WorldDataError("mission.reference_via must be a list of [x, y, z] cells")
    mission = Mission(world, budget, camera, tuple(tuple(int(v) for v in c) for c in via_v),
                      describe_only=bool(blocked), sensing=sensing_name)
    er = _num(m, "exploration_rate", 0.5, "mission")
    prior = prior_mask(np.random.default_rng(seed), world.n_regions, er)
    view_radius = _num(m, "view_radius", 3.0, "mission", lo=0.0)
    return Scenario(name, kind, source, description, mission, prior, view_radius, cell, speed, city, gmap, warnings,
                    model_name, camera_risk, build, blocked, noise_model=noise_entry.name, time_of_day=tod,
                    noise_build=noise_build, sensing_build=views)


def _viewless() -> str:
    """The sensing models that need no view table (what a world without a city can sense with)."""
    return ", ".join(e.name for e in SENSING_MODELS.entries() if not e.capabilities.needs_views)


def camera_model_config():
    """The camera model's planner modes: every params.toml [camera_modes] entry with a ws, in file
    order, nominal first (eq 8 admits modes with ws >= ws of nominal)."""
    modes = [CameraMode(n, m.ws) for n, m in load_camera_modes().items() if m.ws is not None]
    names = [m.name for m in modes]
    if "nominal" not in names:
        raise WorldDataError("assets/m100/params.toml [camera_modes] has no 'nominal' mode with a ws")
    return CameraConfig(tuple(modes), names.index("nominal"))


def camera_risk_of(camera, risk_t: dict, required: bool = True):
    """The camera model (physical modes in the planner's order, privacy constants with the
    world's [risk] overrides); a planner mode without a physical setting is a one-line error."""
    modes = load_camera_modes()
    names = tuple(m.name for m in camera.modes)
    missing = [n for n in names if n not in modes]
    if missing and not required:
        return None
    if missing:
        raise WorldDataError(f"camera mode(s) {', '.join(missing)} have no physical setting in assets/m100/params.toml "
                             f"[camera_modes] (known: {', '.join(modes)})")
    try:
        privacy = load_privacy().replace({k: v for k, v in risk_t.items() if k != "model"}, "risk")
    except CameraModeError as e:
        raise WorldDataError(str(e)) from None
    check_presence(privacy.presence, "risk.presence" if "presence" in risk_t else "assets/m100/params.toml "
                   "[privacy] presence")
    return CameraRisk(names, tuple(modes[n] for n in names), privacy)
