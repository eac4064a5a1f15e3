"""The rendered city as a city: roofs by building type, one colour distribution, streets, lawns,
trees and sun shadows, for the render clients of :class:`~scmp_sim.sim.scene.CityScene`.

Collision meshes stay plain extrusions (the physics client never sees any of this). What a
render client of the ``"city"`` look holds instead of flat-topped boxes on a grey plane:

* **Buildings** (every class, and the ignored garages and sheds): one visual body each from one
  OBJ file of :func:`scmp_sim.sim.look.roofs.render_geometry` (pitched gable / hip roofs with eaves
  for houses and duplexes, flat roofs with parapets, stair boxes and HVAC units for apartment
  blocks and commercial buildings, per-class probabilities in ``sim/look/roof_types.toml``; an OSM
  ``roof:shape`` tag wins). Each face carries a texture coordinate into a colour **atlas** (one
  row per building, one column per surface kind: wall, roof, second roof half, roof detail,
  trim), so walls, roof and equipment differ in colour inside one body. The atlas colours come
  from :mod:`scmp_sim.sim.look.materials`: the same distribution for every class. Why an atlas: a
  PyBullet visual body has one ``rgbaColor``; TinyRenderer honours a texture per body (and
  ignores ``changeTexture`` once bound), so a new look is a second atlas bound to the same body.
* **Trees**: low-poly crowns (:func:`scmp_sim.sim.look.ground_cover.tree_tiles`), merged per 100 m
  tile into one body each, coloured through a 16 x 16 tree atlas; they occlude roofs and yards.
  Garages, sheds and trees are segmentation :data:`~scmp_sim.vehicle.segmentation.CLUTTER`.
* **Ground** (never rasterised): each ground pixel's world (x, y) looks up the material raster
  of :func:`scmp_sim.sim.look.ground_cover.ground_cover` (streets, sidewalks, lawns, driveways,
  parking lots with stall markings, soil), coloured from :data:`materials.GROUND`, with a fixed
  per-cell grain, lit as TinyRenderer lights a level surface (:func:`compose`).
* **Shadows** (:func:`shadow_mask`): every pixel with a depth is un-projected and marched toward
  the sun through a 0.5 m height raster of the rendered roofs (exactly
  :func:`scmp_sim.sim.look.roofs.surface_height`) and tree crowns; a pixel that meets something is
  in shadow and keeps ``1 - shadow_strength`` of its light. TinyRenderer's own shadow map draws
  a straight-edged band at city scale, so it is not used.

Everything is seeded (``seed``: roof forms, colours, ground, trees) and a pure function of the
city and the seed. Units: metres, local ENU. Imports numpy, numba, :mod:`scmp_sim.world.city`
and its siblings in :mod:`scmp_sim.sim.look` (roofs, ground_cover, materials, render_files); not
pybullet (:mod:`scmp_sim.sim.scene` loads the files).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from scmp_sim.world.city import City

from . import materials
from .ground_cover import MATERIALS, GroundCover, cached_ground_cover, ground_cover, tree_tiles
from .render_files import obj_text
from .roofs import SURFACES, RoofSpec, load_roof_table, render_geometry, roof_spec, surface_height

#: Bump when the files a look writes change: old render folders go stale.
LOOK_FORMAT_VERSION = 2
#: Height raster cell (m): the shadows' resolution.
HEIGHT_CELL_M = 0.5
#: Atlas width (texels): one column per surface kind (5 used), a power of two.
ATLAS_WIDTH = 8
#: Tree atlas side (texels): 256 crown colours.
TREE_ATLAS = 16


def _atlas_height(n: int) -> int:
    return 1 << max(1, int(math.ceil(math.log2(max(n, 2)))))


def _uv(col: int, row: int, width: int, height: int) -> tuple[float, float]:
    """Texture coordinate of a texel's centre (OBJ v runs up; image rows run down)."""
    return (col + 0.5) / width, 1.0 - (row + 0.5) / height


@dataclass(frozen=True, eq=False)
class HeightRaster:
    """Top of everything rendered (roofs, equipment, tree crowns), float32 (ny, nx) metres, row 0
    = southmost; ``coarse``: the maximum over blocks of ``block`` x ``block`` cells (the march
    skips a block whose maximum is below the ray)."""

    origin: tuple[float, float]
    cell_m: float
    top: np.ndarray
    coarse: np.ndarray
    block: int = 16


def height_raster(city: City, specs: dict[int, RoofSpec], ground: GroundCover, cell_m: float = HEIGHT_CELL_M) -> HeightRaster:
    """The :class:`HeightRaster` over the ground cover's extent."""
    x0, y0 = ground.origin
    gy, gx = ground.materials.shape
    nx = int(math.ceil(gx * ground.cell_m / cell_m))
    ny = int(math.ceil(gy * ground.cell_m / cell_m))
    top = np.zeros((ny, nx), dtype=np.float32)
    for i, spec in specs.items():
        b = city.buildings[i]
        bx0, by0, bx1, by1 = b.footprint.bounds
        pad = 1.5
        c0, c1 = max(0, int((bx0 - pad - x0) / cell_m)), min(nx, int((bx1 + pad - x0) / cell_m) + 1)
        r0, r1 = max(0, int((by0 - pad - y0) / cell_m)), min(ny, int((by1 + pad - y0) / cell_m) + 1)
        if c1 <= c0 or r1 <= r0:
            continue
        xs = x0 + (np.arange(c0, c1) + 0.5) * cell_m
        ys = y0 + (np.arange(r0, r1) + 0.5) * cell_m
        X, Y = np.meshgrid(xs, ys)
        z = surface_height(b, spec, X.ravel(), Y.ravel()).reshape(X.shape)
        z = np.where(np.isfinite(z), z, 0.0).astype(np.float32)
        np.maximum(top[r0:r1, c0:c1], z, out=top[r0:r1, c0:c1])
    t = ground.trees
    for k in range(len(t.x)):
        r = float(t.crown_radius_m[k])
        c0, c1 = max(0, int((t.x[k] - r - x0) / cell_m)), min(nx, int((t.x[k] + r - x0) / cell_m) + 1)
        r0, r1 = max(0, int((t.y[k] - r - y0) / cell_m)), min(ny, int((t.y[k] + r - y0) / cell_m) + 1)
        if c1 <= c0 or r1 <= r0:
            continue
        xs = x0 + (np.arange(c0, c1) + 0.5) * cell_m
        ys = y0 + (np.arange(r0, r1) + 0.5) * cell_m
        d = np.hypot(xs[None, :] - t.x[k], ys[:, None] - t.y[k]) / r
        base, tp = float(t.crown_base_m[k]), float(t.top_m[k])
        if int(t.kind[k]) == 1:        # conifer: a cone from the crown base to the top
            z = tp - (tp - base) * d
        else:                          # broadleaf: the upper half of an ellipsoid
            zc, a = (base + tp) / 2, (tp - base) / 2
            z = zc + a * np.sqrt(np.clip(1.0 - d * d, 0.0, 1.0))
        z = np.where(d <= 1.0, z, 0.0).astype(np.float32)
        np.maximum(top[r0:r1, c0:c1], z, out=top[r0:r1, c0:c1])
    blk = 16
    py, px = (-ny) % blk, (-nx) % blk
    padded = np.pad(top, ((0, py), (0, px)))
    coarse = padded.reshape(padded.shape[0] // blk, blk, padded.shape[1] // blk, blk).max(axis=(1, 3))
    return HeightRaster((float(x0), float(y0)), float(cell_m), top, np.ascontiguousarray(coarse), blk)


def shadow_mask(h: HeightRaster, points: np.ndarray, sun) -> np.ndarray:
    """Boolean per point (n, 3), ENU m: whether the ray from the point toward the sun (``sun``:
    ENU vector toward it) meets a roof or crown of the height raster (from 0.6 m out, so that a
    wall facing the sun does not shadow itself): the test the renderer's pass makes per pixel."""
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    s = np.asarray(sun, dtype=np.float64).reshape(3)
    out = np.zeros(len(pts), dtype=np.bool_)
    if len(pts) == 0 or s[2] <= 0 or math.hypot(s[0], s[1]) < 1e-9:
        return out
    s = s / np.linalg.norm(s)
    _shadow_points(pts, h.top, h.coarse, h.block, h.origin[0], h.origin[1], h.cell_m, s, out)
    return out


@numba.njit(parallel=True, cache=True)
def _shadow_points(pts, top, coarse, blk, x0, y0, cell, sun, out):   # pragma: no cover - numba
    hor = math.sqrt(sun[0] * sun[0] + sun[1] * sun[1])
    hmax = 0.0
    for i in range(coarse.shape[0]):
        for j in range(coarse.shape[1]):
            hmax = max(hmax, coarse[i, j])
    for i in numba.prange(pts.shape[0]):
        out[i] = _blocked(pts[i, 0], pts[i, 1], pts[i, 2], top, coarse, blk, x0, y0, cell,
                          sun[0] / hor, sun[1] / hor, sun[2] / hor, hmax)


@numba.njit(inline="always")
def _hash01(ix, iy, salt):   # pragma: no cover - numba
    """A fixed pseudo-random value in [-1, 1] for an integer cell (ix, iy) and a salt."""
    h = (np.int64(ix) * np.int64(73856093)) ^ (np.int64(iy) * np.int64(19349663)) ^ (np.int64(salt) * np.int64(83492791))
    h = (h ^ (h >> np.int64(13))) * np.int64(1274126177)
    h = h ^ (h >> np.int64(16))
    return (np.float64(h & np.int64(0xFFFF)) / 32767.5) - 1.0


@numba.njit(inline="always")
def _smooth01_row(x, y, scale, salt, cache, k):   # pragma: no cover - numba
    """Value noise in [-1, 1] at (x, y) m: the cell hash on a ``scale`` m lattice, bilinearly
    blended (smoothstep weights), the lattice cell's four hashes kept in row ``k`` of ``cache``
    (float64 (n, 6): ix, iy, then the four hashes; NaN: none yet) while neighbouring pixels of an
    image row fall in the same cell. Why: a ground pixel covers a few cm to a few dm, a lattice
    cell 0.3 to 4 m, so most pixels repeat their neighbour's hashes, which were most of the
    ground's cost; the arithmetic is the same, so are the pixels."""
    fx, fy = x / scale, y / scale
    ix, iy = math.floor(fx), math.floor(fy)
    tx, ty = fx - ix, fy - iy
    tx, ty = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)
    if cache[k, 0] != ix or cache[k, 1] != iy:
        cache[k, 0], cache[k, 1] = ix, iy
        cache[k, 2] = _hash01(ix, iy, salt)
        cache[k, 3] = _hash01(ix + 1, iy, salt)
        cache[k, 4] = _hash01(ix, iy + 1, salt)
        cache[k, 5] = _hash01(ix + 1, iy + 1, salt)
    a, b, c, d = cache[k, 2], cache[k, 3], cache[k, 4], cache[k, 5]
    return (a * (1 - tx) + b * tx) * (1 - ty) + (c * (1 - tx) + d * tx) * ty


@numba.njit(inline="always")
def _blocked(x, y, z, top, coarse, blk, x0, y0, cell, ux, uy, uz, hmax):   # pragma: no cover - numba
    ny, nx = top.shape
    t = 0.6
    step = 0.75 * cell
    z = z + 0.05
    while True:
        zz = z + uz * t
        if zz > hmax:
            return False
        c = int(math.floor((x + ux * t - x0) / cell))
        r = int(math.floor((y + uy * t - y0) / cell))
        if c < 0 or r < 0 or c >= nx or r >= ny:
            return False
        if coarse[r // blk, c // blk] < zz:
            t += blk * cell * 0.5
            continue
        if top[r, c] > zz:
            return True
        t += step


@numba.njit(parallel=True, cache=True)
def _compose(rgb, depth, fill, skip, eye, rot, fx, fy, cx, cy, v0, mats, gx0, gy0, gcell, palette, soft, grain, seed,
             light, top, coarse, blk, hx0, hy0, hcell, sun, shadows, strength, default_mat, sky,
             paint_sky):   # pragma: no cover - numba
    h, w = depth.shape
    gny, gnx = mats.shape
    hor = math.sqrt(sun[0] * sun[0] + sun[1] * sun[1])
    do_shadow = shadows and sun[2] > 0 and hor > 1e-6
    ux = sun[0] / hor if do_shadow else 0.0
    uy = sun[1] / hor if do_shadow else 0.0
    uz = sun[2] / hor if do_shadow else 0.0
    hmax = 0.0
    for i in range(coarse.shape[0]):
        for j in range(coarse.shape[1]):
            hmax = max(hmax, coarse[i, j])
    keep = 1.0 - strength
    pts = np.empty((h, w, 3), dtype=np.float64)
    ok = np.zeros((h, w), dtype=np.bool_)
    for v in numba.prange(h):
        ry = (v + v0 + 0.5 - cy) / fy          # v0: the first row's index in the whole frame
        cache = np.full((4, 6), np.nan)           # this row's lattice cells of the four noises
        for u in range(w):
            d = depth[v, u]
            if not math.isfinite(d):
                if paint_sky:
                    for k in range(3):
                        rgb[v, u, k] = sky[v, k]
                continue
            if skip[v, u]:
                continue
            rx = (u + 0.5 - cx) / fx
            px = eye[0] + d * (rot[0, 0] * rx + rot[0, 1] * ry + rot[0, 2])
            py = eye[1] + d * (rot[1, 0] * rx + rot[1, 1] * ry + rot[1, 2])
            pz = eye[2] + d * (rot[2, 0] * rx + rot[2, 1] * ry + rot[2, 2])
            pts[v, u, 0], pts[v, u, 1], pts[v, u, 2] = px, py, pz
            ok[v, u] = True
            if fill[v, u]:
                # the material at a point moved by up to 0.3 m of smooth noise: edges between
                # materials wander as real ones do instead of following the raster's 0.5 m steps
                jx = 0.3 * _smooth01_row(px, py, 0.8, seed + 3, cache, 0)
                jy = 0.3 * _smooth01_row(px, py, 0.8, seed + 4, cache, 1)
                c = int(math.floor((px + jx - gx0) / gcell))
                r = int(math.floor((py + jy - gy0) / gcell))
                m = default_mat
                if c >= 0 and r >= 0 and c < gnx and r < gny:
                    m = mats[r, c]
                pts[v, u, 0], pts[v, u, 1] = px + jx, py + jy     # shadow edges on the ground wander too
                fine = _smooth01_row(px, py, 0.3, seed + 1, cache, 2)
                patch = _smooth01_row(px, py, 4.0, seed + 2, cache, 3)
                g = 1.0 + grain * fine + (1.6 if soft[m] else 0.4) * grain * patch
                for k in range(3):
                    val = palette[m, k] * g
                    val = min(max(val, 0.0), 1.0) * light[k]
                    rgb[v, u, k] = np.uint8(min(255.0, val + 0.5))
    if not do_shadow:
        return
    # shadows: marched at every other pixel of every other row, then each remaining pixel takes
    # its even neighbours' answer where they agree and lie at about its depth, else is marched
    sh = np.zeros((h, w), dtype=np.int8)          # 0 unknown, 1 lit, 2 shadow
    for v in numba.prange((h + 1) // 2):
        vv = 2 * v
        for uu in range(0, w, 2):
            if ok[vv, uu]:
                hit = _blocked(pts[vv, uu, 0], pts[vv, uu, 1], pts[vv, uu, 2], top, coarse, blk, hx0, hy0, hcell,
                               ux, uy, uz, hmax)
                sh[vv, uu] = 2 if hit else 1
    for v in numba.prange(h):
        v0 = v - (v % 2)
        v1 = min(v0 + 2, h - 1 - ((h - 1) % 2)) if v % 2 == 1 else v0
        for u in range(w):
            if not ok[v, u] or sh[v, u] != 0:
                continue
            u0 = u - (u % 2)
            u1 = u0 + 2 if (u % 2 == 1 and u0 + 2 < w) else u0
            d = depth[v, u]
            first = sh[v0, u0]
            same = first != 0 and abs(depth[v0, u0] - d) <= 0.03 * d
            for q in range(1, 4):
                a = v0 if q == 1 else v1
                b = u1 if q != 2 else u0
                sv = sh[a, b]
                if sv != first or abs(depth[a, b] - d) > 0.03 * d:
                    same = False
            if same:
                sh[v, u] = first + 2          # 3 lit, 4 shadow: copied (kept apart from the marched)
            else:
                hit = _blocked(pts[v, u, 0], pts[v, u, 1], pts[v, u, 2], top, coarse, blk, hx0, hy0, hcell,
                               ux, uy, uz, hmax)
                sh[v, u] = 6 if hit else 5
    for v in numba.prange(h):
        for u in range(w):
            x = sh[v, u]
            if x == 2 or x == 4 or x == 6:
                for k in range(3):
                    rgb[v, u, k] = np.uint8(rgb[v, u, k] * keep + 0.5)


def compose(look: "CityLook", rgb: np.ndarray, depth: np.ndarray, fill: np.ndarray, skip: np.ndarray, eye, rot,
            k, light_rgb, sun, sky: np.ndarray | None = None, row0: int = 0) -> None:
    """In place on ``rgb`` (uint8 HxWx3): the ground pixels ``fill`` coloured from the ground cover
    (the material a little off the point, by smooth noise of up to 0.3 m, so that edges between
    materials do not follow the raster's steps; its colour with a fixed grain of smooth 0.3 m and
    4 m noise, times ``light_rgb``:
    what the renderer gives a white level surface under this light, 0..255), then every pixel
    with a finite depth but ``skip`` darkened by ``look.shadow_strength`` where the ray toward
    ``sun`` meets the height raster (as :func:`shadow_mask`). ``sky``: uint8 (H, 3), each row's
    sky colour, given to every pixel of infinite depth (in the same pass: a numpy mask and
    gather over the frame cost as much again as the ground). One numba pass over the frame.
    ``row0``: the arrays are rows ``row0..`` of a frame of intrinsics ``k`` (a band of it, see
    ``scmp_sim.sim.render_split``): each pixel's ray is computed from its row in that frame,
    to the bit as the whole frame computes it; ``sky`` holds the band's rows."""
    g, hr = look.ground, look.heights
    paint_sky = sky is not None
    sky = np.ascontiguousarray(sky, dtype=np.uint8).reshape(-1, 3) if paint_sky else np.zeros((1, 3), dtype=np.uint8)
    soft = np.zeros(len(look.ground_colours), dtype=np.bool_)
    soft[look._soft_ids] = True
    _compose(rgb, np.ascontiguousarray(depth, dtype=np.float32), np.ascontiguousarray(fill), np.ascontiguousarray(skip),
             np.asarray(eye, dtype=np.float64).reshape(3), np.ascontiguousarray(rot, dtype=np.float64).reshape(3, 3),
             float(k.fx), float(k.fy), float(k.cx), float(k.cy), int(row0), g.materials, float(g.origin[0]), float(g.origin[1]),
             float(g.cell_m), np.ascontiguousarray(look.ground_colours, dtype=np.float64), soft, float(look.grain),
             int(look.seed) & 0xFFFFFF, np.asarray(light_rgb, dtype=np.float64).reshape(3), hr.top, hr.coarse, int(hr.block),
             float(hr.origin[0]), float(hr.origin[1]), float(hr.cell_m),
             np.asarray(sun, dtype=np.float64).reshape(3) / max(1e-12, float(np.linalg.norm(sun))),
             bool(look.shadows), float(look.shadow_strength), int(MATERIALS.index("grass")), sky, paint_sky)


@dataclass(eq=False)
class CityLook:
    """The look of one city: roof specs per rendered building (ignored ones included), the ground
    cover, the height raster, and the appearance knobs a renderer reads per frame.

    ground_colours: RGB 0..1 per ground material (settable per frame: the data generator draws
    them per image); shadow_strength: share of the light a shadow takes (0.45 default: sun and
    sky light of a clear day, estimate); grain: amplitude of the ground's per-cell grain."""

    city: City
    seed: int
    specs: dict[int, RoofSpec]
    ground: GroundCover
    heights: HeightRaster
    ground_colours: np.ndarray
    shadow_strength: float = 0.45
    grain: float = 0.07
    shadows: bool = True
    key: str = ""
    rendered: tuple[int, ...] = field(default=())

    @property
    def _soft_ids(self) -> np.ndarray:
        return np.array([MATERIALS.index(m) for m in ("grass", "lawn", "soil") if m in MATERIALS])


def roof_specs(city: City, seed: int, table=None) -> dict[int, RoofSpec]:
    """Roof spec per building index (every building, ignored ones included; those whose
    footprint cannot be meshed are left out)."""
    table = table or load_roof_table()
    out = {}
    for i, b in enumerate(city.buildings):
        try:
            out[i] = roof_spec(b, seed, table)
        except (ValueError, ArithmeticError):
            continue
    return out


def build_look(city: City, seed: int = 0, *, cache_dir: str | Path | None = None, streets=None) -> CityLook:
    """The city's look (roof specs, ground cover (cached under ``cache_dir`` when given),
    height raster, default ground colours from ``seed``)."""
    specs = roof_specs(city, seed)
    if cache_dir is not None:
        ground = cached_ground_cover(city, cache_dir, streets=streets, seed=seed)
    else:
        ground = ground_cover(city, streets=streets, seed=seed)
    heights = height_raster(city, specs, ground)
    rng = np.random.default_rng([seed, 0x6C00])
    colours = materials.ground_palette(rng, MATERIALS)
    key = hashlib.sha256(f"{LOOK_FORMAT_VERSION}|{ground.key}|{seed}|{len(specs)}".encode()).hexdigest()
    return CityLook(city, seed, specs, ground, heights, colours, key=key)


# --- files for the render clients ---------------------------------------------------------------

def building_atlas(n_rows: int, rng: np.random.Generator) -> np.ndarray:
    """uint8 (H, ATLAS_WIDTH, 3) RGB atlas: row i holds building slot i's colour per surface kind."""
    h = _atlas_height(n_rows)
    cols = materials.surface_colours(rng, h, SURFACES)
    img = np.zeros((h, ATLAS_WIDTH, 3), dtype=np.uint8)
    img[:, :len(SURFACES)] = np.round(cols * 255).astype(np.uint8)
    return img


def tree_atlas(rng: np.random.Generator) -> np.ndarray:
    """uint8 (16, 16, 3) RGB: 256 crown colours."""
    c = materials.draw_colours(rng, materials.TREE, materials.TREE_WEIGHTS, TREE_ATLAS * TREE_ATLAS)
    return np.round(c * 255).astype(np.uint8).reshape(TREE_ATLAS, TREE_ATLAS, 3)


def _sphere(v: np.ndarray) -> list[float]:
    lo, hi = v.min(axis=0), v.max(axis=0)
    return [*((lo + hi) / 2).round(4).tolist(), round(float(np.linalg.norm(hi - lo) / 2) + 1e-3, 4)]


def write_look_files(look: CityLook, folder: Path) -> tuple[dict[int, Path], list[Path], int, dict[str, list[float]]]:
    """OBJ per rendered building (row = its slot in the atlas) and per tree tile into ``folder``.
    Returns ({building index: obj}, [tree tile objs], atlas rows, {file name: bounding sphere
    (cx, cy, cz, r)})."""
    spheres: dict[str, list[float]] = {}
    folder.mkdir(parents=True, exist_ok=True)
    idx = sorted(look.specs)
    h = _atlas_height(len(idx))
    files: dict[int, Path] = {}
    for row, i in enumerate(idx):
        try:
            g = render_geometry(look.city.buildings[i], look.specs[i])
        except (ValueError, ArithmeticError):
            continue
        if len(g.faces) == 0:
            continue
        kinds = np.unique(g.surface)
        uv = np.array([_uv(int(s), row, ATLAS_WIDTH, h) for s in kinds])
        face_uv = np.searchsorted(kinds, g.surface)
        path = folder / f"b{i}.obj"
        path.write_text(obj_text(np.asarray(g.vertices, float), np.asarray(g.faces, np.int64), uv, face_uv))
        spheres[path.name] = _sphere(np.asarray(g.vertices, float))
        files[i] = path
    trees = []
    for k, (v, f, tree) in enumerate(tree_tiles(look.ground.trees, seed=look.seed)):
        if len(f) == 0:
            continue
        slots = np.asarray(tree, dtype=np.int64) % (TREE_ATLAS * TREE_ATLAS)
        kinds = np.unique(slots)
        uv = np.array([_uv(int(s) % TREE_ATLAS, int(s) // TREE_ATLAS, TREE_ATLAS, TREE_ATLAS) for s in kinds])
        path = folder / f"trees{k}.obj"
        path.write_text(obj_text(np.asarray(v, float), np.asarray(f, np.int64), uv, np.searchsorted(kinds, slots)))
        spheres[path.name] = _sphere(np.asarray(v, float))
        trees.append(path)
    return files, trees, h, spheres


def in_frustum(centres: np.ndarray, radii: np.ndarray, eye, rot, k, margin: float = 1.0) -> np.ndarray:
    """Conservative view-frustum test of bounding spheres (False only for spheres wholly outside
    the pinhole frustum of intrinsics ``k`` at ``eye`` with ``rot`` optical -> ENU)."""
    if len(radii) == 0:
        return np.zeros(0, dtype=bool)
    q = (np.asarray(centres, dtype=float) - np.asarray(eye, dtype=float).reshape(1, 3)) @ np.asarray(rot, dtype=float).reshape(3, 3)
    r = np.asarray(radii, dtype=float) + margin
    ok = (q[:, 2] > k.near - r) & (q[:, 2] < k.far + r)
    for a, f, cc, size in ((0, k.fx, k.cx, k.width), (1, k.fy, k.cy, k.height)):
        ok &= (f * q[:, a] + cc * q[:, 2]) / math.hypot(f, cc) > -r
        ok &= ((size - cc) * q[:, 2] - f * q[:, a]) / math.hypot(f, size - cc) > -r
    return ok


def atlas_seed(seed: int, k: int) -> np.random.Generator:
    """The generator of look ``seed``'s atlas number ``k`` (0: the scene's own colours)."""
    return np.random.default_rng([seed, k, 0xA71A])
