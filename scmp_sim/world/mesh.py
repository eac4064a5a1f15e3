"""Building meshes for the simulator and viewers (trimesh), and a content-addressed mesh cache.

* :func:`building_mesh`: one building, its footprint (Polygon or MultiPolygon, holes kept)
  extruded from ``base`` to ``base + height`` (earcut caps), watertight with outward normals,
  coloured by class and height (:func:`building_colour`).
* :func:`class_meshes` / :func:`building_meshes`: one merged static mesh per class (what the
  physics simulator loads: a single merged body steps far faster than thousands), and the
  per-building meshes. Ignored buildings are never meshed.
* :func:`build_meshes`: the same, exported once into a cache folder keyed by a content hash of
  the city (:func:`city_key`), and loaded from there on the next call. A cache entry is a folder
  ``<cache_dir>/<key[:24]>/`` holding

  - ``<class>.obj``: the merged mesh of each class present, vertex colours on the ``v`` lines
    (``v x y z r g b``; no normals, no MTL: PyBullet loads it for collision, trimesh reads the
    colours back),
  - ``city.glb``: a glTF scene with one node per building (named by source id, under one
    group node per class), vertex colours,
  - ``arrays.npz``: the merged meshes' vertices, faces and colours, what a cache hit loads,
  - ``manifest.json``: key, format version, city name and frame, per class the file and its
    vertex / face counts and base colour, and per building its index in ``city.buildings``,
    source id, class, height, base and its face and vertex ranges in its class's merged mesh.

  The entry is written into a temporary folder next to it and renamed into place in one step,
  so an interrupted build leaves no partial entry (only a ``.tmp-*`` folder, swept later).
* :func:`grid_city`: a planner :class:`~planner.model.GridWorld` as a city of one-cell boxes,
  so the simulator can fly the paper's random grid worlds.

Colours: residential buildings in reds (sparse orange-red, medium red, dense crimson),
obstacles in blues, each darker the taller the building ("the depth of colours reflects the
height", as in the paper's figures). What the render clients load (OBJ files with flat normals,
roof forms) is the renderer's: :mod:`scmp_sim.sim.look`.

Imports: numpy, shapely, trimesh, this package's city, footprints (the footprint cleaner the
rendered roofs share), geo and synthetic.
"""

from __future__ import annotations

import colorsys
import hashlib
import json
import math
import os
import shutil
import struct
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import trimesh
from shapely.geometry import box

from .city import Building, BuildingClass, City, WorldDataError
from .footprints import footprint_polygons
from .geo import GeoFrame
from .synthetic import PORTLAND_GATEWAY

#: Bump whenever the meshes, colours or the cache layout change: old cache entries go stale.
MESH_FORMAT_VERSION = 1

#: Classes that are meshed, in the order the cache and scene list them.
MESHED_CLASSES: tuple[BuildingClass, ...] = (
    BuildingClass.SPARSE, BuildingClass.MEDIUM, BuildingClass.DENSE, BuildingClass.OBSTACLE)

# Colour of each class: (hue, saturation) in HLS; lightness falls with height.
_PALETTE: dict[BuildingClass, tuple[float, float]] = {
    BuildingClass.SPARSE: (12 / 360, 0.85),     # orange-red
    BuildingClass.MEDIUM: (0 / 360, 0.80),      # red
    BuildingClass.DENSE: (340 / 360, 0.75),     # crimson
    BuildingClass.OBSTACLE: (215 / 360, 0.65),  # blue
}
_L_LOW, _L_HIGH, _H_SCALE = 0.82, 0.22, 12.0   # lightness at 0 m, as height -> inf; e-folding (m)



def building_colour(cls: BuildingClass, height: float) -> np.ndarray:
    """RGBA uint8 colour of a building of class ``cls`` and ``height`` m: its class's hue, the
    lightness falling smoothly from 0.82 at 0 m towards 0.22 (e-folding 12 m), so strictly darker
    the taller (4.6 m house: light salmon; 18 m apartment block: deep crimson)."""
    if cls not in _PALETTE:
        raise ValueError(f"no colour for class {getattr(cls, 'value', cls)!r} (ignored buildings are not meshed)")
    hue, sat = _PALETTE[cls]
    h = max(0.0, float(height))
    light = _L_HIGH + (_L_LOW - _L_HIGH) * math.exp(-h / _H_SCALE)
    r, g, b = colorsys.hls_to_rgb(hue, light, sat)
    return np.array([round(r * 255), round(g * 255), round(b * 255), 255], dtype=np.uint8)


def class_colour(cls: BuildingClass) -> np.ndarray:
    """A representative RGBA uint8 colour of a class (its colour at 8 m), e.g. for a legend or
    PyBullet's ``rgbaColor`` of a merged class mesh."""
    return building_colour(cls, 8.0)


# --- one building -----------------------------------------------------------------------------

def _extrude(b: Building) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 and faces (m, 3) int64 of a building's extruded footprint."""
    if b.cls is BuildingClass.IGNORED:
        raise ValueError(f"building {b.source_id}: ignored buildings are not meshed ({b.ignored_reason or 'ignored'})")
    h, z0 = float(b.height), float(b.base)
    if not (math.isfinite(h) and h > 0) or not math.isfinite(z0):
        raise WorldDataError(f"building {b.source_id}: height must be > 0 and base finite, got {h!r}, {z0!r}")
    verts, faces, off = [], [], 0
    for poly in footprint_polygons(b):
        m = trimesh.creation.extrude_polygon(poly, h, engine="earcut")
        v = np.array(m.vertices, dtype=np.float64)
        v[:, 2] += z0
        verts.append(v)
        faces.append(np.asarray(m.faces, dtype=np.int64) + off)
        off += len(v)
    return np.vstack(verts), np.vstack(faces)


def building_mesh(b: Building) -> trimesh.Trimesh:
    """The building as a closed mesh: footprint extruded from b.base to b.base + b.height,
    coloured by :func:`building_colour` (vertex and face colours). Raises ValueError for an
    ignored building, WorldDataError for an empty footprint or a non-positive height."""
    v, f = _extrude(b)
    colour = building_colour(b.cls, b.height)
    return trimesh.Trimesh(v, f, vertex_colors=np.tile(colour, (len(v), 1)), process=False)


# --- merged per-class meshes ------------------------------------------------------------------

@dataclass(frozen=True)
class MeshRecord:
    """Where one building sits in its class's merged mesh.

    index: position in ``city.buildings``; faces / vertices: [start, stop) ranges.
    """

    index: int
    source_id: str
    cls: BuildingClass
    height: float
    base: float
    face_start: int
    face_stop: int
    vertex_start: int
    vertex_stop: int

    def to_json(self) -> dict:
        return {"index": self.index, "source_id": self.source_id, "class": self.cls.value,
                "height": self.height, "base": self.base, "faces": [self.face_start, self.face_stop],
                "vertices": [self.vertex_start, self.vertex_stop]}

    @classmethod
    def from_json(cls, d: dict) -> MeshRecord:
        return cls(int(d["index"]), str(d["source_id"]), BuildingClass(d["class"]), float(d["height"]),
                   float(d["base"]), int(d["faces"][0]), int(d["faces"][1]),
                   int(d["vertices"][0]), int(d["vertices"][1]))


def _merge(city: City) -> tuple[dict[BuildingClass, tuple[np.ndarray, np.ndarray, np.ndarray]], list[MeshRecord]]:
    """Per class (vertices, faces, colours) of all its buildings, and one record per building."""
    parts: dict[BuildingClass, list] = {c: [] for c in MESHED_CLASSES}
    counts = {c: [0, 0] for c in MESHED_CLASSES}    # vertices, faces so far
    records: list[MeshRecord] = []
    for i, b in enumerate(city.buildings):
        if b.cls is BuildingClass.IGNORED:
            continue
        v, f = _extrude(b)
        nv, nf = counts[b.cls]
        parts[b.cls].append((v, f + nv, np.tile(building_colour(b.cls, b.height), (len(v), 1))))
        records.append(MeshRecord(i, b.source_id, b.cls, float(b.height), float(b.base),
                                  nf, nf + len(f), nv, nv + len(v)))
        counts[b.cls] = [nv + len(v), nf + len(f)]
    arrays = {c: (np.vstack([p[0] for p in ps]), np.vstack([p[1] for p in ps]), np.vstack([p[2] for p in ps]))
              for c, ps in parts.items() if ps}
    return arrays, records


def _trimesh(v: np.ndarray, f: np.ndarray, c: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(v, f, vertex_colors=c, process=False)


def class_meshes(city: City) -> dict[BuildingClass, trimesh.Trimesh]:
    """One merged static mesh per class present (ignored buildings left out), buildings in city
    order, each building's vertices and faces contiguous (see :class:`MeshRecord`)."""
    arrays, _ = _merge(city)
    return {c: _trimesh(*a) for c, a in arrays.items()}


def building_meshes(city: City) -> list[tuple[Building, trimesh.Trimesh]]:
    """(building, mesh) for every modelled building, in city order."""
    return [(b, building_mesh(b)) for b in city.buildings if b.cls is not BuildingClass.IGNORED]


# --- the cache --------------------------------------------------------------------------------

def default_cache_dir() -> Path:
    """``$SCMP_CACHE_DIR/meshes`` if SCMP_CACHE_DIR is set, else ``~/.cache/scmp-sim/meshes``."""
    env = os.environ.get("SCMP_CACHE_DIR")
    return Path(env).expanduser() / "meshes" if env else Path.home() / ".cache" / "scmp-sim" / "meshes"


def city_key(city: City) -> str:
    """sha256 (hex) over the format version and, per building in order, its source id, class,
    height, base and footprint WKB. Names, frame and tags do not enter: they do not change the
    meshes."""
    h = hashlib.sha256()
    h.update(f"scmp-sim meshes v{MESH_FORMAT_VERSION}\n".encode())
    geoms = [b.footprint for b in city.buildings]
    wkbs = shapely.to_wkb(np.array(geoms, dtype=object), output_dimension=2, byte_order=1) if geoms else []
    for b, w in zip(city.buildings, wkbs):
        sid = b.source_id.encode()
        h.update(struct.pack("<I", len(sid)) + sid + b.cls.value.encode() + b"\0")
        h.update(struct.pack("<dd", float(b.height), float(b.base)))
        h.update(struct.pack("<I", len(w)) + w)
    return h.hexdigest()


@dataclass(frozen=True)
class MeshPaths:
    """Files of one cache entry."""

    directory: Path
    obj: dict[BuildingClass, Path]
    glb: Path
    manifest: Path
    arrays: Path


class MeshSet:
    """The meshes of one city: merged per-class meshes, exported files, per-building meshes.

    ``meshes[cls]`` (or :meth:`merged`): the merged mesh of a class; ``paths``: the exported
    files; ``records``: one :class:`MeshRecord` per modelled building; :meth:`building`: one
    building's mesh, cut from its class's merged mesh on demand. ``from_cache``: whether this
    set was loaded from an existing cache entry.
    """

    def __init__(self, key: str, meshes: dict[BuildingClass, trimesh.Trimesh], records: list[MeshRecord],
                 paths: MeshPaths, manifest: dict, from_cache: bool) -> None:
        self.key = key
        self.meshes = meshes
        self.records = tuple(records)
        self.paths = paths
        self.manifest = manifest
        self.from_cache = from_cache
        self._by_id: dict[str, int] = {}
        for k, r in enumerate(self.records):
            self._by_id.setdefault(r.source_id, k)
        self._by_index = {r.index: k for k, r in enumerate(self.records)}

    def __len__(self) -> int:
        return len(self.records)

    def __repr__(self) -> str:
        counts = {c.value: sum(1 for r in self.records if r.cls is c) for c in self.meshes}
        how = "cached" if self.from_cache else "built"
        return f"MeshSet({self.key[:12]}, {counts}, {how} at {self.paths.directory})"

    def merged(self, cls: BuildingClass) -> trimesh.Trimesh:
        return self.meshes[cls]

    def record(self, key: int | str) -> MeshRecord:
        """The record of a building by source id (str) or by its index in ``city.buildings`` (int)."""
        if isinstance(key, str):
            if key not in self._by_id:
                raise KeyError(f"no meshed building with source id {key!r}")
            return self.records[self._by_id[key]]
        if int(key) not in self._by_index:
            raise KeyError(f"city.buildings[{key}] is not meshed (ignored or out of range)")
        return self.records[self._by_index[int(key)]]

    def building(self, key: int | str) -> trimesh.Trimesh:
        """One building's mesh (a copy cut from its class's merged mesh)."""
        r = self.record(key)
        m = self.meshes[r.cls]
        v = np.array(m.vertices[r.vertex_start:r.vertex_stop])
        f = np.array(m.faces[r.face_start:r.face_stop]) - r.vertex_start
        c = np.array(m.visual.vertex_colors[r.vertex_start:r.vertex_stop])
        return _trimesh(v, f, c)

    def buildings(self) -> Iterator[tuple[MeshRecord, trimesh.Trimesh]]:
        for r in self.records:
            yield r, self.building(r.index)


def _entry_paths(directory: Path, classes) -> MeshPaths:
    return MeshPaths(directory, {c: directory / f"{c.value}.obj" for c in classes}, directory / "city.glb",
                     directory / "manifest.json", directory / "arrays.npz")


def _write_entry(tmp: Path, key: str, city: City, arrays, records: list[MeshRecord]) -> dict:
    paths = _entry_paths(tmp, list(arrays))
    npz = {}
    for c, (v, f, col) in arrays.items():
        npz[f"{c.value}_vertices"] = v
        npz[f"{c.value}_faces"] = f.astype(np.int64)
        npz[f"{c.value}_colors"] = col
        obj = trimesh.exchange.obj.export_obj(_trimesh(v, f, col), include_normals=False, include_color=True,
                                              include_texture=False, header=None)
        paths.obj[c].write_text(f"# scmp-sim {city.name}: {c.value} buildings, mesh format v{MESH_FORMAT_VERSION}\n"
                                + obj + "\n")
    with open(paths.arrays, "wb") as fh:
        np.savez(fh, **npz)
    # the glTF scene: one node per building, grouped per class
    scene = trimesh.Scene()
    used: set[str] = set()
    for c, (v, f, col) in arrays.items():
        scene.graph.update(frame_from=scene.graph.base_frame, frame_to=c.value)
        used.add(c.value)
        for r in (r for r in records if r.cls is c):
            name = r.source_id
            while name in used:
                name = f"{r.source_id}#{r.index}"
                if name in used:
                    name = f"{r.source_id}#{r.index}-{len(used)}"
            used.add(name)
            mesh = _trimesh(v[r.vertex_start:r.vertex_stop], f[r.face_start:r.face_stop] - r.vertex_start,
                            col[r.vertex_start:r.vertex_stop])
            scene.add_geometry(mesh, node_name=name, geom_name=name, parent_node_name=c.value)
    paths.glb.write_bytes(scene.export(file_type="glb") if arrays else trimesh.Scene().export(file_type="glb"))
    manifest = {
        "key": key, "format": MESH_FORMAT_VERSION, "city": city.name, "source": city.source,
        "frame": {"lat": city.frame.lat, "lon": city.frame.lon, "alt": city.frame.alt},
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "classes": {c.value: {"obj": paths.obj[c].name, "vertices": len(a[0]), "faces": len(a[1]),
                              "buildings": sum(1 for r in records if r.cls is c),
                              "rgba": [int(x) for x in class_colour(c)]}
                    for c, a in arrays.items()},
        "glb": paths.glb.name, "arrays": paths.arrays.name,
        "buildings": [r.to_json() for r in records],
    }
    paths.manifest.write_text(json.dumps(manifest, indent=1))
    return manifest


def _load_entry(directory: Path, key: str) -> MeshSet | None:
    """The cache entry in ``directory``, or None if it is missing, stale or damaged."""
    try:
        manifest = json.loads((directory / "manifest.json").read_text())
        if manifest.get("key") != key or manifest.get("format") != MESH_FORMAT_VERSION:
            return None
        classes = [BuildingClass(c) for c in manifest["classes"]]
        paths = _entry_paths(directory, classes)
        if not all(p.is_file() for p in (*paths.obj.values(), paths.glb, paths.arrays)):
            return None
        meshes = {}
        with np.load(paths.arrays) as z:
            for c in classes:
                v, f, col = z[f"{c.value}_vertices"], z[f"{c.value}_faces"], z[f"{c.value}_colors"]
                info = manifest["classes"][c.value]
                if len(v) != info["vertices"] or len(f) != info["faces"]:
                    return None
                meshes[c] = _trimesh(v, f, col)
        records = [MeshRecord.from_json(d) for d in manifest["buildings"]]
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return None
    return MeshSet(key, meshes, records, paths, manifest, from_cache=True)


def _sweep(cache_dir: Path, max_age_s: float = 3600.0) -> None:
    """Remove temporary folders of builds interrupted more than ``max_age_s`` ago."""
    now = time.time()
    for p in cache_dir.glob(".tmp-*"):
        try:
            if now - p.stat().st_mtime > max_age_s:
                shutil.rmtree(p, ignore_errors=True)
        except OSError:
            pass


def build_meshes(city: City, cache_dir: Path | None = None) -> MeshSet:
    """The city's meshes, from the cache if an entry with its :func:`city_key` exists, else
    built, exported into a new entry (atomically: temp folder + rename) and returned.

    cache_dir: default :func:`default_cache_dir`. A second call with the same city reads
    ``arrays.npz`` and ``manifest.json`` only and rewrites nothing.
    """
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = city_key(city)
    final = cache_dir / key[:24]
    hit = _load_entry(final, key) if final.is_dir() else None
    if hit is not None:
        return hit
    cache_dir.mkdir(parents=True, exist_ok=True)
    _sweep(cache_dir)
    arrays, records = _merge(city)
    tmp = cache_dir / f".tmp-{key[:24]}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        manifest = _write_entry(tmp, key, city, arrays, records)
        try:
            os.rename(tmp, final)
        except OSError:
            # an entry is already there: a concurrent build won (use it), or it is damaged (replace it)
            other = _load_entry(final, key)
            if other is not None:
                shutil.rmtree(tmp, ignore_errors=True)
                return other
            trash = cache_dir / f".tmp-trash-{key[:24]}-{uuid.uuid4().hex[:8]}"
            try:
                os.rename(final, trash)
                os.rename(tmp, final)
            except OSError:
                other = _load_entry(final, key)   # another process replaced it meanwhile
                if other is None:
                    raise
                shutil.rmtree(tmp, ignore_errors=True)
                return other
            finally:
                shutil.rmtree(trash, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    meshes = {c: _trimesh(*a) for c, a in arrays.items()}
    return MeshSet(key, meshes, records, _entry_paths(final, list(arrays)), manifest, from_cache=False)


# --- grid worlds as cities --------------------------------------------------------------------

def grid_city(world, cell_size: float = 10.0, frame: GeoFrame | None = None) -> City:
    """A planner grid world as a city of one-cell boxes.

    Each obstacle voxel (x, y, z) becomes a building with footprint [x cs, (x+1) cs] x
    [y cs, (y+1) cs], base z cs, height cs (x east, y north, z up), source id 'cell/x,y,z'.
    A voxel that is a region centre takes its region's class (world.risk_classes names
    'sparse', 'medium', 'dense'); other voxels are obstacles. A region centre on a free cell
    makes no building (listed in City.warnings). frame: default Portland Gateway.
    """
    cs = float(cell_size)
    if not (math.isfinite(cs) and cs > 0):
        raise ValueError(f"cell size must be > 0, got {cell_size!r}")
    obstacles = np.asarray(world.obstacles, dtype=bool)
    region_cls: dict[tuple[int, int, int], tuple[int, BuildingClass]] = {}
    warnings: list[str] = []
    names = [rc.name for rc in world.risk_classes]
    for m, (c, k) in enumerate(zip(np.asarray(world.region_centres).reshape(-1, 3), np.asarray(world.region_classes))):
        cell = (int(c[0]), int(c[1]), int(c[2]))
        name = names[int(k)]
        try:
            cls = BuildingClass(name)
        except ValueError:
            cls = None
        if cls is None or not cls.residential:
            raise WorldDataError(f"grid world: region {m} has class {name!r}; "
                                 "a city needs 'sparse', 'medium' or 'dense'")
        if not obstacles[cell]:
            warnings.append(f"grid world: region {m} centre {cell} is a free cell; no building made for it")
            continue
        if cell in region_cls:
            warnings.append(f"grid world: region {m} shares cell {cell} with region {region_cls[cell][0]}; "
                            "the first one's class is kept")
            continue
        region_cls[cell] = (m, cls)
    buildings = []
    for x, y, z in np.argwhere(obstacles):
        cell = (int(x), int(y), int(z))
        m, cls = region_cls.get(cell, (None, BuildingClass.OBSTACLE))
        tags = {"grid:cell": f"{x},{y},{z}"}
        if m is not None:
            tags["grid:region"] = str(m)
        buildings.append(Building(
            footprint=box(x * cs, y * cs, (x + 1) * cs, (y + 1) * cs), height=cs, cls=cls,
            source_id=f"cell/{x},{y},{z}", base=z * cs, height_rule="generated", tags=tags))
    shape = "x".join(str(s) for s in obstacles.shape)
    return City(name=f"grid-{shape}", frame=frame or PORTLAND_GATEWAY, buildings=tuple(buildings),
                source=f"planner grid world {shape}, cell {cs:g} m", synthetic=True, warnings=tuple(warnings))
