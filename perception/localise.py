"""Monocular localisation: a 2D box in a frame + the camera pose -> where the building stands.

No depth image is used (a real camera has none): the height of what the box shows comes from a
per-class prior (:class:`HeightPriors`), and the ground is the plane ``z = ground_z``.

Conventions (those of ``scmp_sim.vehicle``, restated here so that nothing is imported from it):

* ENU metres (east, north, up) in the world's local frame.
* The camera optical frame is x right, y down, z forward; ``CameraModel.R`` maps optical
  vectors to ENU and ``CameraModel.C`` is the camera centre in ENU.
* Pixel coordinates are continuous: pixel (column i, row j) covers [i, i + 1) x [j, j + 1)
  and its centre is (i + 0.5, j + 0.5); a continuous point (u, v) is seen along the ray
  ``R K^-1 (u, v, 1)``. A box ``(x1, y1, x2, y2)`` spans [x1, x2) x [y1, y2): the tight box of
  mask pixels with columns a..b and rows c..d is (a, c, b + 1, d + 1).

Estimators (``method`` of :func:`localise_box`; the footprint centre is what is wanted):

* ``'roof-centre'``: the ray through the box centre meets the class-prior roof plane
  ``z = ground_z + h``. Looking down, most of a building's image is its roof, so this is
  close to the footprint centre; the walls in view pull it toward the camera by about
  ``d h / (2 (H - h))`` (offset d, camera height H above the ground).
* ``'ground-bottom'``: the ray through the bottom-centre of the box meets the ground. For
  oblique views the bottom edge is the foot of the nearest wall: the point lies about half
  the building's depth short of the centre, and is wrong whenever the foot is hidden.
* ``'prism'`` (default): the building is modelled as a box-shaped prism, an ENU-aligned
  rectangle footprint (centre px, py, half-sizes a, b) from the ground to the prior roof
  height; the four box edges are fitted by the image bounding box of the prism's eight
  corners (Levenberg-Marquardt from the ``'roof-centre'`` estimate). This removes the wall
  bias of both estimators above at every pitch, and gives the footprint rectangle too. A box
  edge on the image border (a truncated building) is left out of the fit, with a weak pull of
  the half-sizes toward the roof-plane box instead. Where the fit fails (corners behind the
  camera, no convergence) it falls back to ``'roof-centre'`` and says so in ``method``.

Uncertainty (``Localisation.cov``, 3x3 ENU, m^2): first-order propagation of box-edge noise
(``sigma_px`` per edge) and of the roof height prior's spread (``HeightPriors.sigma``; for
``'roof-centre'`` and ``'ground-centre'`` plus h / 2 for the wall bias), plus a model floor (``sigma_model_m`` +
``sigma_model_frac`` x footprint size). The height term is about tan(off-nadir angle) x sigma_h,
the pixel term about range / f / cos(off-nadir): both grow with range and obliqueness. On the
rendered Portland frames the prism covariance is conservative (median Mahalanobis distance of
the error 0.5, against 1.18 for a calibrated 2-D Gaussian; 99 % inside the 95 % ellipse).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .types import CLASS_ALIASES, canonical_class  # noqa: F401 - CLASS_ALIASES re-exported


# --- camera and grid -----------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated pinhole camera at a pose: K (3x3), R (optical -> ENU), C (centre, ENU m)."""

    K: np.ndarray
    R: np.ndarray
    C: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        C = np.asarray(self.C, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(R)) and np.all(np.isfinite(C))):
            raise ValueError("camera K, R and C must be finite")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
            raise ValueError("camera rotation R must be orthonormal")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "Kinv", np.linalg.inv(K))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @staticmethod
    def from_intrinsics(intrinsics: Any, rotation, position) -> CameraModel:
        """From anything with fx, fy, cx, cy, width, height (e.g. ``scmp_sim.vehicle.CameraIntrinsics``)."""
        k = intrinsics
        K = np.array([[float(k.fx), 0.0, float(k.cx)], [0.0, float(k.fy), float(k.cy)], [0.0, 0.0, 1.0]])
        return CameraModel(K, rotation, position, int(k.width), int(k.height))

    @staticmethod
    def from_frame(frame: Any) -> CameraModel:
        """From a frame-like object with ``intrinsics``, ``rotation`` and ``position`` (duck-typed:
        ``scmp_sim.vehicle.CameraFrame`` qualifies)."""
        return CameraModel.from_intrinsics(frame.intrinsics, frame.rotation, frame.position)

    def rays(self, uv) -> np.ndarray:
        """Unit ENU directions (N, 3) of the rays through continuous pixels uv (N, 2) or (2,)."""
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        h = np.concatenate([uv, np.ones((len(uv), 1))], axis=1)
        d = (h @ self.Kinv.T) @ self.R.T
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def project(self, points) -> np.ndarray:
        """Continuous pixels (N, 2) of ENU points (N, 3); nan for points not in front."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        cam = (p - self.C) @ self.R                    # rows: R^T (X - C)
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = cam @ self.K.T
            uv = uvw[:, :2] / uvw[:, 2:3]
        uv[cam[:, 2] <= 1e-9] = np.nan
        return uv

    def depth_of(self, points) -> np.ndarray:
        """Distance along the optical axis of ENU points (N,)."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        return (p - self.C) @ self.R[:, 2]

    def sees(self, points, margin_px: float = 0.0, max_range_m: float = math.inf) -> np.ndarray:
        """Whether ENU points project inside the image (``margin_px`` in from its border) and
        lie within ``max_range_m`` of the camera (occlusion is not considered)."""
        uv = self.project(points)
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        rng = np.linalg.norm(p - self.C, axis=1)
        with np.errstate(invalid="ignore"):
            ok = ((uv[:, 0] >= margin_px) & (uv[:, 0] <= self.width - margin_px)
                  & (uv[:, 1] >= margin_px) & (uv[:, 1] <= self.height - margin_px))
        return ok & np.isfinite(uv).all(axis=1) & (rng <= max_range_m)


@dataclass(frozen=True)
class GridFrame:
    """The planner's grid in the local frame, as ``scmp_sim.world.grid.GridSpec`` lays it out:
    cell (i, j, k) spans east [e0 + i c, e0 + (i+1) c), north [n0 + j c, ...), up [k c, ...)."""

    origin_east: float
    origin_north: float
    cell_size: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        if not (self.cell_size > 0 and math.isfinite(self.cell_size)):
            raise ValueError(f"cell size must be > 0, got {self.cell_size}")
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        if len(self.shape) != 3 or min(self.shape) < 1:
            raise ValueError(f"grid shape must be three positive integers, got {self.shape}")

    @staticmethod
    def from_spec(spec: Any) -> GridFrame:
        """From anything with ``origin`` (east, north), ``cell_size`` and ``shape``, or with a
        ``.spec`` that has them (``GridSpec`` / ``GridMap`` qualify)."""
        s = getattr(spec, "spec", spec)
        return GridFrame(float(s.origin[0]), float(s.origin[1]), float(s.cell_size), tuple(s.shape))

    def cell_of(self, enu) -> np.ndarray:
        """Integer cells (..., 3) holding ENU points (..., 3) (may lie outside the grid)."""
        p = np.asarray(enu, dtype=np.float64)
        c = self.cell_size
        return np.stack([np.floor((p[..., 0] - self.origin_east) / c), np.floor((p[..., 1] - self.origin_north) / c),
                         np.floor(p[..., 2] / c)], axis=-1).astype(np.int64)

    def cell_centre(self, cell) -> np.ndarray:
        q = np.asarray(cell, dtype=np.float64)
        c = self.cell_size
        return np.stack([self.origin_east + (q[..., 0] + 0.5) * c, self.origin_north + (q[..., 1] + 0.5) * c,
                         (q[..., 2] + 0.5) * c], axis=-1)

    def continuous_cell(self, enu) -> np.ndarray:
        """ENU points in cell units, cell centres at integers (the grid planner's positions)."""
        p = np.asarray(enu, dtype=np.float64)
        c = self.cell_size
        return np.stack([(p[..., 0] - self.origin_east) / c - 0.5, (p[..., 1] - self.origin_north) / c - 0.5,
                         p[..., 2] / c - 0.5], axis=-1)

    def in_bounds(self, cell) -> np.ndarray:
        q = np.asarray(cell)
        return np.all((q >= 0) & (q < np.array(self.shape)), axis=-1)

    def layers_for_height(self, top_m: float, base_m: float = 0.0) -> range:
        """Layers a building from base to top occupies (GridMap rule), clipped to the grid."""
        c = self.cell_size
        k0 = max(int(math.floor(base_m / c)), 0)
        k1 = min(int(math.ceil(top_m / c)) - 1, self.shape[2] - 1)
        return range(k0, max(k1, k0) + 1) if k0 < self.shape[2] else range(0)

    def columns_in_polygon(self, polygon) -> np.ndarray:
        """(M, 2) in-grid columns (i, j) whose centre lies inside a convex polygon (K, 2) of
        (east, north) vertices (either winding) - the GridMap footprint rule."""
        poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
        if len(poly) < 3 or not np.all(np.isfinite(poly)):
            return np.zeros((0, 2), dtype=np.int64)
        c = self.cell_size
        lo = np.floor((poly.min(axis=0) - (self.origin_east, self.origin_north)) / c - 0.5).astype(int)
        hi = np.ceil((poly.max(axis=0) - (self.origin_east, self.origin_north)) / c - 0.5).astype(int)
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, np.array(self.shape[:2]) - 1)
        if np.any(hi < lo):
            return np.zeros((0, 2), dtype=np.int64)
        ii, jj = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
        xs = self.origin_east + (ii.ravel() + 0.5) * c
        ys = self.origin_north + (jj.ravel() + 0.5) * c
        inside = _in_convex(poly, xs, ys)
        return np.stack([ii.ravel()[inside], jj.ravel()[inside]], axis=1).astype(np.int64)


def _in_convex(poly: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    a = poly
    b = np.roll(poly, -1, axis=0)
    cross = ((b[:, 0] - a[:, 0])[:, None] * (ys[None] - a[:, 1:2])
             - (b[:, 1] - a[:, 1])[:, None] * (xs[None] - a[:, 0:1]))
    return np.all(cross >= -1e-9, axis=0) | np.all(cross <= 1e-9, axis=0)


# --- priors --------------------------------------------------------------------------------

@dataclass(frozen=True)
class HeightPriors:
    """Roof height above the ground per detector class (m) and its spread (1 sigma, m).

    Defaults: the world importer's class defaults (sparse 4.6, medium 7, dense 12) and 8 m for
    commercial / obstacle buildings; unknown classes get ``default``."""

    heights: dict = field(default_factory=lambda: {"sparse": 4.6, "medium": 7.0, "dense": 12.0, "commercial": 8.0})
    sigmas: dict = field(default_factory=lambda: {"sparse": 1.5, "medium": 2.5, "dense": 5.0, "commercial": 4.0})
    default: float = 6.0
    default_sigma: float = 4.0

    def height(self, cls: str | None) -> float:
        return float(self.heights.get(canonical_class(cls), self.default))

    def sigma(self, cls: str | None) -> float:
        return float(self.sigmas.get(canonical_class(cls), self.default_sigma))


@dataclass(frozen=True)
class LocaliseConfig:
    """Knobs of :func:`localise_box` (see the module docstring)."""

    method: str = "prism"               # 'prism' | 'roof-centre' | 'ground-bottom' | 'ground-centre'
    ground_z: float = 0.0
    sigma_px: float = 1.0               # box-edge noise, pixels (1 sigma)
    sigma_model_m: float = 0.3          # model floor
    sigma_model_frac: float = 0.05      # ... plus this share of the footprint's size
    min_depression_deg: float = 1.0     # rays flatter than this below the plane count as parallel
    max_range_m: float = 400.0
    border_px: float = 1.0              # a box edge this close to the image border is truncated
    fit_iterations: int = 20


METHODS = ("prism", "roof-centre", "ground-bottom", "ground-centre")


@dataclass(frozen=True, eq=False)
class Localisation:
    """One localised box. point: ENU estimate of the footprint centre (z = the plane used, the
    roof for 'prism' / 'roof-centre', the ground otherwise); cov: 3x3 ENU covariance (m^2);
    range_m: camera centre to point; footprint: (K, 2) convex (east, north) polygon of the
    building's estimated footprint; height: roof height above ground assumed (prior);
    method: the estimator that produced it ('roof-centre (fallback)' when the prism fit failed)."""

    point: np.ndarray
    cov: np.ndarray
    range_m: float
    footprint: np.ndarray
    height: float
    plane_z: float
    pixel: tuple[float, float]
    method: str
    cls: str | None = None
    score: float = 1.0
    box: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def sigma_m(self) -> float:
        """Horizontal 1-sigma radius: sqrt of the larger eigenvalue of the EN covariance."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.cov[:2, :2]).max(), 0.0)))

    @property
    def cov_en(self) -> np.ndarray:
        return self.cov[:2, :2]

    def columns(self, grid: GridFrame) -> np.ndarray:
        """(M, 2) grid columns covered by the footprint (the centre's column if none)."""
        cols = grid.columns_in_polygon(self.footprint)
        if len(cols) == 0:
            c = grid.cell_of(self.point)[:2]
            cols = c[None] if grid.in_bounds(np.array([c[0], c[1], 0])) else np.zeros((0, 2), dtype=np.int64)
        return cols

    def cells(self, grid: GridFrame, ground_z: float = 0.0) -> list[tuple[int, int, int]]:
        """Grid cells the building fills: footprint columns x layers up to its (prior) height."""
        layers = grid.layers_for_height(self.height + ground_z, ground_z)
        return [(int(i), int(j), int(k)) for i, j in self.columns(grid) for k in layers]

    def cell(self, grid: GridFrame, ground_z: float = 0.0) -> tuple[int, int, int]:
        """The centre's column at the building's lowest layer (may lie outside the grid)."""
        i, j, _ = grid.cell_of(self.point)
        k = max(int(math.floor(ground_z / grid.cell_size)), 0)
        return int(i), int(j), k


# --- rays and planes -----------------------------------------------------------------------

def intersect_plane(camera: CameraModel, uv, z: float, min_depression_deg: float = 1.0,
                    max_range_m: float = math.inf):
    """Points (N, 3) where the rays through pixels uv (N, 2) meet the plane ``z``, their ranges
    (N,), and a validity mask (N,): False where the ray is (nearly) parallel to the plane, meets
    it behind the camera (e.g. a ray pointing up at a plane below), or beyond ``max_range_m``."""
    d = camera.rays(uv)
    dz = d[:, 2]
    dh = float(z) - camera.C[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = dh / dz
    s = math.sin(math.radians(min_depression_deg))
    valid = (np.abs(dz) >= s) & (t > 0) & np.isfinite(t) & (t <= max_range_m)
    t = np.where(valid, t, np.nan)
    return camera.C + t[:, None] * d, t, valid


def localise_point(camera: CameraModel, u: float, v: float, z: float, min_depression_deg: float = 1.0):
    """ENU point where the ray through pixel (u, v) meets the plane ``z``, or None."""
    p, _, ok = intersect_plane(camera, [[u, v]], z, min_depression_deg)
    return p[0] if ok[0] else None


def _plane_jacobians(camera: CameraModel, u: float, v: float, z: float):
    """d point / d (u, v) (3x2) and d point / d z (3,) of the ray-plane intersection."""
    r = camera.R @ (camera.Kinv @ np.array([u, v, 1.0]))       # not normalised
    ru = camera.R @ camera.Kinv[:, 0]
    rv = camera.R @ camera.Kinv[:, 1]
    dh = z - camera.C[2]
    rz = r[2]
    ju = dh * (ru * rz - r * ru[2]) / rz ** 2
    jv = dh * (rv * rz - r * rv[2]) / rz ** 2
    jz = r / rz
    return np.stack([ju, jv], axis=1), jz


# --- the prism model -----------------------------------------------------------------------

_SX = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0])
_SY = np.array([-1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
_ROOF = np.array([0.0, 0, 0, 0, 1, 1, 1, 1])


def _prism_box(camera: CameraModel, theta: np.ndarray, z0: float, z1: float, jacobian: bool = False):
    """Image bounding box (x1, y1, x2, y2) of the prism theta = (px, py, a, b) from z0 to z1;
    with ``jacobian`` also d box / d theta (4x4) and d box / d z1 (4,), analytic (the extreme
    corner's projection derivative). None if a corner is not in front of the camera."""
    px, py, a, b = theta
    X = np.stack([px + _SX * a, py + _SY * b, z0 + _ROOF * (z1 - z0)], axis=1)
    cam = (X - camera.C) @ camera.R
    if np.any(cam[:, 2] <= 1e-6):
        return None
    uvw = cam @ camera.K.T
    u, v, w = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2], uvw[:, 2]
    idx = (int(np.argmin(u)), int(np.argmin(v)), int(np.argmax(u)), int(np.argmax(v)))
    box = np.array([u[idx[0]], v[idx[1]], u[idx[2]], v[idx[3]]])
    if not jacobian:
        return box
    KR = camera.K @ camera.R.T                        # d uvw / d X
    J = np.empty((4, 4))
    jh = np.empty(4)
    for e, (c, row) in enumerate(zip(idx, (0, 1, 0, 1))):
        val = u[c] if row == 0 else v[c]
        dX = (KR[row] - val * KR[2]) / w[c]           # d (u or v) / d X
        J[e] = (dX[0], dX[1], dX[0] * _SX[c], dX[1] * _SY[c])
        jh[e] = dX[2] * _ROOF[c]
    return box, J, jh


def _fit_prism(camera: CameraModel, box: np.ndarray, use: np.ndarray, theta0: np.ndarray, z0: float, z1: float,
               size_prior: np.ndarray, w_prior: np.ndarray, iterations: int):
    """Levenberg-Marquardt on the used box edges (+ a weak size prior where an edge is left out:
    4 edges, 4 unknowns, exact otherwise); returns (theta, squared residual) or None."""
    theta = theta0.astype(np.float64).copy()
    lam = 1e-3
    Jp = np.hstack([np.zeros((2, 2)), np.diag(w_prior)])

    def residual(th, jac=False):
        out = _prism_box(camera, th, z0, z1, jac)
        if out is None:
            return None
        bb = out[0] if jac else out
        r = np.concatenate([(bb - box)[use], w_prior * (th[2:] - size_prior)])
        return (r, np.vstack([out[1][use], Jp])) if jac else r

    first = residual(theta, True)
    if first is None:
        return None
    r, J = first
    cost = float(r @ r)
    for _ in range(iterations):
        g = J.T @ r
        H = J.T @ J
        improved = False
        step = np.zeros(4)
        for _ in range(8):
            step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), g)
            tn = theta + step
            tn[2:] = np.maximum(tn[2:], 0.05)
            rn = residual(tn, True)
            if rn is not None and float(rn[0] @ rn[0]) < cost:
                theta, (r, J), cost = tn, rn, float(rn[0] @ rn[0])
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 4
        if not improved or np.max(np.abs(step)) < 1e-7 or cost < 1e-18:
            break
    return theta, cost


def _box_jacobian(camera, theta, z0, z1, use):
    """d (used box edges) / d theta and / d z1 (roof height) at theta."""
    _, J, jh = _prism_box(camera, theta, z0, z1, True)
    return J[use], jh[use]


# --- boxes ---------------------------------------------------------------------------------

def _box_tuple(box) -> tuple[float, float, float, float]:
    if hasattr(box, "x1"):
        return float(box.x1), float(box.y1), float(box.x2), float(box.y2)
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    return float(b[0]), float(b[1]), float(b[2]), float(b[3])


def localise_box(box, camera: CameraModel, cls: str | None = None, *, score: float | None = None,
                 priors: HeightPriors | None = None, config: LocaliseConfig | None = None,
                 method: str | None = None, height: float | None = None) -> Localisation | None:
    """Localise one detected building: ``box`` is (x1, y1, x2, y2) continuous pixels (or an
    object with x1..y2 attributes, and then cls / score are taken from it unless given);
    ``cls`` picks the roof height prior (``height`` overrides it). Returns None where the rays
    do not meet the planes in front of the camera (box above the horizon)."""
    cfg = config or LocaliseConfig()
    pri = priors or HeightPriors()
    if cls is None and hasattr(box, "name"):
        cls = box.name
    if score is None:
        score = float(getattr(box, "score", 1.0))
    x1, y1, x2, y2 = _box_tuple(box)
    if not (x2 > x1 and y2 > y1) or not all(math.isfinite(v) for v in (x1, y1, x2, y2)):
        return None
    meth = method or cfg.method
    if meth not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {meth!r}")
    h = float(height) if height is not None else pri.height(cls)
    sig_h = pri.sigma(cls) if height is None else 0.0
    zg = float(cfg.ground_z)
    zr = zg + h
    if camera.C[2] <= zr + 1e-6 and meth != "ground-bottom" and meth != "ground-centre":
        return None                       # camera at or below the roofs: the roof plane is useless
    uc, vc = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    corners = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]])
    kw = dict(min_depression_deg=cfg.min_depression_deg, max_range_m=cfg.max_range_m)

    # roof-plane footprint quad of the box corners (used for the initial size and as fallback)
    qpts, _, qok = intersect_plane(camera, corners, zr, **kw)

    def simple(kind: str, tag: str | None = None):
        if kind == "roof-centre":
            u, v, z = uc, vc, zr
        elif kind == "ground-centre":
            u, v, z = uc, vc, zg
        else:
            u, v, z = uc, y2, zg
        pts, rng, ok = intersect_plane(camera, [[u, v]], z, **kw)
        if not ok[0]:
            return None
        pt = pts[0]
        if qok.all():
            fp = qpts[:, :2]
        else:
            fp = np.zeros((0, 2))
        size = _poly_size(fp)
        ju, jz = _plane_jacobians(camera, u, v, z)
        s_uv = cfg.sigma_px / math.sqrt(2) if kind != "ground-bottom" else cfg.sigma_px
        cov = ju @ ju.T * s_uv ** 2
        if kind in ("roof-centre", "ground-centre"):
            # roof-centre: the walls in view pull the box centre toward the camera by about half
            # the wall's image, as if the plane were off by h / 2, on top of the prior's spread;
            # ground-centre: the box centre shows a point about h / 2 up, not the ground
            cov = cov + np.outer(jz, jz) * (sig_h ** 2 + (0.5 * h) ** 2)
        sm = cfg.sigma_model_m + cfg.sigma_model_frac * size
        if kind == "ground-bottom":
            sm += 0.5 * size               # the foot of the near wall, not the centre
        cov = cov + np.diag([sm ** 2, sm ** 2, 0.0])
        cov[2, 2] = max(cov[2, 2], (sig_h if kind == "roof-centre" else 0.0) ** 2)
        return Localisation(pt, cov, float(rng[0]), fp, h, z, (float(u), float(v)), tag or kind,
                            cls, float(score), (x1, y1, x2, y2))

    if meth != "prism":
        return simple(meth)

    # prism fit
    init = simple("roof-centre")
    if init is None or not qok.all():
        # no roof-plane quad (a box reaching above the horizon): nothing to fit from
        return None if init is None else _relabel(init, "roof-centre (fallback)")
    ext = 0.5 * (qpts[:, :2].max(axis=0) - qpts[:, :2].min(axis=0))
    size_prior = np.maximum(ext * 0.8, 0.5)
    theta0 = np.array([init.point[0], init.point[1], size_prior[0], size_prior[1]])
    bx = np.array([x1, y1, x2, y2])
    b = cfg.border_px
    use = np.array([x1 > b, y1 > b, x2 < camera.width - b, y2 < camera.height - b])
    if use.sum() < 2:
        return _relabel(init, "roof-centre (fallback)")
    # half-size prior (pixels of residual per metre): negligible with four edges, where the fit
    # is exact; with a truncated edge sigma = max(5 m, the roof-plane box's half-size), so that
    # the covariance says how little is known along the truncated side
    wp = cfg.sigma_px / np.maximum(5.0, size_prior) if not use.all() else np.full(2, 1e-4)
    fit = _fit_prism(camera, bx, use, theta0, zg, zr, size_prior, wp, cfg.fit_iterations)
    if fit is None:
        return _relabel(init, "roof-centre (fallback)")
    theta, cost = fit
    Jt, jh = _box_jacobian(camera, theta, zg, zr, use)
    Ja = np.vstack([Jt, np.hstack([np.zeros((2, 2)), np.diag(wp)])])
    try:
        Hinv = np.linalg.inv(Ja.T @ Ja)
    except np.linalg.LinAlgError:
        return _relabel(init, "roof-centre (fallback)")
    ct = Hinv * cfg.sigma_px ** 2                           # box-edge noise and the size prior
    dth = -Hinv @ (Jt.T @ jh)                               # sensitivity to the roof height
    ct = ct + np.outer(dth, dth) * sig_h ** 2
    rms = math.sqrt(cost / max(int(use.sum()), 1))
    fp = np.array([[theta[0] - theta[2], theta[1] - theta[3]], [theta[0] + theta[2], theta[1] - theta[3]],
                   [theta[0] + theta[2], theta[1] + theta[3]], [theta[0] - theta[2], theta[1] + theta[3]]])
    size = 2.0 * float(max(theta[2], theta[3]))
    sm = cfg.sigma_model_m + cfg.sigma_model_frac * size
    cov = np.zeros((3, 3))
    cov[:2, :2] = ct[:2, :2] + np.eye(2) * sm ** 2
    cov[2, 2] = sig_h ** 2
    if rms > 3 * cfg.sigma_px:                               # the prism does not explain the box
        cov[:2, :2] *= (rms / (3 * cfg.sigma_px)) ** 2
    pt = np.array([theta[0], theta[1], zr])
    rng = float(np.linalg.norm(pt - camera.C))
    if not np.all(np.isfinite(pt)) or rng > cfg.max_range_m:
        return _relabel(init, "roof-centre (fallback)")
    return Localisation(pt, cov, rng, fp, h, zr, (uc, vc), "prism", cls, float(score), (x1, y1, x2, y2))


def localise_boxes(boxes: Iterable, camera: CameraModel, classes: Sequence[str | None] | None = None,
                   **kw) -> list[Localisation | None]:
    """:func:`localise_box` over several boxes (classes: one per box, or taken from the boxes)."""
    out = []
    for i, b in enumerate(boxes):
        out.append(localise_box(b, camera, classes[i] if classes is not None else None, **kw))
    return out


def _relabel(loc: Localisation, method: str) -> Localisation:
    return Localisation(loc.point, loc.cov, loc.range_m, loc.footprint, loc.height, loc.plane_z, loc.pixel, method,
                        loc.cls, loc.score, loc.box)


def _poly_size(poly: np.ndarray) -> float:
    if len(poly) < 2:
        return 0.0
    e = poly.max(axis=0) - poly.min(axis=0)
    return float(max(e[0], e[1]))
