"""The city in PyBullet: merged static collision meshes for physics, per-building visuals for
the camera.

* PHYSICS client (the one that steps): a ground plane (z = 0) and the city as a few merged
  static concave triangle meshes, one body per class (split into chunks only if a class
  exceeds PyBullet's 131,072 vertices / 524,288 indices per mesh shape). One merged body steps
  orders of magnitude faster than thousands. ``body_class`` maps body id -> class;
  :meth:`CityScene.identify` names what a contact or ray hit (ground, or which building,
  found by footprint via a shapely STRtree).
* RENDER clients (never stepped; one per renderer kind, made on first use or at
  construction): one visual body per building (its own OBJ file, flat normals, coloured by
  :func:`scmp_sim.world.mesh.building_colour`), a ground slab (top at z = 0) and the UAV's
  visual body (a centre box and two arm bars, posed by :meth:`set_uav_pose`). PyBullet's
  segmentation buffer holds body unique ids; :meth:`segmentation_to_buildings` maps them to
  the :class:`scmp_sim.vehicle.CameraFrame` convention: building index into
  ``city.buildings``, -1 none / sky, -2 ground, -3 the UAV. For the renderer's ground fill
  (:class:`scmp_sim.sim.camera.Renderer`, ``fill_ground``): :meth:`ground_extent`,
  :meth:`ground_hidden` (the slab out of view for one render) and :meth:`ground_rgb` (its one
  colour under a light).

Why one OBJ file per building: PyBullet's EGL renderer plugin cannot build visual shapes from
in-memory vertices (``createVisualShape(vertices=...)``), only from files, and loading files is
also ~3x faster with TinyRenderer. The files are written once per city into
``<mesh cache>/<key[:24]>.render-v1/`` next to the mesh cache entry (temp folder + rename),
or into a temporary folder removed on :meth:`close` if the cache is not writable.

The EGL plugin must be loaded into a client before any visual body is created in it (bodies
created earlier are invisible to it), so a render client is fixed to one renderer kind.

Imports: numpy, pybullet, shapely, :mod:`scmp_sim.vehicle.segmentation` (labels),
:mod:`scmp_sim.world` (city, meshes) and this package's airframe, look (the city look) and
render_backend (renderer choice, EGL); never :mod:`scmp_sim.sim.camera`, which imports this.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
import shapely
from shapely.strtree import STRtree

from ..vehicle.segmentation import CLUTTER, GROUND, SKY, UAV
from ..world.city import BuildingClass, City
from ..world.mesh import MESHED_CLASSES, MeshSet, building_colour
from .airframe import load_airframe
from .look.city_look import (LOOK_FORMAT_VERSION, atlas_seed, build_look, building_atlas, in_frustum, tree_atlas,
                              write_look_files)
from .look.render_files import obj_text, write_png
from .render_backend import RendererError, disconnect, egl_status, load_egl_plugin, quiet_native_output, resolve_renderer

#: PyBullet's per-shape limits for createCollisionShape(GEOM_MESH, vertices=..., indices=...).
MAX_MESH_VERTICES = 131072
MAX_MESH_INDICES = 524288

RENDER_FORMAT_VERSION = 1
GROUND_RGBA = (0.55, 0.60, 0.50, 1.0)
#: Scene looks: "city" (roofs by type, one colour distribution, streets, trees, shadows:
#: :mod:`scmp_sim.sim.look`) and "plain" (flat-topped boxes coloured by class and height on a
#: grey-green plane, the look before issue 16; kept for comparison and for the class-coloured views).
LOOKS = ("city", "plain")
UAV_RGBA = (0.15, 0.15, 0.17, 1.0)


@dataclass(frozen=True)
class Hit:
    """What a contact or ray hit: kind 'building' (``building`` = index into city.buildings,
    ``cls`` its class), 'ground', or 'other' (a body the scene does not own)."""

    kind: str
    building: int | None = None
    cls: BuildingClass | None = None
    source_id: str = ""

    def describe(self) -> str:
        if self.kind == "building":
            return f"building {self.building} ({self.source_id}, {self.cls.value})"
        return self.kind


@dataclass
class RenderWorld:
    """One render client: its id, renderer kind, and uid -> segmentation value table."""

    client: int
    kind: str
    lut: np.ndarray          # int32, indexed by body unique id
    uav_body: int | None
    owned: bool
    egl_plugin: int | None
    load_s: float
    frames: int = 0          # frames rendered so far
    ground_body: int | None = None   # the ground slab's visual body
    look_bodies: dict[int, int] | None = None    # city look: building index -> body (ignored ones too)
    tree_bodies: tuple[int, ...] = ()            # city look: tree tile bodies
    textures: dict[int, tuple[int, int]] | None = None   # city look: atlas number -> (building, tree) texture ids
    cull: tuple | None = None     # city look: (body uids, sphere centres, radii, shown now)


def _segmentation_lut(values: dict[int, int]) -> np.ndarray:
    """Segmentation value per PyBullet body id (``values``: body -> value), SKY where no body."""
    lut = np.full(max(values) + 2, SKY, dtype=np.int32)
    for uid, val in values.items():
        lut[uid] = val
    return lut


def _write_look_folder(look, folder: Path) -> None:
    """Write a city look's files (:func:`~scmp_sim.sim.look.city_look.write_look_files`) into
    ``folder`` with their manifest ``files.json``: the file names of the buildings (by index)
    and the trees, the atlas height in rows and each file's bounding sphere (centre x, y, z and
    radius, m): what a scene reads back instead of building the look's files again."""
    b, t, h, sph = write_look_files(look, folder)
    (folder / "files.json").write_text(json.dumps({"buildings": {str(i): f.name for i, f in b.items()},
                                                   "trees": [f.name for f in t], "rows": h, "spheres": sph}))


class CityScene:
    """The city in a PyBullet physics client and in render clients.

    city, mesh_set: the :class:`~scmp_sim.world.city.City` and its
    :func:`~scmp_sim.world.mesh.build_meshes` result. physics_client: a connected PyBullet
    client id (the caller owns it); the ground and class bodies are added to it now.
    render_client: an existing client to load the visuals into now (``render_kind`` says what
    it renders with: 'tiny' (default) or 'egl', for which the EGL plugin must already be
    loaded in it); with None (default) render clients are created and owned by the scene, per
    kind, at the first render or now if ``render_kind`` is given ('tiny', 'egl' or 'auto').
    ground_margin_m: how far the ground extends beyond the buildings (default 1000 m, beyond
    the camera's 500 m far plane). ``load_times`` records seconds per stage.
    look: 'city' (default: :mod:`scmp_sim.sim.look.city_look`, built on the first render client;
    ``look_seed`` seeds its roofs, colours, ground and trees; ``streets``: a synthetic city's
    street grid, else the streets are the ground no yard covers) or 'plain' (class colours).
    """

    def __init__(self, city: City, mesh_set: MeshSet, physics_client: int, render_client: int | None = None, *,
                 render_kind: str | None = None, uav_visual: bool = True, ground_margin_m: float = 1000.0,
                 render_dir: str | Path | None = None, look: str = "city", look_seed: int = 0,
                 streets=None) -> None:
        if look not in LOOKS:
            raise ValueError(f"scene look must be one of {', '.join(LOOKS)}, got {look!r}")
        self.look = look
        self.look_seed = int(look_seed)
        self._streets = streets
        self._city_look = None
        self.city = city
        self.mesh_set = mesh_set
        self.physics_client = int(physics_client)
        self.uav_visual = uav_visual
        self.ground_margin_m = float(ground_margin_m)
        self.load_times: dict[str, float] = {}
        self._render: dict[str, RenderWorld] = {}
        self._uav_pose = (np.array([0.0, 0.0, -1000.0]), np.array([0.0, 0.0, 0.0, 1.0]))
        self._tmp_dirs: list[Path] = []
        self._render_dir_arg = Path(render_dir) if render_dir is not None else None
        self._obj_files: dict[int, Path] | None = None
        self._ground_rgb: dict[tuple, np.ndarray | None] = {}   # (kind, light) -> the ground's one colour
        self._ground_extent: tuple[float, float, float, float] | None = None
        self.closed = False

        t0 = time.perf_counter()
        self._records = {r.index: r for r in mesh_set.records}
        idx = np.array([r.index for r in mesh_set.records], dtype=np.int64)
        self._tree_index = idx
        self._tree = STRtree([city.buildings[i].footprint for i in idx]) if len(idx) else None
        self._base = np.array([float(city.buildings[i].base) for i in idx])
        self._top = np.array([float(city.buildings[i].base + city.buildings[i].height) for i in idx])
        self.load_times["index"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        self.body_class: dict[int, BuildingClass] = {}
        self.body_buildings: dict[int, np.ndarray] = {}   # body id -> building indices in it
        self._body_sets: dict[int, frozenset] = {}
        self.ground_body = self._load_physics()
        self.load_times["physics"] = time.perf_counter() - t0

        if render_client is not None:
            kind = render_kind or "tiny"
            if kind not in ("tiny", "egl"):
                raise ValueError(f"render_kind for a given render_client must be 'tiny' or 'egl', got {kind!r}")
            self._render[kind] = self._load_render(int(render_client), kind, owned=False, egl_plugin=None)
        elif render_kind is not None:
            self.render_world(render_kind)

    # --- physics --------------------------------------------------------------------------
    def _load_physics(self) -> int:
        c = self.physics_client
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        ground = p.createMultiBody(0, plane, -1, [0.0, 0.0, 0.0], physicsClientId=c)
        for cls in MESHED_CLASSES:
            if cls not in self.mesh_set.meshes:
                continue
            m = self.mesh_set.meshes[cls]
            verts = np.asarray(m.vertices, dtype=np.float64)
            faces = np.asarray(m.faces, dtype=np.int64)
            recs = [r for r in self.mesh_set.records if r.cls is cls]
            for chunk in self._chunks(recs):
                v0, v1 = chunk[0].vertex_start, chunk[-1].vertex_stop
                f0, f1 = chunk[0].face_start, chunk[-1].face_stop
                shape = p.createCollisionShape(
                    p.GEOM_MESH, vertices=verts[v0:v1].tolist(), indices=(faces[f0:f1] - v0).reshape(-1).tolist(),
                    flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=c)
                body = p.createMultiBody(0, shape, -1, [0.0, 0.0, 0.0], physicsClientId=c)
                p.changeDynamics(body, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=c)
                self.body_class[body] = cls
                self.body_buildings[body] = np.array([r.index for r in chunk], dtype=np.int64)
        p.changeDynamics(ground, -1, lateralFriction=1.0, restitution=0.0, physicsClientId=c)
        return ground

    @staticmethod
    def _chunks(recs):
        """Split a class's records into runs within PyBullet's per-mesh vertex / index limits."""
        out, cur, nv, nf = [], [], 0, 0
        for r in recs:
            dv, df = r.vertex_stop - r.vertex_start, r.face_stop - r.face_start
            if cur and (nv + dv > MAX_MESH_VERTICES or 3 * (nf + df) > MAX_MESH_INDICES):
                out.append(cur)
                cur, nv, nf = [], 0, 0
            cur.append(r)
            nv, nf = nv + dv, nf + df
        if cur:
            out.append(cur)
        return out

    @property
    def city_bodies(self) -> list[int]:
        """Body ids of the merged building meshes in the physics client."""
        return list(self.body_class)

    # --- which building -------------------------------------------------------------------
    def building_at(self, x: float, y: float, z: float | None = None, tol: float = 0.5) -> int | None:
        """Index into ``city.buildings`` of the (meshed) building whose footprint contains or
        lies within ``tol`` m of (x, y), or None. Several candidates (neighbours sharing a
        wall, stacked grid voxels): those containing the point first, then, with ``z``, the
        one whose vertical extent [base, base + height] is nearest z, else the tallest."""
        if self._tree is None:
            return None
        pt = shapely.Point(float(x), float(y))
        cand = self._tree.query(pt, predicate="dwithin", distance=float(tol))
        if len(cand) == 0:
            return None
        if len(cand) == 1:
            return int(self._tree_index[cand[0]])
        geoms = self._tree.geometries.take(cand)
        dist = shapely.distance(geoms, pt)
        if z is not None:
            dz = np.maximum(0.0, np.maximum(self._base[cand] - z, z - self._top[cand]))
        else:
            dz = -self._top[cand]   # tallest first
        order = np.lexsort((dz, np.round(dist, 6)))
        return int(self._tree_index[cand[order[0]]])

    def identify(self, body_id: int, position=None, normal=None) -> Hit:
        """What a physics contact / ray with ``body_id`` at ``position`` (ENU) hit. normal:
        the surface normal there, pointing out of the hit body (``p.getContactPoints``'
        contactNormalOnB with the scene's body as B, ``p.rayTest``'s hitNormal): it settles
        faces shared by two buildings (stacked grid voxels, party walls) by probing 5 cm inside."""
        if body_id == self.ground_body:
            return Hit("ground")
        cls = self.body_class.get(int(body_id))
        if cls is None:
            return Hit("other")
        if position is None:
            return Hit("building", None, cls)
        x, y, z = (float(v) for v in position)
        if normal is not None:
            n = np.asarray(normal, dtype=float).reshape(3)
            if np.linalg.norm(n) > 1e-9:
                x, y, z = np.array([x, y, z]) - 0.05 * n / np.linalg.norm(n)
        i = self._building_in_body(int(body_id), x, y, z)
        if i is None:
            return Hit("building", None, cls)
        return Hit("building", i, self.city.buildings[i].cls, self.city.buildings[i].source_id)

    def _building_in_body(self, body: int, x: float, y: float, z: float) -> int | None:
        members = self._body_sets.setdefault(body, frozenset(self.body_buildings[body].tolist()))
        i = self.building_at(x, y, z)
        if i is not None and i in members:
            return i
        # else the nearest footprint (within 2 m) among this body's buildings: a contact on the
        # wall of a building that touches one of another class
        if not members:
            return None
        pt = shapely.Point(x, y)
        cand = self._tree.query(pt, predicate="dwithin", distance=2.0)
        ok = [k for k in cand if int(self._tree_index[k]) in members]
        if not ok:
            return None
        d = shapely.distance(self._tree.geometries.take(ok), pt)
        if z is not None:
            dz = np.maximum(0.0, np.maximum(self._base[ok] - z, z - self._top[ok]))
            d = d + dz
        return int(self._tree_index[ok[int(np.argmin(d))]])

    # --- render clients -------------------------------------------------------------------
    def render_world(self, kind: str) -> RenderWorld:
        """The render client for renderer ``kind`` ('tiny', 'egl'; 'auto' = what
        :func:`scmp_sim.sim.render_backend.resolve_renderer` picks), created on first use."""
        if self.closed:
            raise RuntimeError("the scene is closed")
        if kind == "auto":
            kind = resolve_renderer("auto")
        if kind in self._render:
            return self._render[kind]
        if kind not in ("tiny", "egl"):
            raise ValueError(f"renderer kind must be 'tiny', 'egl' or 'auto', got {kind!r}")
        if kind == "egl":          # probe in a child first: the plugin exit()s when EGL cannot start
            ok, why = egl_status()
            if not ok:
                raise RendererError(f"the EGL renderer does not work here: {why}")
        client = p.connect(p.DIRECT)
        plugin = None
        try:
            if kind == "egl":
                plugin = load_egl_plugin(client)
            rw = self._load_render(client, kind, owned=True, egl_plugin=plugin)
        except BaseException:
            p.disconnect(client)
            raise
        self._render[kind] = rw
        return rw

    @property
    def render_worlds(self) -> dict[str, RenderWorld]:
        return dict(self._render)

    def _render_dir(self) -> Path:
        if self._render_dir_arg is not None:
            return self._render_dir_arg
        entry = self.mesh_set.paths.directory
        return entry.parent / f"{entry.name}.render-v{RENDER_FORMAT_VERSION}"

    def _obj_paths(self) -> dict[int, Path]:
        """One OBJ file per meshed building, written once (atomically) per city."""
        if self._obj_files is not None:
            return self._obj_files
        final = self._render_dir()
        names = {r.index: f"{r.index}.obj" for r in self.mesh_set.records}
        stamp = f"{self.mesh_set.key}\n{len(names)}\n"
        ok = (final / "key.txt").is_file() and (final / "key.txt").read_text() == stamp
        if not ok:
            try:
                final.parent.mkdir(parents=True, exist_ok=True)
                tmp = final.parent / f".tmp-render-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
                self._write_objs(tmp, stamp)
                try:
                    os.rename(tmp, final)
                except OSError:       # another process made it, or a stale one is in the way
                    if (final / "key.txt").is_file() and (final / "key.txt").read_text() == stamp:
                        shutil.rmtree(tmp, ignore_errors=True)
                    else:
                        shutil.rmtree(final, ignore_errors=True)
                        os.rename(tmp, final)
            except OSError:
                final = Path(tempfile.mkdtemp(prefix="scmp-render-"))
                self._tmp_dirs.append(final)
                self._write_objs(final, stamp, into=True)
        self._obj_files = {i: final / n for i, n in names.items()}
        return self._obj_files

    def _write_objs(self, folder: Path, stamp: str, into: bool = False) -> None:
        if not into:
            folder.mkdir()
        for cls, m in self.mesh_set.meshes.items():
            verts = np.asarray(m.vertices, dtype=np.float64)
            faces = np.asarray(m.faces, dtype=np.int64)
            for r in self.mesh_set.records:
                if r.cls is not cls:
                    continue
                v = verts[r.vertex_start:r.vertex_stop]
                f = faces[r.face_start:r.face_stop] - r.vertex_start
                (folder / f"{r.index}.obj").write_text(obj_text(v, f))
        (folder / "key.txt").write_text(stamp)

    # --- the city look ------------------------------------------------------------------------
    @property
    def city_look(self):
        """The :class:`~scmp_sim.sim.look.city_look.CityLook` of a 'city' scene (built on first use:
        roof specs, ground cover (cached beside the mesh cache), height raster); None for 'plain'."""
        if self.look != "city":
            return None
        if self._city_look is None:
            t0 = time.perf_counter()
            cache = self.mesh_set.paths.directory.parent if self.mesh_set.paths is not None else None
            self._city_look = build_look(self.city, self.look_seed, cache_dir=cache, streets=self._streets)
            self.load_times["look"] = time.perf_counter() - t0
        return self._city_look

    def _look_dir(self) -> Path:
        if self._render_dir_arg is not None:
            return self._render_dir_arg
        entry = self.mesh_set.paths.directory
        return entry.parent / f"{entry.name}.look-v{LOOK_FORMAT_VERSION}-{self.city_look.key[:16]}"

    def _look_files(self):
        """(building objs, tree objs, atlas rows, folder) of the city look, written once per city
        and look (temp folder + rename, as the plain look's files; into a temporary folder removed
        on :meth:`close` if the cache is not writable), and read back from where they were written."""
        if getattr(self, "_look_file_cache", None) is not None:
            return self._look_file_cache
        look = self.city_look
        final = self._look_dir()
        stamp = f"{self.mesh_set.key}\n{look.key}\n"
        if not ((final / "key.txt").is_file() and (final / "key.txt").read_text() == stamp
                and (final / "files.json").is_file()):
            try:
                final.parent.mkdir(parents=True, exist_ok=True)
                tmp = final.parent / f".tmp-look-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
                _write_look_folder(look, tmp)
                (tmp / "key.txt").write_text(stamp)
                try:
                    os.rename(tmp, final)
                except OSError:
                    shutil.rmtree(final, ignore_errors=True)
                    os.rename(tmp, final)
            except OSError:         # the cache is not writable: a temporary folder, removed on close
                final = Path(tempfile.mkdtemp(prefix="scmp-look-"))
                self._tmp_dirs.append(final)
                _write_look_folder(look, final)
        m = json.loads((final / "files.json").read_text())     # where the files were written
        self._look_file_cache = ({int(i): final / n for i, n in m["buildings"].items()},
                                 [final / n for n in m["trees"]], int(m["rows"]), final)
        self._look_spheres = m.get("spheres", {})
        return self._look_file_cache

    def look_texture(self, kind: str, k: int) -> tuple[int, int]:
        """(building atlas, tree atlas) texture ids of the look's colour draw number ``k`` in the
        render client of ``kind`` (0: the scene's own colours; others are drawn on first use from
        (look_seed, k), so a data generator can give each image its own colours)."""
        rw = self.render_world(kind)
        if rw.textures is None:
            rw.textures = {}
        if k not in rw.textures:
            _, _, rows, folder = self._look_files()
            bp, tp = folder / f"atlas{k}.png", folder / f"trees{k}.png"
            if not (bp.is_file() and tp.is_file()):
                rng = atlas_seed(self.look_seed, k)
                write_png(bp, building_atlas(rows, rng))
                write_png(tp, tree_atlas(rng))
            bt = p.loadTexture(str(bp), physicsClientId=rw.client)
            tt = p.loadTexture(str(tp), physicsClientId=rw.client)
            if bt < 0 or tt < 0:
                raise RuntimeError(f"cannot load the look's atlas {bp}")
            rw.textures[k] = (bt, tt)
        return rw.textures[k]

    def look_rows(self) -> dict[int, int]:
        """Building index -> its row in the look's colour atlases."""
        return {i: r for r, i in enumerate(sorted(self.city_look.specs))}

    def look_atlas_image(self, k: int) -> np.ndarray:
        """The building atlas of colour draw ``k`` as an array (uint8 (H, 8, 3) RGB), as
        :meth:`look_texture` writes it."""
        cache = self.__dict__.setdefault("_atlas_images", {})
        if k not in cache:
            _, _, rows, _ = self._look_files()
            cache[k] = building_atlas(rows, atlas_seed(self.look_seed, k))
        return cache[k]

    def use_look_image(self, kind: str, image: np.ndarray, buildings=None) -> int:
        """Bind a building atlas given as an image (uint8 (H, 8, 3) RGB, rows as
        :meth:`look_rows`) to ``buildings`` (default all) in the render client of ``kind``; a
        new texture each call (for checks that re-colour per image, e.g. the colour-shortcut
        test). Returns the texture id."""
        rw = self.render_world(kind)
        folder = Path(tempfile.mkdtemp(prefix="scmp-atlas-"))
        self._tmp_dirs.append(folder)
        path = folder / "atlas.png"
        write_png(path, np.asarray(image, dtype=np.uint8))
        tex = p.loadTexture(str(path), physicsClientId=rw.client)
        if tex < 0:
            raise RuntimeError(f"cannot load the atlas {path}")
        bodies = rw.look_bodies or {}
        for i in (list(bodies) if buildings is None else [int(x) for x in buildings]):
            if i in bodies:
                p.changeVisualShape(bodies[i], -1, textureUniqueId=tex, physicsClientId=rw.client)
        return tex

    def use_look_colours(self, kind: str, k, buildings=None, trees: bool = True) -> None:
        """Bind colour draw ``k`` (one number, or one per building in ``buildings``) to the
        building bodies ``buildings`` (indices into city.buildings; default all) and, with
        ``trees``, the tree tiles (the first number's), in the render client of ``kind``."""
        rw = self.render_world(kind)
        bodies = rw.look_bodies or {}
        idx = list(bodies) if buildings is None else [int(i) for i in buildings]
        ks = [int(k)] * len(idx) if np.ndim(k) == 0 else [int(x) for x in k]
        for i, kk in zip(idx, ks):
            if i in bodies:
                p.changeVisualShape(bodies[i], -1, textureUniqueId=self.look_texture(kind, kk)[0], physicsClientId=rw.client)
        if trees and rw.tree_bodies:
            tt = self.look_texture(kind, ks[0] if ks else int(np.ravel(k)[0]))[1]
            for u in rw.tree_bodies:
                p.changeVisualShape(u, -1, textureUniqueId=tt, physicsClientId=rw.client)

    def _load_city_look(self, client: int, values: dict[int, int]) -> tuple[dict[int, int], tuple[int, ...]]:
        files, trees, _, _ = self._look_files()
        cull: list[tuple[int, list[float]]] = []
        bodies: dict[int, int] = {}
        for i, f in sorted(files.items()):
            vs = p.createVisualShape(p.GEOM_MESH, fileName=str(f), physicsClientId=client)
            if vs < 0:
                raise RuntimeError(f"cannot load the visual of building {i} from {f}")
            uid = p.createMultiBody(0, -1, vs, [0.0, 0.0, 0.0], physicsClientId=client)
            p.changeVisualShape(uid, -1, specularColor=[0.0, 0.0, 0.0], physicsClientId=client)
            bodies[i] = uid
            cull.append((uid, self._look_spheres.get(f.name)))
            values[uid] = i if self.city.buildings[i].cls is not BuildingClass.IGNORED else CLUTTER
        tree_bodies = []
        for f in trees:
            vs = p.createVisualShape(p.GEOM_MESH, fileName=str(f), physicsClientId=client)
            if vs < 0:
                raise RuntimeError(f"cannot load the trees from {f}")
            uid = p.createMultiBody(0, -1, vs, [0.0, 0.0, 0.0], physicsClientId=client)
            p.changeVisualShape(uid, -1, specularColor=[0.0, 0.0, 0.0], physicsClientId=client)
            tree_bodies.append(uid)
            values[uid] = CLUTTER
            cull.append((uid, self._look_spheres.get(f.name)))
        cull = [(u, sp) for u, sp in cull if sp is not None]
        self._cull_pending = (np.array([u for u, _ in cull], dtype=np.int64),
                              np.array([sp[:3] for _, sp in cull], dtype=float).reshape(-1, 3),
                              np.array([sp[3] for _, sp in cull], dtype=float))
        return bodies, tuple(tree_bodies)

    def cull(self, kind: str, eye, rotation, intrinsics) -> int:
        """City look: hide (alpha 0, which TinyRenderer skips outright) every building and tree
        body whose bounding sphere lies wholly outside the view frustum, and show the others;
        only bodies whose state changes are touched. Why: TinyRenderer transforms every
        triangle of every body in every frame, in view or not (over portland-gateway-100 a
        view of the sky costs 38 ms); a view sees a small part of a city. Returns the number
        of bodies in view."""
        rw = self.render_world(kind)
        c = rw.cull
        if c is None:
            return -1
        uids, centres, radii, shown = c
        vis = in_frustum(centres, radii, eye, rotation, intrinsics)
        for j in np.flatnonzero(vis != shown).tolist():
            p.changeVisualShape(int(uids[j]), -1, rgbaColor=[1.0, 1.0, 1.0, 1.0 if vis[j] else 0.0],
                                physicsClientId=rw.client)
        shown[:] = vis
        return int(vis.sum())

    def _load_render(self, client: int, kind: str, owned: bool, egl_plugin: int | None) -> RenderWorld:
        t0 = time.perf_counter()
        if self.look == "city":
            return self._load_render_city(client, kind, owned, egl_plugin, t0)
        files = self._obj_paths()
        t_files = time.perf_counter() - t0
        values: dict[int, int] = {}
        for r in self.mesh_set.records:
            rgba = (building_colour(r.cls, r.height) / 255.0).tolist()
            vs = p.createVisualShape(p.GEOM_MESH, fileName=str(files[r.index]), rgbaColor=rgba, physicsClientId=client)
            if vs < 0:
                raise RuntimeError(f"cannot load the visual of building {r.index} from {files[r.index]}")
            uid = p.createMultiBody(0, -1, vs, [0.0, 0.0, 0.0], physicsClientId=client)
            values[uid] = r.index
        # ground slab: top at z = 0
        x0, y0, x1, y1 = self.ground_extent()
        half = [(x1 - x0) / 2, (y1 - y0) / 2, 0.05]
        gvs = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(GROUND_RGBA), physicsClientId=client)
        g = p.createMultiBody(0, -1, gvs, [(x0 + x1) / 2, (y0 + y1) / 2, -0.05], physicsClientId=client)
        p.changeVisualShape(g, -1, specularColor=[0.0, 0.0, 0.0], physicsClientId=client)
        values[g] = GROUND
        uav = self._uav_visual_body(client, values)
        rw = RenderWorld(client, kind, _segmentation_lut(values), uav, owned, egl_plugin, 0.0, ground_body=g)
        return self._render_loaded(rw, t0, t_files)

    def _uav_visual_body(self, client: int, values: dict[int, int]) -> int | None:
        """The UAV's visual body on a render client (recorded as UAV in ``values``), if shown."""
        if not self.uav_visual:
            return None
        uav = self._uav_body(client)
        values[uav] = UAV
        return uav

    def _load_render_city(self, client: int, kind: str, owned: bool, egl_plugin: int | None, t0: float) -> RenderWorld:
        values: dict[int, int] = {}
        bodies, trees = self._load_city_look(client, values)
        t_files = time.perf_counter() - t0
        g = None                                    # no slab: the ground is computed (camera.Renderer)
        uav = self._uav_visual_body(client, values)
        uids, centres, radii = self._cull_pending
        rw = RenderWorld(client, kind, _segmentation_lut(values), uav, owned, egl_plugin, 0.0, ground_body=g,
                         look_bodies=bodies, tree_bodies=trees,
                         cull=(uids, centres, radii, np.ones(len(uids), dtype=bool)))
        self._render[kind] = rw
        self.use_look_colours(kind, 0)
        return self._render_loaded(rw, t0, t_files)

    def _render_loaded(self, rw: RenderWorld, t0: float, t_files: float) -> RenderWorld:
        """The end of both looks' loaders: ``rw.load_s`` (s since ``t0``, the load's start) and the
        load times ``render:<kind>`` (the whole load) and ``render:<kind>:files`` (``t_files`` s of
        it spent on the files) recorded, and the UAV's body put at the pose it has now."""
        rw.load_s = time.perf_counter() - t0
        self.load_times[f"render:{rw.kind}"] = rw.load_s
        self.load_times[f"render:{rw.kind}:files"] = t_files
        if rw.uav_body is not None:
            pos, q = self._uav_pose
            p.resetBasePositionAndOrientation(rw.uav_body, pos.tolist(), q.tolist(), physicsClientId=rw.client)
        return rw

    def _uav_body(self, client: int) -> int:
        """A simple M100 silhouette: centre box, two crossed arm bars (FLU body frame)."""
        try:
            a = load_airframe()
            sx, sy, sz = a.body.centre_size_m
            arm = a.body.arm_length_m
        except Exception:  # noqa: BLE001 - the silhouette is cosmetic
            sx, sy, sz, arm = 0.28, 0.28, 0.09, 0.325
        q1 = p.getQuaternionFromEuler([0, 0, math.pi / 4])
        q2 = p.getQuaternionFromEuler([0, 0, -math.pi / 4])
        vs = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_BOX, p.GEOM_BOX, p.GEOM_BOX],
            halfExtents=[[sx / 2, sy / 2, sz / 2], [arm, 0.015, 0.015], [arm, 0.015, 0.015]],
            rgbaColors=[list(UAV_RGBA)] * 3,
            visualFramePositions=[[0, 0, 0], [0, 0, 0.02], [0, 0, 0.02]],
            visualFrameOrientations=[[0, 0, 0, 1], list(q1), list(q2)], physicsClientId=client)
        return p.createMultiBody(0, -1, vs, [0.0, 0.0, -1000.0], physicsClientId=client)

    def set_uav_pose(self, position, quaternion) -> None:
        """Pose the UAV's visual body (ENU position, quaternion x, y, z, w body FLU -> ENU) in
        every render client; clients made later start at this pose."""
        pos = np.asarray(position, dtype=float).reshape(3)
        q = np.asarray(quaternion, dtype=float).reshape(4)
        self._uav_pose = (pos, q)
        for rw in self._render.values():
            if rw.uav_body is not None:
                p.resetBasePositionAndOrientation(rw.uav_body, pos.tolist(), q.tolist(), physicsClientId=rw.client)

    # --- the ground (what camera.Renderer fills in rather than rasterises) -------------------
    def ground_extent(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1), ENU m: the top face (z = 0) of the ground slab in the render clients,
        the city's bounds grown by ``ground_margin_m`` on every side."""
        if self._ground_extent is None:         # City.bounds() walks every footprint: once per scene
            b = self.city.bounds()
            mg = self.ground_margin_m
            cx, cy = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
            hx, hy = max(1.0, (b[2] - b[0]) / 2 + mg), max(1.0, (b[3] - b[1]) / 2 + mg)
            self._ground_extent = (cx - hx, cy - hy, cx + hx, cy + hy)
        return self._ground_extent

    @contextlib.contextmanager
    def ground_hidden(self, kind: str):
        """The render client of renderer ``kind`` with its ground slab moved 100 km down, out of
        every view, for the duration of the block (then put back)."""
        rw = self.render_world(kind)
        g = rw.ground_body
        if g is None:
            yield rw
            return
        pos, orn = p.getBasePositionAndOrientation(g, physicsClientId=rw.client)
        p.resetBasePositionAndOrientation(g, [pos[0], pos[1], -1e5], orn, physicsClientId=rw.client)
        try:
            yield rw
        finally:
            p.resetBasePositionAndOrientation(g, pos, orn, physicsClientId=rw.client)

    def ground_rgb(self, kind: str, light_direction, shadow: bool = False) -> np.ndarray | None:
        """The one RGB (uint8 (3,)) that renderer ``kind`` gives every ground pixel under
        ``light_direction`` without shadows, or None where it is not one colour (shadows on).

        Why one colour: the slab's top is a plane with one normal, one colour and no specular
        (``specularColor`` 0), lit by a directional light, so TinyRenderer's shading is the same
        at every pixel and from every view. Sampled once per client, light and ground colour
        (:meth:`set_ground_colour` forgets it) from a 4 x 4 render straight down onto the slab,
        half a margin outside the city where no building stands."""
        if shadow:
            return None
        key = (kind, tuple(float(x) for x in light_direction))
        if key in self._ground_rgb:
            return self._ground_rgb[key]
        if self.look == "city":
            return self._probe_light(key)
        rw = self.render_world(kind)
        x0, y0, _, _ = self.ground_extent()
        eye = [x0 + self.ground_margin_m / 2, y0 + self.ground_margin_m / 2, 10.0]   # 500 m out of the city
        view = p.computeViewMatrix(eye, [eye[0], eye[1], 0.0], [0.0, 1.0, 0.0])
        proj = p.computeProjectionMatrixFOV(10.0, 1.0, 1.0, 100.0)
        with quiet_native_output(rw.kind == "egl" and rw.frames < 3):
            _, _, rgba, _, _ = p.getCameraImage(
                4, 4, view, proj, lightDirection=key[1], shadow=0,
                renderer=p.ER_BULLET_HARDWARE_OPENGL if rw.kind == "egl" else p.ER_TINY_RENDERER,
                flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=rw.client)
        px = np.asarray(rgba, dtype=np.uint8).reshape(-1, 4)[:, :3]
        colour = px[0].copy() if (px == px[0]).all() else None
        self._ground_rgb[key] = colour
        return colour

    def _probe_light(self, key) -> np.ndarray:
        """City look: what TinyRenderer makes of a white level surface under light ``key[1]``
        (RGB uint8), from a 4 x 4 render of a white slab in a probe client of its own (the city's
        render clients hold no slab: the ground is computed)."""
        if getattr(self, "_probe", None) is None:
            c = p.connect(p.DIRECT)
            vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[100.0, 100.0, 0.05], rgbaColor=[1, 1, 1, 1], physicsClientId=c)
            b = p.createMultiBody(0, -1, vs, [0.0, 0.0, -0.05], physicsClientId=c)
            p.changeVisualShape(b, -1, specularColor=[0.0, 0.0, 0.0], physicsClientId=c)
            self._probe = c
        view = p.computeViewMatrix([0.0, 0.0, 10.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        proj = p.computeProjectionMatrixFOV(10.0, 1.0, 1.0, 100.0)
        _, _, rgba, _, _ = p.getCameraImage(4, 4, view, proj, lightDirection=key[1], shadow=0,
                                            renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK,
                                            physicsClientId=self._probe)
        colour = np.asarray(rgba, dtype=np.uint8).reshape(-1, 4)[0, :3].copy()
        if len(self._ground_rgb) > 4096:
            self._ground_rgb.clear()
        self._ground_rgb[key] = colour
        return colour

    def segmentation_to_buildings(self, seg_buffer, kind: str | None = None) -> np.ndarray:
        """PyBullet segmentation buffer (body unique id, or with
        ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX id + (link + 1) << 24; -1 background) of the
        render client of renderer ``kind`` (default: the only / first one) -> int32 array of
        building indices into city.buildings, -1 sky / none, -2 ground, -3 the UAV."""
        if not self._render:
            raise RuntimeError("no render client yet: render once or pass render_kind")
        rw = self._render[kind] if kind is not None else next(iter(self._render.values()))
        seg = np.asarray(seg_buffer).astype(np.int64, copy=False)
        uid = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
        ok = (uid >= 0) & (uid < len(rw.lut))
        out = np.full(seg.shape, SKY, dtype=np.int32)
        out[ok] = rw.lut[uid[ok]]
        return out

    # --- appearance (render clients only; physics and segmentation are untouched) ----------
    def _render_world_of(self, kind: str | None) -> RenderWorld:
        if kind is not None:
            return self.render_world(kind)
        if not self._render:
            raise RuntimeError("no render client yet: render once or pass render_kind")
        return next(iter(self._render.values()))

    def building_bodies(self, kind: str | None = None) -> dict[int, int]:
        """Building index (into ``city.buildings``) -> its visual body id in the render client
        of renderer ``kind`` (default: the only / first one; a given kind is made if needed)."""
        rw = self._render_world_of(kind)
        uids = np.nonzero(rw.lut >= 0)[0]
        return {int(rw.lut[u]): int(u) for u in uids}

    def set_building_colours(self, colours, kind: str | None = None) -> None:
        """Re-colour building visuals in one render client: ``colours`` maps building index ->
        RGBA (floats 0..1; RGB alone gets alpha 1). Unknown indices raise KeyError."""
        rw = self._render_world_of(kind)
        bodies = self.building_bodies(rw.kind)
        for i, c in dict(colours).items():
            rgba = [float(x) for x in c] + ([1.0] if len(c) == 3 else [])
            p.changeVisualShape(bodies[int(i)], -1, rgbaColor=rgba, physicsClientId=rw.client)

    def set_ground_colour(self, rgba, kind: str | None = None) -> None:
        """Colour of the ground slab in one render client (RGBA or RGB floats 0..1; default
        :data:`GROUND_RGBA`)."""
        rw = self._render_world_of(kind)
        c = [float(x) for x in rgba] + ([1.0] if len(rgba) == 3 else [])
        self._ground_rgb = {k: v for k, v in self._ground_rgb.items() if k[0] != rw.kind}
        for u in np.nonzero(rw.lut == GROUND)[0]:
            p.changeVisualShape(int(u), -1, rgbaColor=c, physicsClientId=rw.client)

    # --- lifetime -------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the render clients the scene made and remove its temporary files; the
        physics client (the caller's) is left connected."""
        if self.closed:
            return
        for rw in self._render.values():
            if rw.owned:
                disconnect(rw.client, quiet=rw.egl_plugin is not None)
        self._render.clear()
        disconnect(getattr(self, "_probe", None))
        self._probe = None
        for d in self._tmp_dirs:
            shutil.rmtree(d, ignore_errors=True)
        self.closed = True

    def __enter__(self) -> CityScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"CityScene({self.city.name!r}, {len(self.mesh_set)} buildings, "
                f"physics bodies {sorted(self.body_class)}, render {sorted(self._render)})")
