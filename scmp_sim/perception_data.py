"""Simulator-generated training data for the YOLO building detector (issue 'Perception').

Worlds in, a YOLO dataset out: random UAV camera poses over each world, rendered with PyBullet's
TinyRenderer through :class:`~scmp_sim.sim.scene.CityScene`, one box per visible building taken
from the segmentation mask, and domain randomisation so that a detector learns buildings rather
than one palette.

Classes (ids 0..3, :data:`CLASSES`): ``sparse`` (houses), ``medium`` (duplexes), ``dense``
(apartments), ``commercial`` (:attr:`BuildingClass.OBSTACLE`: commercial, industrial, anything
non-residential). Ignored buildings (sheds, garages, slivers) are never labelled: they are drawn
as clutter (like trees and flat ground patches), so the detector sees them as background.

Sources (``sources`` of :func:`generate_dataset`; see :func:`load_source`):

* ``"synthetic:<seed>"``: ``synthetic_city(seed, (600, 600))`` (:data:`SYNTHETIC_SIZE_M`);
* ``"mixed:<seed>"``: that synthetic city with shares of its houses re-classed
  (:func:`mix_classes`, :data:`MIXED_SHARES`): class balancing, every class at every size;
* ``"random:<seed>"``: the paper's random 10x10x10 voxel world,
  ``grid_city(random_world(default_rng(seed), (10, 10, 10), 0.3, 0.1).world)`` (one 10 m box
  per occupied voxel; ``random:0`` is the ``random-10`` world);
* anything :func:`~scmp_sim.world.scenario.load_scenario` loads: a world name under
  ``worlds/`` (``"portland-gateway-100"``) or a world file path, with the data directory of
  :func:`data_dir_default` (``$SCMP_DATA_DIR``, else ``<repo>/../shared/data``);
* a :class:`~scmp_sim.world.city.City` object (tests, hand-made scenes).

Default sources keep training and held-out evaluation worlds apart: train
:data:`DEFAULT_TRAIN_SOURCES` (``mixed:0..19``, the class-mixed synthetic cities, and
``random:0..1``), val
:data:`DEFAULT_VAL_WORLD` (``portland-gateway-100``, real OSM buildings) when its data files
are there, else :data:`FALLBACK_VAL_SOURCES` (``synthetic:100..104``), with a warning and a note
in the stats saying so (:func:`default_sources`).

One image (all of it a pure function of (seed, split, image number) and the source; the
appearance draws may take their own ``appearance_seed``):

* Source: image ``i`` comes from ``sources[i % len(sources)]`` (round robin); the images of one
  source are rendered together on one :class:`CityScene` (scene loads cost 0.1-0.7 s).
* Pose (:class:`PoseRanges`): camera position uniform over the city's building extent
  (``city.bounds()``), altitude 20-120 m above the ground but at least ``clearance_m`` (8 m)
  above every roof within 15 m; gimbal pitch uniform in [-90, -30] deg; heading uniform; square
  image ``image_size`` px with a horizontal FOV uniform in [70, 92] deg (the Z3's wide end is
  92). Rotation ``gimbal_rotation(pitch, heading)`` (optical x right, y down, z forward -> ENU).
* Appearance (:func:`randomise_appearance`): every building's visual re-coloured from its
  class's roof palettes (:data:`CLASS_PALETTES`; disjoint hue families: houses warm clay, brick
  and brown; medium density blue slate and navy; apartments teal; commercial the achromatic
  whites, greys and tar black of flat roofs) with per-building lightness and chroma variation;
  ``cross_class`` (default 0) draws a share from all palettes. The class is meant to be
  inferable from what the camera sees on any world: size and height do not carry it on real
  ones (on Portland the building=yes 'commercial' buildings and the small 'apartments' duplexes
  are house-sized), so the roof does, as roof type and material do in aerial imagery. Sheds
  and garages (ignored buildings, never labelled) take house roofs, as they do next to houses
  (any roof colour would give small blue / teal / grey boxes, i.e. false medium, dense and
  commercial detections). Ground: grass greens, dry grass,
  soil, asphalt or concrete greys; trees, ground patches and sheds re-coloured too; light
  direction azimuth uniform, elevation 25-85 deg. No cast shadows: TinyRenderer's shadow map
  only adds a straight-edged dark band over the ground at these scales (``shadow_prob``, default
  0). Only bodies whose bounding sphere meets the view frustum are re-coloured
  (:meth:`SourceScene.in_view`: about half the PyBullet calls; the colours are drawn for all, so
  the image does not depend on it).
* Post-processing (:func:`postprocess`): sky gradient where nothing was hit, optional depth haze,
  a smooth illumination field, white balance, brightness and contrast jitter, Gaussian blur
  (half the images), Gaussian noise, and the JPEG encoding itself at quality 40-95.
* Labels (:func:`boxes_from_segmentation`, :class:`LabelRule`): for each building index in the
  segmentation mask, the tight pixel box of its visible pixels (walls included in oblique
  views; a box cut by the image border is kept, ``truncated`` in the sidecar). Dropped: fewer
  than ``min_pixels`` (400, a 20 x 20 px patch) visible pixels, or visible pixels under
  ``min_fill`` (30 %) of the box area (slivers, diagonal strips, buildings split by an
  occluder). A building that an occluder hides leaves no pixels and no box. The 400 px floor
  is the same for every split. Under it a house is a few pixels of colour (in the oblique views
  most of a frame's buildings, far away), which a detector of this size does not find reliably:
  with a 256 px floor a detector part-trained on these frames missed (IoU < 0.5) 43 % of the
  Portland boxes of 256-400 px, 10 % of those of 400-800 px and under 2 % of larger ones. 400 px
  is a 13 m house about 100 m away seen from 45 m up, beyond the planner's view radius (3 cells,
  30 m); DetectorPerception cuts at 150 m. The buildings the rule drops but that show at least
  ``ignore_min_pixels`` (16) pixels are written as ignore regions (don't-care boxes): without
  them training calls a 390 px house background and a 400 px one a house, which made the
  detector hesitate on every house near the floor (recall 0.72 on Portland boxes of 400-600 px,
  0.96-0.98 above), and the evaluation called a detection of a real, visible house a false alarm.

Layout written under ``out_dir`` (YOLO / Ultralytics):

* ``images/<split>/00000.jpg`` and ``labels/<split>/00000.txt`` (``cls cx cy w h``, normalised
  to [0, 1], one line per box; empty file for an image without boxes);
* ``dataset.yaml``: ``path`` (absolute), one entry per split present under ``images/``
  (``train: images/train``, ``val: images/val``, ...), ``nc: 4``, ``names``; a second call for
  another split into the same ``out_dir`` merges it; a call for a split already there replaces
  that split's files;
* ``ignore/<split>/00000.txt``: the image's ignore regions in the label format (classed
  buildings visible but under the rule: :class:`LabelRule`); YOLO tools that do not know the
  folder skip it, :class:`perception.data.YoloDataset` reads it (training does not call them
  background, evaluation counts a detection on one neither way);
* ``<split>.json`` sidecar: settings, sources, and per image its file, source, camera pose
  (position, 3x3 rotation optical -> ENU, altitude, pitch, heading), intrinsics, appearance
  draws, and per box class, building index into the source city's ``buildings``, source id,
  pixel box ``[x0, y0, x1, y1]`` (inclusive), visible pixels, YOLO numbers; and its ignore
  regions (class, building, pixel box, visible pixels).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .world.city import BuildingClass, City, WorldDataError

#: Detector classes, in class-id order.
CLASSES: tuple[str, ...] = ("sparse", "medium", "dense", "commercial")
#: BuildingClass -> class id (ignored buildings have none: never labelled).
CLASS_ID: dict[BuildingClass, int] = {
    BuildingClass.SPARSE: 0, BuildingClass.MEDIUM: 1, BuildingClass.DENSE: 2, BuildingClass.OBSTACLE: 3}

#: Size of the synthetic cities of "synthetic:<seed>" sources (east, north) m.
SYNTHETIC_SIZE_M = (600.0, 600.0)
#: The random voxel worlds of "random:<seed>" sources: the paper's Section V.B worlds.
RANDOM_SHAPE = (10, 10, 10)
RANDOM_CELL_M = 10.0
RANDOM_OBSTACLE_DENSITY = 0.3
RANDOM_PRIVATE_DENSITY = 0.1

#: Training worlds: class-mixed synthetic cities 0..19 (see :data:`MIXED_SHARES`) and two random
#: voxel worlds (every class there is the same 10 m cube: only the roof tells the class).
DEFAULT_TRAIN_SOURCES: tuple[str, ...] = (tuple(f"mixed:{i}" for i in range(20))
                                          + tuple(f"random:{i}" for i in range(2)))
#: "mixed:<seed>": the synthetic city of that seed with these shares of its houses (sparse)
#: re-classed, drawn per building from a seeded generator: medium 20 %, dense 10 %, commercial
#: 15 %. Class balancing, and every class at every size: in the synthetic generator the class
#: follows from size (houses ~120 m2, apartments and shops 400-900 m2), in real cities it does
#: not (Portland's building=yes 'commercial' and small 'apartments' are house-sized), so a
#: detector trained on the plain synthetic cities learns size, not the class's roof.
MIXED_SHARES: dict[BuildingClass, float] = {BuildingClass.MEDIUM: 0.20, BuildingClass.DENSE: 0.10,
                                            BuildingClass.OBSTACLE: 0.15}
#: Held-out evaluation world: real OSM buildings of Portland (needs the data directory).
DEFAULT_VAL_WORLD = "portland-gateway-100"
#: Held-out worlds when the Portland data is absent: synthetic cities no training default uses.
FALLBACK_VAL_SOURCES: tuple[str, ...] = tuple(f"synthetic:{i}" for i in range(100, 105))

REPO = Path(__file__).resolve().parents[1]


# --- settings ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class LabelRule:
    """Which visible buildings get a box: at least ``min_pixels`` visible pixels, and visible
    pixels at least ``min_fill`` of the tight box's area (see the module docstring for why 400).
    A classed building that fails the rule but shows at least ``ignore_min_pixels`` pixels is an
    ignore region ("don't care", as KITTI's DontCare or COCO's crowd boxes): it is really there,
    so a detection on it is neither a hit nor a false alarm, and training does not teach the
    model to call it background."""

    min_pixels: int = 400
    min_fill: float = 0.3
    ignore_min_pixels: int = 16


@dataclass(frozen=True)
class PoseRanges:
    """Camera pose draws (uniform ranges): altitude above ground (m), gimbal pitch (deg, -90
    straight down), horizontal FOV (deg); the camera stays ``clearance_m`` above every roof
    within ``clearance_radius_m``."""

    altitude_m: tuple[float, float] = (20.0, 120.0)
    pitch_deg: tuple[float, float] = (-90.0, -30.0)
    hfov_deg: tuple[float, float] = (70.0, 92.0)
    clearance_m: float = 8.0
    clearance_radius_m: float = 15.0


@dataclass(frozen=True)
class Appearance:
    """Domain-randomisation knobs. ``randomise=False``: the simulator's default colours (clutter
    in fixed greens and greys), fixed light, no post-processing but the JPEG encoding (quality
    ``jpeg_quality[1]``)."""

    randomise: bool = True
    cross_class: float = 0.0           # share of buildings coloured from all palettes (class not inferable)
    shadow_prob: float = 0.0           # TinyRenderer shadow maps only add a straight-edged band artefact
    light_elevation_deg: tuple[float, float] = (25.0, 85.0)
    blur_prob: float = 0.5
    blur_sigma: tuple[float, float] = (0.3, 1.3)
    noise_sigma: tuple[float, float] = (0.0, 7.0)
    brightness: tuple[float, float] = (-25.0, 25.0)
    contrast: tuple[float, float] = (0.75, 1.25)
    haze_prob: float = 0.5
    jpeg_quality: tuple[int, int] = (40, 95)
    trees_per_ha: float = 4.0          # clutter placed once per source scene
    patches_per_ha: float = 1.5


# --- sources ----------------------------------------------------------------------------------

def data_dir_default(explicit: str | Path | None = None) -> Path:
    """The data directory: ``explicit``, else ``$SCMP_DATA_DIR``, else ``<repo>/../shared/data``."""
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get("SCMP_DATA_DIR")
    return Path(env) if env else REPO.parent / "shared" / "data"


def _world_data_present(world: str, ddir: Path) -> bool:
    """Whether every data file a world file names exists under ``ddir``."""
    from .world.scenario import resolve_world, tomllib
    try:
        doc = tomllib.loads(resolve_world(world).read_text())
    except (OSError, ValueError, WorldDataError):
        return False
    files = doc.get("source", {}).get("files", [])
    return all((ddir / f).is_file() for f in files)


def default_sources(split: str, data_dir: str | Path | None = None) -> tuple[list[str], str]:
    """(sources, note) for a split: 'train' -> :data:`DEFAULT_TRAIN_SOURCES`; any other split
    -> [:data:`DEFAULT_VAL_WORLD`] if its data files are present, else
    :data:`FALLBACK_VAL_SOURCES`, the note saying so (also warned)."""
    if split == "train":
        return list(DEFAULT_TRAIN_SOURCES), ""
    ddir = data_dir_default(data_dir)
    if _world_data_present(DEFAULT_VAL_WORLD, ddir):
        return [DEFAULT_VAL_WORLD], ""
    note = (f"{DEFAULT_VAL_WORLD} data not under {ddir}: held-out split {split!r} uses "
            f"{', '.join(FALLBACK_VAL_SOURCES)} instead")
    warnings.warn(note)
    return list(FALLBACK_VAL_SOURCES), note


@dataclass(frozen=True, eq=False)
class Source:
    """A loaded world spec: ``spec`` as given (or 'city:<name>'), the City."""

    spec: str
    city: City


def _seed_of(spec: str, arg: str) -> int:
    try:
        return int(arg)
    except ValueError:
        raise WorldDataError(f"source {spec!r}: the seed must be an integer") from None


def load_source(spec: str | City, data_dir: str | Path | None = None) -> Source:
    """A source spec (see the module docstring) -> :class:`Source`. Raises WorldDataError."""
    if isinstance(spec, City):
        return Source(f"city:{spec.name}", spec)
    s = str(spec).strip()
    kind, sep, arg = s.partition(":")
    if sep and kind in ("synthetic", "mixed"):
        from .world.synthetic import synthetic_city
        city = synthetic_city(_seed_of(s, arg), SYNTHETIC_SIZE_M)
        if kind == "mixed":
            city = mix_classes(city, _seed_of(s, arg))
    elif sep and kind == "random":
        from planner.generate import random_world

        from .world.mesh import grid_city
        world = random_world(np.random.default_rng(_seed_of(s, arg)), RANDOM_SHAPE,
                             RANDOM_OBSTACLE_DENSITY, RANDOM_PRIVATE_DENSITY).world
        city = grid_city(world, RANDOM_CELL_M)
    else:
        from .world.scenario import load_scenario
        sc = load_scenario(s, data_dir_default(data_dir))
        if sc.city is not None:
            city = sc.city
        else:
            from .world.mesh import grid_city
            city = grid_city(sc.mission.world, sc.cell_size)
    if not city.modelled():
        raise WorldDataError(f"source {s!r}: no buildings to render")
    return Source(s, city)


def mix_classes(city: City, seed: int, shares: dict[BuildingClass, float] | None = None) -> City:
    """``city`` with shares of its SPARSE buildings re-classed (:data:`MIXED_SHARES`), one
    uniform draw per building from ``default_rng([seed, 0x3173])``; the rest unchanged."""
    shares = MIXED_SHARES if shares is None else shares
    rng = np.random.default_rng([int(seed), 0x3173])
    cum = np.cumsum([float(v) for v in shares.values()])
    if cum.size and cum[-1] > 1.0:
        raise ValueError(f"mix_classes: shares sum to {cum[-1]:g} > 1")
    targets = list(shares)
    out = []
    for b, u in zip(city.buildings, rng.random(len(city.buildings))):
        if b.cls is BuildingClass.SPARSE:
            k = int(np.searchsorted(cum, u, side="right"))
            if k < len(targets):
                b = replace(b, cls=targets[k])
        out.append(b)
    return replace(city, name=f"{city.name}-mixed", buildings=tuple(out))


# --- camera poses -----------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CameraPose:
    """position: camera centre ENU m; rotation: optical (x right, y down, z forward) -> ENU."""

    position: np.ndarray
    rotation: np.ndarray
    intrinsics: object            # scmp_sim.vehicle.CameraIntrinsics
    altitude_m: float
    pitch_deg: float
    heading_deg: float

    def to_json(self) -> dict:
        k = self.intrinsics
        return {"position": [round(float(x), 6) for x in self.position],
                "rotation": [[round(float(x), 9) for x in row] for row in self.rotation],
                "altitude_m": round(self.altitude_m, 6), "pitch_deg": round(self.pitch_deg, 6),
                "heading_deg": round(self.heading_deg, 6),
                "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx,
                               "cy": k.cy, "hfov_deg": k.hfov_deg, "near": k.near, "far": k.far}}


def camera_pose(position, pitch_deg: float, heading_deg: float, image_size: int, hfov_deg: float,
                altitude_m: float | None = None, params=None) -> CameraPose:
    """The pose of a camera at ``position`` (ENU) with gimbal pitch (deg, -90 down) and heading
    (deg, ENU yaw: 0 east, 90 north) on a level body, square ``image_size`` px, ``hfov_deg``."""
    from .sim.camera import camera_intrinsics
    from .sim.gimbal import gimbal_rotation
    pos = np.asarray(position, dtype=float).reshape(3)
    rot = gimbal_rotation(math.radians(pitch_deg), math.radians(heading_deg))
    k = camera_intrinsics(params, (int(image_size), int(image_size)), hfov_deg=float(hfov_deg))
    return CameraPose(pos, rot, k, float(pos[2] if altitude_m is None else altitude_m), float(pitch_deg),
                      float(heading_deg))


# --- the scene of one source ------------------------------------------------------------------

def _flat_mesh(v: np.ndarray, f: np.ndarray):
    """Vertices, indices and normals for PyBullet with one normal per face (flat shading)."""
    tri = v[f]                                     # (m, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(ln > 1e-12, n / np.maximum(ln, 1e-12), (0.0, 0.0, 1.0))
    return (tri.reshape(-1, 3).tolist(), list(range(3 * len(f))), np.repeat(n, 3, axis=0).tolist())


class SourceScene:
    """One source's city in PyBullet: a :class:`CityScene` (own physics client, TinyRenderer
    render client) plus clutter bodies in the render client (sheds = the city's ignored
    buildings, trees, flat ground patches; placed once from a seed of the spec), which the
    segmentation reports as sky / none and so are never labelled. Close it (or use ``with``)."""

    def __init__(self, source: Source, cache_dir: str | Path | None = None, appearance: Appearance = Appearance()):
        import pybullet as p
        from shapely.strtree import STRtree

        from .sim.scene import CityScene
        from .world.mesh import build_meshes

        self.source = source
        self.city = city = source.city
        t0 = time.perf_counter()
        self.client = p.connect(p.DIRECT)
        try:
            meshes = build_meshes(city, Path(cache_dir) if cache_dir is not None else None)
            self.scene = CityScene(city, meshes, self.client, render_kind="tiny", uav_visual=False)
            self.render_client = self.scene.render_world("tiny").client
            bodies = self.scene.building_bodies("tiny")
            self.indices = np.array(sorted(bodies), dtype=np.int64)
            self.uids = [bodies[int(i)] for i in self.indices]
            self.class_ids = np.array([CLASS_ID[city.buildings[i].cls] for i in self.indices], dtype=np.int64)
            mod = [city.buildings[i] for i in self.indices]
            self._tree = STRtree([b.footprint for b in mod])
            self._tops = np.array([b.base + b.height for b in mod])
            fb = np.array([b.footprint.bounds for b in mod], dtype=float).reshape(-1, 4)
            lo = np.c_[fb[:, :2], [b.base for b in mod]]
            hi = np.c_[fb[:, 2:], self._tops]
            self.building_spheres = ((lo + hi) / 2, np.linalg.norm(hi - lo, axis=1) / 2)
            self.bounds = city.bounds()
            self.clutter: list[tuple[int, str]] = []      # (body uid, kind)
            self._clutter_spheres: list[tuple[tuple[float, float, float], float]] = []
            self._add_clutter(appearance)
            self.clutter_spheres = (np.array([c for c, _ in self._clutter_spheres], dtype=float).reshape(-1, 3),
                                    np.array([r for _, r in self._clutter_spheres], dtype=float))
        except BaseException:
            self.close()
            raise
        self.load_s = time.perf_counter() - t0

    # clutter ----------------------------------------------------------------------------------
    def _add_clutter(self, app: Appearance) -> None:
        import pybullet as p
        import shapely
        import trimesh

        from .world.mesh import building_mesh

        c = self.render_client
        for b in self.city.buildings:                   # sheds / garages: the ignored buildings
            if b.cls is not BuildingClass.IGNORED:
                continue
            try:
                m = building_mesh(replace(b, cls=BuildingClass.OBSTACLE))
            except (ValueError, WorldDataError):
                continue
            mv = np.asarray(m.vertices, float)
            v, idx, n = _flat_mesh(mv, np.asarray(m.faces, np.int64))
            vs = p.createVisualShape(p.GEOM_MESH, vertices=v, indices=idx, normals=n, physicsClientId=c)
            if vs >= 0:
                self.clutter.append((p.createMultiBody(0, -1, vs, [0, 0, 0], physicsClientId=c), "shed"))
                lo, hi = mv.min(axis=0), mv.max(axis=0)
                self._clutter_spheres.append((tuple((lo + hi) / 2), float(np.linalg.norm(hi - lo) / 2)))
        rng = np.random.default_rng([zlib.crc32(self.source.spec.encode()), 0xC1])
        x0, y0, x1, y1 = self.bounds
        x0, y0, x1, y1 = x0 - 30, y0 - 30, x1 + 30, y1 + 30
        ha = (x1 - x0) * (y1 - y0) / 1e4
        sphere = trimesh.creation.icosphere(subdivisions=1)
        sv = np.asarray(sphere.vertices, float)
        sf = np.asarray(sphere.faces, np.int64)
        n_trees = min(600, round(app.trees_per_ha * ha))
        placed = 0
        for _ in range(4 * n_trees):
            if placed >= n_trees:
                break
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            r = rng.uniform(1.8, 5.0)
            if len(self._tree.query(shapely.Point(x, y), predicate="dwithin", distance=r + 0.5)):
                continue
            centre = (x, y, r + rng.uniform(0.5, 3.0))
            v = sv * np.array([r, r, r * rng.uniform(0.7, 1.1)]) + centre
            vv, idx, n = _flat_mesh(v, sf)
            vs = p.createVisualShape(p.GEOM_MESH, vertices=vv, indices=idx, normals=n, physicsClientId=c)
            if vs >= 0:
                self.clutter.append((p.createMultiBody(0, -1, vs, [0, 0, 0], physicsClientId=c), "tree"))
                self._clutter_spheres.append((centre, r * 1.05))
                placed += 1
        n_patches = min(200, round(app.patches_per_ha * ha))
        for k in range(n_patches):
            hx, hy = rng.uniform(4, 30), rng.uniform(4, 30)
            vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[hx, hy, 0.01], physicsClientId=c)
            q = p.getQuaternionFromEuler([0, 0, rng.uniform(0, math.pi)])
            z = 0.005 + 0.004 * (k % 8)                   # distinct layers: no z-fighting between patches
            centre = (rng.uniform(x0, x1), rng.uniform(y0, y1), z)
            body = p.createMultiBody(0, -1, vs, list(centre), q, physicsClientId=c)
            p.changeVisualShape(body, -1, specularColor=[0, 0, 0], physicsClientId=c)
            self.clutter.append((body, "patch"))
            self._clutter_spheres.append((centre, math.hypot(hx, hy) + 0.1))

    # view culling -------------------------------------------------------------------------
    @staticmethod
    def _in_frustum(centres: np.ndarray, radii: np.ndarray, pose: CameraPose, margin: float = 1.0) -> np.ndarray:
        """Conservative: False only for bounding spheres wholly outside the view frustum."""
        if len(radii) == 0:
            return np.zeros(0, dtype=bool)
        k = pose.intrinsics
        q = (centres - pose.position) @ pose.rotation       # optical frame
        r = radii + margin
        ok = (q[:, 2] > k.near - r) & (q[:, 2] < k.far + r)
        for a, f, cc, size in ((0, k.fx, k.cx, k.width), (1, k.fy, k.cy, k.height)):
            ok &= (f * q[:, a] + cc * q[:, 2]) / math.hypot(f, cc) > -r                  # u (v) >= 0
            ok &= ((size - cc) * q[:, 2] - f * q[:, a]) / math.hypot(f, size - cc) > -r  # u (v) <= size
        return ok

    def in_view(self, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
        """(buildings, clutter) masks, in ``indices`` / ``clutter`` order, of what may be seen from
        ``pose`` (bounding spheres against the view frustum: never misses a visible body)."""
        return (self._in_frustum(*self.building_spheres, pose), self._in_frustum(*self.clutter_spheres, pose))

    # poses --------------------------------------------------------------------------------
    def max_top_near(self, x: float, y: float, radius: float) -> float:
        """Highest roof (base + height, m) of a building within ``radius`` m of (x, y); 0 if none."""
        import shapely
        cand = self._tree.query(shapely.Point(float(x), float(y)), predicate="dwithin", distance=float(radius))
        return float(self._tops[cand].max()) if len(cand) else 0.0

    def sample_pose(self, rng: np.random.Generator, image_size: int, ranges: PoseRanges = PoseRanges(),
                    params=None) -> CameraPose:
        """A random camera pose over the city (see :class:`PoseRanges`)."""
        x0, y0, x1, y1 = self.bounds
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        alt = rng.uniform(*ranges.altitude_m)
        pitch = rng.uniform(*ranges.pitch_deg)
        heading = rng.uniform(0.0, 360.0)
        hfov = rng.uniform(*ranges.hfov_deg)
        alt = max(alt, self.max_top_near(x, y, ranges.clearance_radius_m) + ranges.clearance_m)
        return camera_pose((x, y, alt), pitch, heading, image_size, hfov, alt, params)

    def close(self) -> None:
        import pybullet as p
        sc = getattr(self, "scene", None)
        if sc is not None:
            sc.close()
        if getattr(self, "client", None) is not None:
            try:
                p.disconnect(self.client)
            except p.error:
                pass
            self.client = None

    def __enter__(self) -> SourceScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- appearance -------------------------------------------------------------------------------

#: Roof / surface palettes: name -> (RGB 0..1, per-channel standard deviation).
PALETTES: dict[str, tuple[tuple[float, float, float], float]] = {
    # houses (sparse): warm clay / brick / brown shingle
    "terracotta": ((0.66, 0.31, 0.21), 0.05),
    "brick": ((0.55, 0.21, 0.17), 0.05),
    "brown": ((0.47, 0.28, 0.19), 0.04),
    # duplexes, terraces (medium): blue slate / painted blue metal
    "slate_blue": ((0.30, 0.39, 0.60), 0.05),
    "navy": ((0.20, 0.27, 0.50), 0.04),
    # apartments (dense): teal / verdigris membrane
    "teal": ((0.22, 0.52, 0.52), 0.05),
    "aqua_grey": ((0.38, 0.60, 0.62), 0.05),
    # commercial / industrial: achromatic flat roofs (white membrane, gravel greys, tar)
    "white": ((0.86, 0.86, 0.84), 0.05),
    "light_grey": ((0.66, 0.66, 0.65), 0.06),
    "asphalt_grey": ((0.42, 0.42, 0.43), 0.06),
    "tar_black": ((0.15, 0.15, 0.16), 0.03),
}
#: Per class id: palette mixture weights. The families are disjoint in hue (warm / blue / teal /
#: achromatic), with lightness and chroma varying within each, so that the class is inferable
#: from the roof on any world, also where the class does not follow from size (on Portland a
#: building=yes 'commercial' is house-sized, and a small 'apartments' duplex too).
CLASS_PALETTES: dict[int, dict[str, float]] = {
    0: {"terracotta": 1.0, "brick": 1.0, "brown": 1.0},
    1: {"slate_blue": 1.5, "navy": 1.0},
    2: {"teal": 1.5, "aqua_grey": 1.0},
    3: {"white": 1.0, "light_grey": 1.0, "asphalt_grey": 1.0, "tar_black": 0.7},
}
GROUND_PALETTES = {"grass": ((0.28, 0.42, 0.22), 0.05), "lush": ((0.20, 0.38, 0.16), 0.04),
                   "dry_grass": ((0.52, 0.50, 0.34), 0.05), "soil": ((0.45, 0.38, 0.28), 0.05),
                   "asphalt": ((0.33, 0.33, 0.34), 0.06), "concrete": ((0.58, 0.57, 0.55), 0.06)}
TREE_PALETTES = {"green": ((0.18, 0.32, 0.14), 0.04), "light": ((0.28, 0.42, 0.18), 0.04),
                 "dark": ((0.11, 0.20, 0.10), 0.03), "autumn": ((0.48, 0.36, 0.16), 0.06)}
_TREE_W = {"green": 4, "light": 2, "dark": 3, "autumn": 0.6}


def _draw(rng: np.random.Generator, palettes: dict, weights: Sequence[dict[str, float] | None]) -> np.ndarray:
    """RGB (n, 3) in [0.03, 0.97], one per entry of ``weights``: a palette drawn from that
    mixture (None: all palettes alike), its colour times a log-normal lightness (sd 0.12) plus
    noise of the palette's sd, mostly common to the three channels (greys stay grey)."""
    names = list(palettes)
    base = np.array([palettes[k][0] for k in names], dtype=float)
    sd = np.array([palettes[k][1] for k in names], dtype=float)
    rows = {}
    w = np.empty((len(weights), len(names)))
    for j, wt in enumerate(weights):
        key = id(wt)
        if key not in rows:
            r = np.array([1.0] * len(names) if wt is None else [float(wt.get(k, 0.0)) for k in names])
            rows[key] = np.cumsum(r / r.sum())
        w[j] = rows[key]
    n = len(weights)
    pick = np.minimum((rng.random(n)[:, None] > w).sum(axis=1), len(names) - 1)
    grey = rng.normal(0.0, 1.0, (n, 1)) + rng.normal(0.0, 0.35, (n, 3))    # mostly lightness, a little chroma
    rgb = base[pick] * rng.lognormal(0.0, 0.12, n)[:, None] + grey * sd[pick][:, None]
    return np.clip(rgb, 0.03, 0.97)


def randomise_appearance(src: SourceScene, rng: np.random.Generator, app: Appearance = Appearance(),
                         pose: CameraPose | None = None) -> dict:
    """Re-colour the render client of ``src`` (buildings, ground, clutter) and draw the light;
    returns the draws ({'light_direction', 'shadow'}). With ``app.randomise`` False: the
    simulator's default colours and light. ``pose``: re-colour only what may be seen from it
    (:meth:`SourceScene.in_view`; the draws are made for every body all the same, so the image
    is the same as with all re-coloured, at a fraction of the PyBullet calls)."""
    import pybullet as p

    from .sim.scene import GROUND_RGBA
    from .world.mesh import building_colour

    c_id = src.render_client
    seen_b, seen_c = src.in_view(pose) if pose is not None else (
        np.ones(len(src.indices), bool), np.ones(len(src.clutter), bool))
    if not app.randomise:
        src.scene.set_building_colours({int(i): building_colour(src.city.buildings[i].cls, src.city.buildings[i].height) / 255.0
                                        for i in src.indices})
        src.scene.set_ground_colour(GROUND_RGBA)
        plain = {"tree": [0.2, 0.35, 0.15, 1.0], "patch": [0.45, 0.45, 0.45, 1.0], "shed": [0.75, 0.75, 0.72, 1.0]}
        for uid, kind in src.clutter:
            p.changeVisualShape(uid, -1, rgbaColor=plain[kind], physicsClientId=c_id)
        return {"light_direction": [0.4, -0.5, 1.0], "shadow": False}
    tint = rng.normal(1.0, 0.02, 3)                          # a per-image palette cast
    cross = rng.random(len(src.indices)) < app.cross_class
    rgb = _draw(rng, PALETTES, [None if x else CLASS_PALETTES[k] for k, x in zip(src.class_ids.tolist(), cross)])
    rgb = np.clip(rgb * tint, 0.0, 1.0)
    for k in np.flatnonzero(seen_b).tolist():
        p.changeVisualShape(src.uids[k], -1, rgbaColor=[*rgb[k].tolist(), 1.0], physicsClientId=c_id)
    g = _draw(rng, GROUND_PALETTES, [None])[0]
    src.scene.set_ground_colour(np.clip(g * tint, 0, 1).tolist() + [1.0])
    if src.clutter:
        shed_w = [CLASS_PALETTES[0]] * len(src.clutter)   # sheds and garages: house roofs (never labelled)
        trees = _draw(rng, TREE_PALETTES, [_TREE_W] * len(src.clutter))
        patches = _draw(rng, GROUND_PALETTES, [None] * len(src.clutter))
        sheds = _draw(rng, PALETTES, shed_w)
        kinds = np.array([kind for _, kind in src.clutter])
        cols = np.where((kinds == "tree")[:, None], trees, np.where((kinds == "patch")[:, None], patches, sheds))
        cols = np.clip(cols * tint, 0, 1).tolist()
        for k in np.flatnonzero(seen_c).tolist():
            p.changeVisualShape(src.clutter[k][0], -1, rgbaColor=[*cols[k], 1.0], physicsClientId=c_id)
    az = rng.uniform(0.0, 2 * math.pi)
    el = math.radians(rng.uniform(*app.light_elevation_deg))
    light = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    return {"light_direction": [round(x, 6) for x in light], "shadow": bool(rng.random() < app.shadow_prob)}


def _smooth_field(rng: np.random.Generator, h: int, w: int, cells: int = 6) -> np.ndarray:
    import cv2
    small = rng.normal(0.0, 1.0, (cells, cells)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def postprocess(rgb: np.ndarray, sky: np.ndarray, depth: np.ndarray, rng: np.random.Generator,
                app: Appearance = Appearance()) -> tuple[np.ndarray, dict]:
    """Camera-like degradation of a rendered RGB image (see the module docstring); ``sky``: the
    pixels where nothing was hit, ``depth``: metres along the optical axis. Returns (uint8 RGB,
    the draws); the JPEG quality is drawn here too (``'jpeg_quality'``)."""
    import cv2

    h, w = rgb.shape[:2]
    if not app.randomise:
        return rgb, {"jpeg_quality": int(app.jpeg_quality[1])}
    img = rgb.astype(np.float32)
    top = np.clip(np.array([0.45, 0.62, 0.86]) + rng.normal(0, 0.05, 3), 0, 1) * 255
    hor = np.clip(np.array([0.82, 0.86, 0.90]) + rng.normal(0, 0.04, 3), 0, 1) * 255
    if sky.any():
        t = (np.arange(h, dtype=np.float32) / max(h - 1, 1))[:, None, None]
        grad = top[None, None, :] * (1 - t) + hor[None, None, :] * t
        img = np.where(sky[..., None], np.broadcast_to(grad, img.shape), img)
    meta: dict = {}
    if rng.random() < app.haze_prob:
        length = rng.uniform(1000.0, 4000.0)
        d = np.where(np.isfinite(depth), depth, 1e9).astype(np.float32)
        f = (1.0 - np.exp(-d / length))[..., None] * (~sky)[..., None]
        img = img * (1 - f) + hor[None, None, :] * f
        meta["haze_m"] = round(float(length), 3)
    amp = rng.uniform(0.0, 0.12)
    img = img * (1.0 + amp * _smooth_field(rng, h, w))[..., None]
    gains = rng.normal(1.0, 0.03, 3)                         # white balance
    contrast = rng.uniform(*app.contrast)
    bright = rng.uniform(*app.brightness)
    mean = img.mean()
    img = (img * gains[None, None, :] - mean) * contrast + mean + bright
    if rng.random() < app.blur_prob:
        s = rng.uniform(*app.blur_sigma)
        img = cv2.GaussianBlur(img, (0, 0), s)
        meta["blur_sigma"] = round(float(s), 4)
    sigma = rng.uniform(*app.noise_sigma)
    img = img + rng.normal(0.0, sigma, img.shape).astype(np.float32)
    meta.update(contrast=round(float(contrast), 4), brightness=round(float(bright), 4),
                noise_sigma=round(float(sigma), 4), jpeg_quality=int(rng.integers(app.jpeg_quality[0], app.jpeg_quality[1] + 1)))
    return np.clip(img + 0.5, 0, 255).astype(np.uint8), meta


# --- labels -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Box:
    """One building's box: class id, building index, source id, tight pixel box [x0, x1] x
    [y0, y1] (inclusive pixel indices), visible pixel count."""

    cls: int
    building: int
    source_id: str
    x0: int
    y0: int
    x1: int
    y1: int
    pixels: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0 + 1

    @property
    def height(self) -> int:
        return self.y1 - self.y0 + 1

    @property
    def fill(self) -> float:
        return self.pixels / float(self.width * self.height)

    def yolo(self, image_w: int, image_h: int) -> tuple[float, float, float, float]:
        """(cx, cy, w, h) normalised: the box spans pixel edges x0 .. x1 + 1."""
        return ((self.x0 + self.x1 + 1) / 2 / image_w, (self.y0 + self.y1 + 1) / 2 / image_h,
                self.width / image_w, self.height / image_h)

    def truncated(self, image_w: int, image_h: int) -> bool:
        return self.x0 == 0 or self.y0 == 0 or self.x1 == image_w - 1 or self.y1 == image_h - 1


def boxes_from_segmentation(seg: np.ndarray, city: City, rule: LabelRule = LabelRule()) -> list[Box]:
    """One :class:`Box` per building index (>= 0) in ``seg`` (the CameraFrame convention) that
    passes ``rule``; class from ``city.buildings[i].cls`` (ignored buildings never get one).
    Sorted by building index."""
    return label_segmentation(seg, city, rule)[0]


def label_segmentation(seg: np.ndarray, city: City, rule: LabelRule = LabelRule()) -> tuple[list[Box], list[Box]]:
    """(boxes, ignore regions): the boxes of :func:`boxes_from_segmentation`, and a box per
    classed building that fails ``rule`` with at least ``rule.ignore_min_pixels`` visible pixels
    (too small or too occluded to label; see :class:`LabelRule`). Both sorted by building index."""
    seg = np.asarray(seg)
    w = seg.shape[1]
    flat = np.flatnonzero(seg.ravel() >= 0)
    if flat.size == 0:
        return [], []
    lab = seg.ravel()[flat]
    order = np.argsort(lab, kind="stable")
    lab, flat = lab[order], flat[order]
    rows, cols = flat // w, flat % w
    starts = np.r_[0, np.flatnonzero(np.diff(lab)) + 1]
    counts = np.diff(np.r_[starts, lab.size])
    x0, x1 = np.minimum.reduceat(cols, starts), np.maximum.reduceat(cols, starts)
    y0, y1 = np.minimum.reduceat(rows, starts), np.maximum.reduceat(rows, starts)
    out, ignored = [], []
    for k, i in enumerate(lab[starts].tolist()):
        b = city.buildings[i]
        cid = CLASS_ID.get(b.cls)
        if cid is None:
            continue
        n = int(counts[k])
        area = int((x1[k] - x0[k] + 1) * (y1[k] - y0[k] + 1))
        box = Box(cid, int(i), b.source_id, int(x0[k]), int(y0[k]), int(x1[k]), int(y1[k]), n)
        if n < rule.min_pixels or n < rule.min_fill * area:
            if n >= rule.ignore_min_pixels:
                ignored.append(box)
            continue
        out.append(box)
    return out, ignored


def yolo_lines(boxes: Iterable[Box], image_w: int, image_h: int) -> str:
    """The YOLO label file text: one 'cls cx cy w h' line per box."""
    return "".join(f"{b.cls} " + " ".join(f"{v:.6f}" for v in b.yolo(image_w, image_h)) + "\n" for b in boxes)


# --- one image --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Sample:
    """One rendered training image: RGB (uint8, before JPEG), boxes, pose, segmentation, draws,
    ignore regions (:func:`label_segmentation`)."""

    rgb: np.ndarray
    boxes: list[Box]
    pose: CameraPose
    segmentation: np.ndarray
    appearance: dict
    ignored: list[Box] = field(default_factory=list)


def render_sample(src: SourceScene, pose: CameraPose, rng: np.random.Generator | None = None,
                  rule: LabelRule = LabelRule(), app: Appearance = Appearance(), renderer=None) -> Sample:
    """Render one image of ``src`` at ``pose``: appearance drawn from ``rng`` (None or
    ``app.randomise`` False: the simulator's colours, no post-processing), boxes from the
    segmentation. The boxes depend on the pose only, never on the appearance draws."""
    from .sim.camera import Renderer, linearise_depth

    if rng is None:
        app = replace(app, randomise=False)
        rng = np.random.default_rng(0)
    draws = randomise_appearance(src, rng, app, pose)
    r = renderer or Renderer("tiny")
    r.light_direction = list(draws["light_direction"])
    r.shadow = bool(draws["shadow"])
    rgba, zbuf, seg_raw = r.render_raw(src.scene, pose.position, pose.rotation, pose.intrinsics)
    seg = src.scene.segmentation_to_buildings(seg_raw, "tiny")
    sky = zbuf >= 1.0
    depth = linearise_depth(zbuf, pose.intrinsics.near, pose.intrinsics.far)
    rgb, post = postprocess(np.ascontiguousarray(rgba[..., :3]), sky, depth, rng, app)
    draws.update(post)
    boxes, ignored = label_segmentation(seg, src.city, rule)
    return Sample(rgb, boxes, pose, seg, draws, ignored)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    import cv2
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


# --- dataset ----------------------------------------------------------------------------------

@dataclass
class DatasetStats:
    """What :func:`generate_dataset` wrote: images, boxes per class name, seconds (wall),
    images per source, images without boxes, scene-load seconds, notes (e.g. the fallback)."""

    split: str
    out_dir: str
    images: int
    boxes: dict[str, int]
    seconds: float
    sources: list[str] = field(default_factory=list)
    images_per_source: dict[str, int] = field(default_factory=dict)
    empty_images: int = 0
    scene_seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    ignore_regions: int = 0

    @property
    def total_boxes(self) -> int:
        return int(sum(self.boxes.values()))

    @property
    def images_per_second(self) -> float:
        return self.images / self.seconds if self.seconds > 0 else float("inf")

    def summary(self) -> str:
        per = ", ".join(f"{c} {self.boxes.get(c, 0)}" for c in CLASSES)
        lines = [(f"{self.split}: {self.images} images, {self.total_boxes} boxes ({per}), "
                  f"{self.ignore_regions} ignore regions, {self.empty_images} without boxes, {self.seconds:.1f} s ({self.images_per_second:.1f} images/s) "
                  f"-> {self.out_dir}")]
        return "\n".join(lines + [f"note: {n}" for n in self.notes])

    def to_json(self) -> dict:
        return {"split": self.split, "out_dir": self.out_dir, "images": self.images, "boxes": dict(self.boxes),
                "seconds": round(self.seconds, 3), "images_per_second": round(self.images_per_second, 3),
                "sources": list(self.sources), "images_per_source": dict(self.images_per_source),
                "empty_images": self.empty_images, "ignore_regions": self.ignore_regions, "scene_seconds": round(self.scene_seconds, 3),
                "notes": list(self.notes)}


_SPLIT_ORDER = ("train", "val", "test")


def read_dataset_yaml(path: str | Path) -> dict:
    """A tiny reader for the dataset.yaml this module writes (``key: value`` lines, flow lists
    ``[a, b]``, ints, ``#`` comments); not a general YAML parser."""
    out: dict = {}
    for line in Path(path).read_text().splitlines():
        s = line.strip()
        if not s or s.startswith("#") or ":" not in s:
            continue
        key, val = (x.strip() for x in s.split(":", 1))

        def atom(x: str):
            x = x.strip().strip("'\"")
            return int(x) if x.lstrip("-").isdigit() else x

        if val.startswith("[") and val.endswith("]"):
            out[key] = [atom(x) for x in val[1:-1].split(",") if x.strip()]
        else:
            out[key] = atom(val)
    return out


def write_dataset_yaml(out_dir: str | Path) -> Path:
    """(Re)write ``out_dir/dataset.yaml`` for the splits present under ``out_dir/images/``."""
    root = Path(out_dir).resolve()
    present = [d.name for d in sorted((root / "images").iterdir()) if d.is_dir()] if (root / "images").is_dir() else []
    splits = [s for s in _SPLIT_ORDER if s in present] + [s for s in present if s not in _SPLIT_ORDER]
    lines = ["# YOLO dataset written by scmp_sim.perception_data (simulator images, one box per visible building)",
             f"path: {root}"]
    lines += [f"{s}: images/{s}" for s in splits]
    lines += [f"nc: {len(CLASSES)}", f"names: [{', '.join(CLASSES)}]"]
    path = root / "dataset.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _clear_split(root: Path, split: str) -> None:
    for sub, pat in (("images", "*.jpg"), ("labels", "*.txt"), ("ignore", "*.txt")):
        d = root / sub / split
        if d.is_dir():
            for f in d.glob(pat):
                f.unlink()
    for f in (root / "labels" / f"{split}.cache", root / f"{split}.json"):
        if f.exists():
            f.unlink()


@dataclass(frozen=True)
class _Job:
    source: str | City
    images: tuple[int, ...]
    root: str
    split: str
    name_width: int
    seed: int
    appearance_seed: int
    image_size: int
    cache_dir: str | None
    data_dir: str | None
    rule: LabelRule
    poses: PoseRanges
    app: Appearance


def _split_code(split: str) -> int:
    return zlib.crc32(split.encode())


def _run_job(job: _Job, progress=None) -> tuple[list[dict], float]:
    """Render and write one source's images; returns (per-image records, scene load s)."""
    from .sim.airframe import load_airframe
    from .sim.camera import Renderer

    src = load_source(job.source, job.data_dir)
    params = load_airframe()
    renderer = Renderer("tiny")
    root = Path(job.root)
    records = []
    with SourceScene(src, job.cache_dir, job.app) as ss:
        for i in job.images:
            pose_rng = np.random.default_rng([job.seed, _split_code(job.split), i, 0x905E])
            app_rng = np.random.default_rng([job.appearance_seed, _split_code(job.split), i, 0xA99E])
            pose = ss.sample_pose(pose_rng, job.image_size, job.poses, params)
            s = render_sample(ss, pose, app_rng, job.rule, job.app, renderer)
            name = f"{i:0{job.name_width}d}"
            (root / "images" / job.split / f"{name}.jpg").write_bytes(encode_jpeg(s.rgb, s.appearance["jpeg_quality"]))
            w = h = job.image_size
            (root / "labels" / job.split / f"{name}.txt").write_text(yolo_lines(s.boxes, w, h))
            (root / "ignore" / job.split / f"{name}.txt").write_text(yolo_lines(s.ignored, w, h))
            records.append({
                "index": i, "image": f"images/{job.split}/{name}.jpg", "label": f"labels/{job.split}/{name}.txt",
                "source": src.spec, "camera": pose.to_json(), "appearance": s.appearance,
                "boxes": [{"cls": b.cls, "class": CLASSES[b.cls], "building": b.building, "source_id": b.source_id,
                           "bbox_px": [b.x0, b.y0, b.x1, b.y1], "pixels": b.pixels,
                           "truncated": b.truncated(w, h), "yolo": [round(v, 6) for v in b.yolo(w, h)]}
                          for b in s.boxes],
                "ignore": [{"cls": b.cls, "building": b.building, "bbox_px": [b.x0, b.y0, b.x1, b.y1],
                            "pixels": b.pixels} for b in s.ignored]})
            if progress is not None:
                progress(1)
        load_s = ss.load_s
    return records, load_s


def generate_dataset(out_dir: str | Path, sources: Sequence[str | City] | None, n_images: int, seed: int = 0,
                     image_size: int = 416, split_name: str = "train", cache_dir: str | Path | None = None,
                     progress: bool = True, *, appearance_seed: int | None = None, data_dir: str | Path | None = None,
                     rule: LabelRule = LabelRule(), poses: PoseRanges = PoseRanges(),
                     appearance: Appearance = Appearance(), jobs: int = 1) -> DatasetStats:
    """Render ``n_images`` images of ``sources`` (None: :func:`default_sources` of the split)
    into the YOLO layout under ``out_dir`` as split ``split_name`` (see the module docstring);
    returns :class:`DatasetStats`. ``seed`` fixes the poses and (unless ``appearance_seed`` is
    given) the appearance draws; ``cache_dir``: the mesh cache (default
    :func:`~scmp_sim.world.mesh.default_cache_dir`); ``data_dir``: for world names needing
    data; ``jobs``: worker processes, one source at a time each (output identical for any
    ``jobs``). Raises WorldDataError for a source that cannot be loaded, ValueError for bad
    arguments."""
    t0 = time.perf_counter()
    n_images = int(n_images)
    if n_images < 0:
        raise ValueError(f"n_images must be >= 0, got {n_images}")
    if not (16 <= int(image_size) <= 4096):
        raise ValueError(f"image_size must be in 16..4096 px, got {image_size}")
    split = str(split_name)
    if not split or not split.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"split name must be a plain word, got {split_name!r}")
    notes: list[str] = []
    if sources is None:
        sources, note = default_sources(split, data_dir)
        if note:
            notes.append(note)
            if progress:
                print(f"note: {note}", file=sys.stderr)
    sources = list(sources)
    if not sources:
        raise ValueError("no sources given")
    root = Path(out_dir)
    (root / "images" / split).mkdir(parents=True, exist_ok=True)
    (root / "labels" / split).mkdir(parents=True, exist_ok=True)
    (root / "ignore" / split).mkdir(parents=True, exist_ok=True)
    _clear_split(root, split)
    width = max(5, len(str(max(n_images - 1, 0))))
    app_seed = seed if appearance_seed is None else int(appearance_seed)
    jobs_list = [_Job(s, tuple(range(k, n_images, len(sources))), str(root), split, width, int(seed), app_seed,
                      int(image_size), str(cache_dir) if cache_dir is not None else None,
                      str(data_dir) if data_dir is not None else None, rule, poses, appearance)
                 for k, s in enumerate(sources)]
    jobs_list = [j for j in jobs_list if j.images]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_images, unit="img", file=sys.stderr, dynamic_ncols=True, desc=f"dataset {split}")
    records: list[dict] = []
    scene_s = 0.0
    try:
        if jobs <= 1 or len(jobs_list) <= 1:
            for j in jobs_list:
                r, ls = _run_job(j, bar.update if bar is not None else None)
                records += r
                scene_s += ls
        else:
            from concurrent.futures import ProcessPoolExecutor, as_completed
            with ProcessPoolExecutor(max_workers=int(jobs)) as ex:
                futs = [ex.submit(_run_job, j) for j in jobs_list]
                for f in as_completed(futs):
                    r, ls = f.result()
                    records += r
                    scene_s += ls
                    if bar is not None:
                        bar.update(len(r))
    finally:
        if bar is not None:
            bar.close()
    records.sort(key=lambda r: r["index"])
    boxes = {c: 0 for c in CLASSES}
    per_source: dict[str, int] = {}
    empty = 0
    for r in records:
        per_source[r["source"]] = per_source.get(r["source"], 0) + 1
        empty += not r["boxes"]
        for b in r["boxes"]:
            boxes[b["class"]] += 1
    spec_names = [load_spec_name(s) for s in sources]
    stats = DatasetStats(split, str(root.resolve()), len(records), boxes, time.perf_counter() - t0, spec_names,
                         per_source, empty, scene_s, notes, sum(len(r["ignore"]) for r in records))
    meta = {"format": "scmp-sim perception dataset v1", "split": split, "classes": list(CLASSES), "seed": int(seed),
            "appearance_seed": app_seed, "image_size": int(image_size), "sources": spec_names,
            "label_rule": {"min_pixels": rule.min_pixels, "min_fill": rule.min_fill,
                           "ignore_min_pixels": rule.ignore_min_pixels},
            "pose_ranges": {"altitude_m": list(poses.altitude_m), "pitch_deg": list(poses.pitch_deg),
                            "hfov_deg": list(poses.hfov_deg), "clearance_m": poses.clearance_m},
            "stats": stats.to_json(), "images": records}
    (root / f"{split}.json").write_text(json.dumps(meta, separators=(",", ":")))
    write_dataset_yaml(root)
    stats.seconds = time.perf_counter() - t0
    return stats


def load_spec_name(spec: str | City) -> str:
    """The name a source spec is recorded under (its string; 'city:<name>' for a City)."""
    return f"city:{spec.name}" if isinstance(spec, City) else str(spec).strip()
