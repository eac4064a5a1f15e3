"""Fusion of localised detections across frames into building tracks (:class:`RegionTracker`).

Per frame (:meth:`RegionTracker.update`):

1. Association: every (detection, track) pair within the gate - horizontal distance
   <= max(``gate_m``, ``gate_sigma`` x the combined 1-sigma of track and detection, capped at
   ``gate_max_m`` so that a vague detection cannot swallow a neighbouring building) - and of
   compatible classes (any two, unless ``strict_classes``; a mismatch adds ``class_penalty_m``
   to the cost, so that same-class pairs win) is a candidate; pairs are taken greedily,
   confirmed tracks first (a stray tentative track must not steal a confirmed building's
   detection), then by cost (distance + penalty), one detection per track and one track per
   detection.
2. Update: the track's (east, north) centre is the inverse-variance (information-form) running
   average of its detections, its covariance never below ``min_sigma_m`` (detections of one
   building from nearby poses share their bias, so they are not independent measurements);
   class votes add the detection score to the detected class (the majority - highest total -
   is the track's class); the roof height is the mean over that class's detections; the footprint
   kept is that of the most precise detection, moved to the fused centre.
3. Confidence: ``1 - prod(1 - score)`` over the hits; a miss - the camera saw the track's
   centre (inside the image by ``visible_margin_px``, within ``visible_range_m``; occlusion is
   not modelled) and nothing was associated - multiplies it by ``miss_decay``. A tentative
   track is dropped after ``max_misses`` misses or below ``drop_confidence``; a confirmed one
   is kept (the planner never forgets a region).
4. Confirmation: after ``confirm_hits`` hits, or at once when one detection scores
   >= ``confirm_score``.
5. New tracks: unassociated detections start tentative tracks (first-seen frame and time are
   this frame's), except near-duplicates (within ``duplicate_m`` of a track updated this frame).

Output: :class:`perception.types.RegionUpdate` for each track newly confirmed (``new``) or, once
confirmed, whose class, cell, cells changed or whose centre moved more than ``report_move_m``
since it was last reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .localise import CameraModel, GridFrame, Localisation
from .types import PRIVATE_CLASSES, RegionUpdate, canonical_class, kind_of


@dataclass(frozen=True)
class TrackerConfig:
    gate_m: float = 6.0
    gate_sigma: float = 3.0
    gate_max_m: float = 15.0
    class_penalty_m: float = 2.0
    strict_classes: bool = False
    confirm_hits: int = 2
    confirm_score: float = 0.9
    miss_decay: float = 0.7
    max_misses: int = 3
    drop_confidence: float = 0.05
    min_sigma_m: float = 0.3
    duplicate_m: float = 3.0
    visible_margin_px: float = 8.0
    visible_range_m: float = 150.0
    report_move_m: float = 1.0


@dataclass(eq=False)
class Track:
    id: int
    mean: np.ndarray                 # (2,) east, north
    cov: np.ndarray                  # (2, 2)
    first_seen_frame: int
    first_seen_t: float
    last_seen_frame: int
    votes: dict = field(default_factory=dict)
    hits: int = 0
    misses: int = 0
    confidence: float = 0.0
    confirmed: bool = False
    heights: dict = field(default_factory=dict)    # class -> (sum w h, sum w)
    footprint: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    footprint_sigma: float = math.inf
    footprint_centre: np.ndarray = field(default_factory=lambda: np.zeros(2))
    reported: tuple | None = None    # (cls, cell, cells, mean) as last reported

    @property
    def cls(self) -> str:
        return max(self.votes.items(), key=lambda kv: (kv[1], kv[0]))[0] if self.votes else ""

    @property
    def height(self) -> float:
        """Roof height above ground: the weighted mean over the majority class's detections."""
        hw = self.heights.get(self.cls)
        return hw[0] / hw[1] if hw and hw[1] > 0 else 0.0

    @property
    def sigma_m(self) -> float:
        return float(math.sqrt(max(np.linalg.eigvalsh(self.cov).max(), 0.0)))


class RegionTracker:
    """Tracks of buildings from :class:`~perception.localise.Localisation` items, frame by frame."""

    def __init__(self, grid: GridFrame, config: TrackerConfig | None = None, *, private_classes=PRIVATE_CLASSES,
                 ground_z: float = 0.0) -> None:
        self.grid = grid if isinstance(grid, GridFrame) else GridFrame.from_spec(grid)
        self.config = config or TrackerConfig()
        self.private_classes = frozenset(private_classes)
        self.ground_z = float(ground_z)
        self.tracks: list[Track] = []
        self._next_id = 0

    def reset(self) -> None:
        self.tracks = []
        self._next_id = 0

    # --- association -------------------------------------------------------------------
    def _compatible(self, a: str | None, b: str) -> bool:
        return not self.config.strict_classes or not a or not b or canonical_class(a) == canonical_class(b)

    def _associate(self, locs: list[Localisation]) -> list[tuple[int, int]]:
        cfg = self.config
        pairs = []
        for di, loc in enumerate(locs):
            z = loc.point[:2]
            for ti, tr in enumerate(self.tracks):
                d = float(np.linalg.norm(z - tr.mean))
                if d > max(cfg.gate_m, cfg.gate_max_m):       # cheap reject before the eigen-solve
                    continue
                s = math.sqrt(max(np.linalg.eigvalsh(tr.cov + loc.cov_en).max(), 0.0))
                if d > max(cfg.gate_m, min(cfg.gate_sigma * s, cfg.gate_max_m)):
                    continue
                if not self._compatible(loc.cls, tr.cls):
                    continue
                same = canonical_class(loc.cls) == canonical_class(tr.cls)
                pairs.append((not tr.confirmed, d + (0.0 if same else cfg.class_penalty_m), di, ti))
        pairs.sort()
        used_d, used_t, out = set(), set(), []
        for _, _, di, ti in pairs:
            if di in used_d or ti in used_t:
                continue
            used_d.add(di)
            used_t.add(ti)
            out.append((di, ti))
        return out

    # --- update ------------------------------------------------------------------------
    def _fuse(self, tr: Track, loc: Localisation, frame_index: int) -> None:
        cfg = self.config
        R = loc.cov_en + np.eye(2) * 1e-9
        if tr.hits == 0:
            tr.mean, tr.cov = loc.point[:2].copy(), R.copy()
        else:
            Pi, Ri = np.linalg.inv(tr.cov), np.linalg.inv(R)
            P = np.linalg.inv(Pi + Ri)
            tr.mean = P @ (Pi @ tr.mean + Ri @ loc.point[:2])
            w, V = np.linalg.eigh(P)
            tr.cov = V @ np.diag(np.maximum(w, cfg.min_sigma_m ** 2)) @ V.T
        s = min(max(float(loc.score), 0.0), 0.999)
        name = canonical_class(loc.cls) or ""
        tr.votes[name] = tr.votes.get(name, 0.0) + max(s, 1e-3)
        tr.confidence = 1.0 - (1.0 - tr.confidence) * (1.0 - s)
        tr.hits += 1
        tr.misses = 0
        tr.last_seen_frame = frame_index
        wgt = 1.0 / max(loc.sigma_m, 0.1) ** 2
        sh, sw = tr.heights.get(name, (0.0, 0.0))
        tr.heights[name] = (sh + loc.height * wgt, sw + wgt)
        fp = np.asarray(loc.footprint, dtype=np.float64).reshape(-1, 2)
        if len(fp) >= 3 and loc.sigma_m <= tr.footprint_sigma:
            tr.footprint, tr.footprint_sigma = fp.copy(), loc.sigma_m
            tr.footprint_centre = loc.point[:2].copy()
        if tr.hits >= cfg.confirm_hits or s >= cfg.confirm_score:
            tr.confirmed = True

    def _miss(self, tr: Track, camera: CameraModel | None) -> None:
        if camera is None:
            return
        cfg = self.config
        p = np.array([[tr.mean[0], tr.mean[1], self.ground_z + tr.height]])
        if camera.sees(p, cfg.visible_margin_px, cfg.visible_range_m)[0]:
            tr.misses += 1
            tr.confidence *= cfg.miss_decay

    def update(self, locs: list[Localisation], frame_index: int, t: float = 0.0,
               camera: CameraModel | None = None) -> list[RegionUpdate]:
        """Fuse one frame's localised detections; ``camera`` (the frame's) enables misses.
        Returns the regions new or changed by this frame (see the module docstring)."""
        cfg = self.config
        locs = [l for l in locs if l is not None]
        pairs = self._associate(locs)
        hit_d = {di for di, _ in pairs}
        hit_t = {ti for _, ti in pairs}
        for di, ti in pairs:
            self._fuse(self.tracks[ti], locs[di], frame_index)
        for ti, tr in enumerate(self.tracks):
            if ti not in hit_t:
                self._miss(tr, camera)
        updated = [self.tracks[ti] for ti in hit_t]
        for di, loc in enumerate(locs):
            if di in hit_d:
                continue
            if any(np.linalg.norm(loc.point[:2] - tr.mean) < cfg.duplicate_m for tr in updated):
                continue
            tr = Track(self._next_id, loc.point[:2].copy(), loc.cov_en.copy(), frame_index, float(t), frame_index)
            self._next_id += 1
            self._fuse(tr, loc, frame_index)
            self.tracks.append(tr)
            updated.append(tr)
        self.tracks = [tr for tr in self.tracks if tr.confirmed
                       or (tr.misses < cfg.max_misses and tr.confidence >= cfg.drop_confidence)]
        # only a track fused this frame can have a new region (class, cells, position): a missed
        # one keeps them, so its region is not worked out again (over a Portland mission that was
        # ~90 confirmed tracks a frame, 60 % of the fusion's time)
        changed = {id(tr) for tr in updated}
        out = []
        for tr in self.tracks:
            if not tr.confirmed or id(tr) not in changed:
                continue
            u = self._region(tr)
            key = (u.cls, u.cell, u.cells)
            if tr.reported is None:
                out.append(u)
            elif key != tr.reported[0] or np.linalg.norm(tr.mean - tr.reported[1]) > cfg.report_move_m:
                out.append(self._region(tr, new=False))
            else:
                continue
            tr.reported = (key, tr.mean.copy())
        return out

    # --- output ------------------------------------------------------------------------
    def track_footprint(self, tr: Track) -> np.ndarray:
        """The track's footprint polygon: its best detection's, moved to the fused centre."""
        if len(tr.footprint) >= 3:
            return tr.footprint + (tr.mean - tr.footprint_centre)
        return np.zeros((0, 2))

    def _region(self, tr: Track, new: bool = True) -> RegionUpdate:
        g = self.grid
        top = self.ground_z + tr.height
        centre = np.array([tr.mean[0], tr.mean[1], top])
        i, j, _ = g.cell_of(centre)
        k = max(int(math.floor(self.ground_z / g.cell_size)), 0)
        cols = g.columns_in_polygon(self.track_footprint(tr))
        if len(cols) == 0 and g.in_bounds(np.array([i, j, 0])):
            cols = np.array([[i, j]])
        layers = g.layers_for_height(top, self.ground_z)
        cells = tuple((int(a), int(b), int(c)) for a, b in cols for c in layers)
        return RegionUpdate(tr.id, tr.cls, centre, (int(i), int(j), k), cells, tr.first_seen_frame, tr.first_seen_t,
                            float(tr.confidence), kind_of(tr.cls, self.private_classes), tr.sigma_m, tr.hits, new)

    def regions(self) -> list[RegionUpdate]:
        """Every confirmed track as a region (``new`` False for those already reported)."""
        return [self._region(tr, new=tr.reported is None) for tr in self.tracks if tr.confirmed]

    def confirmed(self) -> list[Track]:
        return [tr for tr in self.tracks if tr.confirmed]
