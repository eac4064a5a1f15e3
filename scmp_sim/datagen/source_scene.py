"""One source's world in PyBullet, ready to photograph: buildings, clutter, view culling, poses.

:class:`SourceScene` is a :class:`~scmp_sim.sim.scene.CityScene` (own physics client,
TinyRenderer render client) of one source's city, plus clutter bodies in the render client:
sheds and garages (the city's ignored buildings), trees and flat ground patches, placed once per
scene from a seed of the source spec (``crc32(spec)``). The segmentation reports clutter as sky /
none, so it is never labelled: the detector sees it as background. The images of one source
are rendered together on one scene (scene loads cost 0.1-0.7 s).

Poses (:meth:`SourceScene.sample_pose`, :class:`~scmp_sim.datagen.settings.PoseRanges`): camera
position uniform over the city's building extent (``city.bounds()``), altitude 20-120 m above
the ground but at least ``clearance_m`` (8 m) above every roof within 15 m, gimbal pitch uniform
in [-90, -30] deg, heading uniform, horizontal FOV uniform in [70, 92] deg.

View culling (:meth:`SourceScene.in_view`): bounding spheres against the view frustum, so that
:func:`~scmp_sim.datagen.appearance.randomise_appearance` re-colours only what may be seen
(about half the PyBullet calls).

Imports pybullet, shapely and trimesh at the top: this module builds scenes, nothing light
imports it; of this project: the data generator's settings, sources and poses, the simulator's
scene, render back end (disconnect) and look (flat normals), and the world's city, meshes and
synthetic street grids.
"""

from __future__ import annotations

import math
import time
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet as p
import shapely
import trimesh
from shapely.strtree import STRtree

from scmp_sim.datagen.poses import CameraPose, camera_pose
from scmp_sim.datagen.settings import CLASS_ID, Appearance, PoseRanges
from scmp_sim.datagen.sources import SYNTHETIC_SIZE_M, Source
from scmp_sim.sim.look.render_files import flat_normals
from scmp_sim.sim.render_backend import disconnect
from scmp_sim.sim.scene import CityScene
from scmp_sim.world.city import BuildingClass, WorldDataError
from scmp_sim.world.mesh import build_meshes, building_mesh
from scmp_sim.world.synthetic import synthetic_layout


def _flat_mesh(v: np.ndarray, f: np.ndarray):
    """Vertices, indices and normals for PyBullet's ``createVisualShape`` with one normal per face
    (flat shading, the render clients' :func:`~scmp_sim.sim.look.render_files.flat_normals`):
    every face gets its own three vertices, each carrying the face's normal."""
    return (v[f].reshape(-1, 3).tolist(), list(range(3 * len(f))), np.repeat(flat_normals(v, f), 3, axis=0).tolist())


def source_streets(spec: str):
    """The street grid of a synthetic source ('synthetic:<seed>', 'mixed:<seed>'), else None (the
    city look then takes the ground no yard covers for streets)."""
    kind, sep, arg = str(spec).partition(":")
    if sep and kind in ("synthetic", "mixed"):
        try:
            return synthetic_layout(int(arg), SYNTHETIC_SIZE_M).streets
        except ValueError:
            return None
    return None


class SourceScene:
    """One source's city in PyBullet: a :class:`CityScene` (own physics client, TinyRenderer
    render client) plus clutter bodies in the render client (sheds = the city's ignored
    buildings, trees, flat ground patches; placed once from a seed of the spec), which the
    segmentation reports as sky / none and so are never labelled. Close it (or use ``with``)."""

    def __init__(self, source: Source, cache_dir: str | Path | None = None, appearance: Appearance = Appearance()):
        self.source = source
        self.city = city = source.city
        t0 = time.perf_counter()
        self.client = p.connect(p.DIRECT)
        try:
            meshes = build_meshes(city, Path(cache_dir) if cache_dir is not None else None)
            self.look = appearance.look
            self.scene = CityScene(city, meshes, self.client, render_kind="tiny", uav_visual=False,
                                   look=appearance.look, look_seed=zlib.crc32(source.spec.encode()),
                                   streets=source_streets(source.spec))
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
            if appearance.look == "plain":        # the city look has its own garages, sheds and trees
                self._add_clutter(appearance)
            self.clutter_spheres = (np.array([c for c, _ in self._clutter_spheres], dtype=float).reshape(-1, 3),
                                    np.array([r for _, r in self._clutter_spheres], dtype=float))
        except BaseException:
            self.close()
            raise
        self.load_s = time.perf_counter() - t0

    # clutter ----------------------------------------------------------------------------------
    def _add_clutter(self, app: Appearance) -> None:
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
        sc = getattr(self, "scene", None)
        if sc is not None:
            sc.close()
        disconnect(getattr(self, "client", None))
        self.client = None

    def __enter__(self) -> SourceScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
