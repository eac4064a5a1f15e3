"""A run's outputs from its event stream: ``summary.json`` and the privacy report.

The privacy report is built from the flight log's records alone (:func:`privacy_report` takes
the JSON records, as :func:`scmp_sim.outputs.flightlog.read_log` returns them, or a live run's events
through :class:`ReportCollector`), so anyone holding a log can rebuild and check it. For every
true private region of the world it gives:

* ``min_distance_m``: the least distance between the vehicle (pose samples and cell arrivals)
  and the region's centre (the centre of its grid cell, ENU m);
* ``time_inside_r_high_s``: pose samples within r_high of the centre times the sampling period
  (``1 / pose_hz``), and ``camera_inside_s``: that time split by the camera mode commanded then;
* ``accrued_risk``: the region's own eq (1) term summed over the flown cells with the flown mode
  (planner.risk.pr, distances in cells, the mode's ||ws||): the per-region split of the run's PR;
  the sum over regions equals ``summary.json``'s ``pr`` (inf inside an r_low zone) for a run
  planned with the sphere model; a camera-model run's split is the one the mission loop logs per
  step (``region_risk`` of the step records, from the stencils), so it sums to ``pr`` too;
* ``detected``: 'before flight' (the prior map), the time and step of the first map update that
  made it known (``as <class>`` when perception gave it another class), or 'never'; so the
  totals' ``regions_detected_in_flight`` counts the regions perception found under another class
  too, where ``summary.json``'s counts only those the planner knows with their own class (the
  others are among its ``extra_regions``);
* the *measured* exposure, from the frames' ``exposure`` records
  (:class:`scmp_sim.mission.events.FrameExposed`, whichever risk model planned): ``frames_seen``,
  ``max_px_per_m`` (the highest pixel density at which any frame saw its private area, px/m at
  the recorded resolution of the mode flown; null if never seen), ``top_level`` (the highest
  DORI level reached) and ``seconds_at_level`` ({level: s}, cumulative: a frame at time t counts
  the time until the next measured frame, for every level up to the highest the region reached
  in it; the last frame counts until the run ended, at most one planning step).

``totals`` adds ``risk_model`` (the model the planner planned with: 'sphere' or 'camera'),
``exposure_frames``, ``regions_seen`` and ``seconds_any_region_at_level`` (the time, counted as
above, during which some region was seen at each level or higher). ``exposure`` says whether
frames were measured, the level names and the method.

:func:`render_html` writes one self-contained page (inline CSS and SVG, no scripts or links) in the
terms of the model the run planned with (by the registry's capabilities, not its name): with
r_high spheres (the paper's model) it leads with the time inside them, draws them and lists the
regions by accrued risk, then distance; without (the camera model) it leads with the seconds some
yard was in view at each DORI level and the highest px/m, draws the yards (the world's private
areas, handed in: the log does not hold them) coloured by the highest level reached, and lists
the houses by exposure (seconds at the finest level reached, then coarser). Noise figures
(:data:`NOISE_REGION_KEYS` per region, ``totals['noise']``, written by the noise model where a
run has one) add columns and headline rows under either model, and nothing when absent.
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scmp_sim.mission.events import record
from scmp_sim.world.risk_model import risk_model_traits

REPORT_JSON = "privacy_report.json"
REPORT_HTML = "privacy_report.html"
SUMMARY_JSON = "summary.json"


class ReportCollector:
    """A bus subscriber keeping the records the report needs (not frames' pixels)."""

    KINDS = {"run_started", "pose", "step", "map_update", "run_ended", "camera_mode", "plan", "vehicle", "exposure"}

    def __init__(self) -> None:
        self.records: list[dict] = []

    def on_event(self, event) -> None:
        if getattr(event, "kind", None) in self.KINDS:
            self.records.append(record(event))


def _pr(d: np.ndarray, h: np.ndarray, r_low: np.ndarray, r_high: np.ndarray, ws: float) -> np.ndarray:
    """Eq (1) elementwise: inf within r_low, h exp(-(ws/2) d^2) within r_high, else 0."""
    out = np.where(d <= r_high, h * np.exp(-(ws / 2.0) * d * d), 0.0)
    return np.where(d <= r_low, np.inf, out)


def _num(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def privacy_report(records: list[dict]) -> dict:
    """The privacy report (a JSON-ready dict) of one run's log records."""
    starts = [r for r in records if r.get("kind") == "run_started"]
    if not starts:
        raise ValueError("the log has no run_started record")
    rs = starts[0]
    ended = next((r for r in records if r.get("kind") == "run_ended"), None)
    cs = float(rs["cell_size_m"])
    ws = [float(x) for x in rs.get("camera_ws") or []]
    mode_names = list(rs.get("camera_modes") or [])
    pose_hz = float((rs.get("settings") or {}).get("pose_hz") or 5.0)
    regions = rs.get("regions") or []
    n = len(regions)
    cells = np.array([r["cell"] for r in regions], dtype=float).reshape(-1, 3)
    centres = np.array([r["centre"] for r in regions], dtype=float).reshape(-1, 3)
    h = np.array([float(r["h"]) if r.get("h") is not None else math.nan for r in regions])
    r_low = np.array([float(r["r_low_m"]) / cs for r in regions])
    r_high_m = np.array([float(r["r_high_m"]) for r in regions])
    r_high = r_high_m / cs

    poses = [r for r in records if r.get("kind") == "pose"]
    steps = [r for r in records if r.get("kind") == "step"]
    pts = [p["position"] for p in poses] + [s["position"] for s in steps]
    min_d = np.full(n, np.inf)
    inside_s = np.zeros(n)
    cam_inside: list[dict[str, float]] = [dict() for _ in range(n)]
    dt = 1.0 / pose_hz
    if n and pts:
        P = np.array(pts, dtype=float)
        for a in range(0, len(P), 512):           # chunks keep the (samples x regions) block small
            d = np.linalg.norm(P[a:a + 512, None, :] - centres[None, :, :], axis=2)
            min_d = np.minimum(min_d, d.min(axis=0))
        if poses:
            Q = np.array([p["position"] for p in poses], dtype=float)
            modes = [p.get("camera_mode", "") for p in poses]
            for a in range(0, len(Q), 512):
                d = np.linalg.norm(Q[a:a + 512, None, :] - centres[None, :, :], axis=2)
                ins = d <= r_high_m[None, :]
                inside_s += ins.sum(axis=0) * dt
                for si, ri in zip(*np.nonzero(ins)):
                    m = modes[a + si]
                    cam_inside[ri][m] = cam_inside[ri].get(m, 0.0) + dt
    risk = np.zeros(n)
    for s in steps:
        k = int(s.get("mode_index", 0))
        if not n or not ws:
            break
        d = np.linalg.norm(cells - np.array(s["cell"], dtype=float)[None, :], axis=1)
        risk = risk + _pr(d, h, r_low, r_high, ws[k] if k < len(ws) else ws[0])

    model = risk_model_traits(rs.get("risk_model"))
    split_logged = model.region_split and any("region_risk" in st for st in steps)
    if split_logged:   # a stencil model's split, as the loop logged it per step
        risk = np.zeros(n)
        for st in steps:
            for i, v in st.get("region_risk") or []:
                if 0 <= int(i) < n:   # the log writes an r_low zone's inf as null
                    risk[int(i)] += math.inf if v is None else float(v)

    detected: list[dict] = [{"when": "before flight", "t": None, "step": None} if r.get("known_before_flight")
                            else {"when": "never", "t": None, "step": None} for r in regions]
    by_cell: dict[tuple, list[int]] = {}
    for i, r in enumerate(regions):
        by_cell.setdefault(tuple(int(v) for v in r["cell"]), []).append(i)
    for mu in (r for r in records if r.get("kind") == "map_update"):
        for i in mu.get("known_regions") or []:
            if 0 <= int(i) < n and detected[int(i)]["when"] == "never":
                detected[int(i)] = {"when": f"t = {mu['t']:.1f} s, step {mu['step']}", "t": mu["t"],
                                    "step": mu["step"]}
        for e in mu.get("extra_regions") or []:
            _, cell, cls = e
            for i in by_cell.get(tuple(int(v) for v in cell), []):
                if detected[i]["when"] == "never":
                    detected[i] = {"when": f"t = {mu['t']:.1f} s, step {mu['step']} (as {cls})", "t": mu["t"],
                                   "step": mu["step"], "as": cls}

    out_regions = []
    for i, r in enumerate(regions):
        out_regions.append({
            "index": int(r["index"]), "class": r["cls"], "cell": [int(v) for v in r["cell"]],
            "centre_m": [round(float(v), 2) for v in r["centre"]], "r_low_m": r["r_low_m"], "r_high_m": r["r_high_m"],
            "known_before_flight": bool(r.get("known_before_flight")),
            "min_distance_m": _num(min_d[i]), "time_inside_r_high_s": round(float(inside_s[i]), 3),
            "camera_inside_s": {k: round(v, 3) for k, v in sorted(cam_inside[i].items())},
            "accrued_risk": _num(risk[i]) if np.isfinite(risk[i]) else None,
            "accrued_risk_infinite": bool(np.isinf(risk[i])),
            "detected": detected[i]["when"], "detected_t_s": detected[i]["t"], "detected_step": detected[i]["step"],
        })
    exposure = _measured_exposure(records, n, ended, rs)
    for i, o in enumerate(out_regions):
        o.update(exposure["regions"][i])
    summary = (ended or {}).get("summary") or {}
    total = float(np.sum(risk)) if n else 0.0
    entered = [o for o in out_regions if o["time_inside_r_high_s"] > 0 or (o["accrued_risk"] or 0) > 0]
    return {
        "run": {k: rs.get(k) for k in ("world", "planner", "perception", "seed")}
               | {"status": (ended or {}).get("status", "unfinished (no run_ended record)"),
                  "detail": (ended or {}).get("detail", "")},
        "method": ("distances from pose samples at %g Hz and cell arrivals to each region's cell centre; "
                   "time inside = samples within r_high x %.3g s; risk = eq (1) per flown cell with the flown "
                   "camera mode (distances in cells)" % (pose_hz, dt))
                  + (f"; this run planned with the {rs.get('risk_model')} model: the per-region risk is its split "
                     "as the mission loop logged it per step (step records' region_risk), so it sums to summary_pr"
                     if split_logged else
                     f"; this run planned with the {rs.get('risk_model')} model but its log has no per-step split: "
                     f"the per-region risk above is the sphere model's (eq 1), summary_pr the {rs.get('risk_model')} "
                     "model's PR" if model.region_split else ""),
        "camera_modes": {m: (ws[k] if k < len(ws) else None) for k, m in enumerate(mode_names)},
        "totals": {
            "regions": n, "regions_entered": len(entered),
            "regions_known_before_flight": sum(o["known_before_flight"] for o in out_regions),
            "regions_detected_in_flight": sum(o["detected_t_s"] is not None for o in out_regions),
            "regions_never_detected": sum(o["detected"] == "never" for o in out_regions),
            "accrued_risk": _num(total) if math.isfinite(total) else None,
            "summary_pr": summary.get("pr"),
            "time_inside_any_r_high_s": _time_inside_any(poses, centres, r_high_m, dt),
            "flight_time_s": summary.get("sim_time_s"),
            "risk_model": rs.get("risk_model") or None,
            "exposure_frames": exposure["frames"],
            "regions_seen": sum(o["frames_seen"] > 0 for o in out_regions),
            "seconds_any_region_at_level": exposure["any"],
        },
        "exposure": {"measured": exposure["frames"] > 0, "levels": exposure["levels"],
                     "method": EXPOSURE_METHOD},
        "regions": out_regions,
    }


EXPOSURE_METHOD = ("every camera frame with pixels measured (scmp_sim.sensing.exposure_meter): the private areas "
                   "it saw, their pixel density (px/m at the recorded resolution of the camera mode flown) and "
                   "highest DORI level; a frame at time t counts the time until the next measured frame (the last "
                   "one until the run ended, at most one planning step) for every level up to the highest reached")


def _frame_seconds(frames: list[dict], ended: dict | None, step_s: float) -> list[float]:
    """The time (s) each measured frame stands for: until the next one; the last until the run
    ended, at most ``step_s`` (one planning step: the vehicle lands or hovers after it), or
    ``step_s`` when the run has no end record."""
    out = []
    for a, b in zip(frames, frames[1:]):
        out.append(max(0.0, float(b["t"]) - float(a["t"])))
    if frames:
        last = float(frames[-1]["t"])
        end = float(ended["t"]) - last if ended is not None and ended.get("t") is not None else math.inf
        cap = step_s if math.isfinite(step_s) and step_s > 0 else math.inf
        dt = min(end, cap)
        out.append(max(0.0, dt) if math.isfinite(dt) else 0.0)
    return out


def _measured_exposure(records: list[dict], n: int, ended: dict | None, rs: dict) -> dict:
    """Per region (n, the true regions) and for the run: frames seen, max px/m, top level and
    seconds at each level, from the ``exposure`` records (see the module doc)."""
    frames = [r for r in records if r.get("kind") == "exposure"]
    levels: list[str] = list(frames[0]["levels"]) if frames else []
    L = len(levels)
    step_s = rs.get("step_seconds")
    step_s = float(step_s) if isinstance(step_s, (int, float)) and step_s is not None else math.nan
    dts = _frame_seconds(frames, ended, step_s)
    seen = np.zeros(n, dtype=np.int64)
    max_px = np.full(n, -np.inf)
    top = np.full(n, -1, dtype=np.int64)
    secs = np.zeros((n, L))
    any_s = np.zeros(L)
    for fr, dt in zip(frames, dts):
        ids = np.asarray(fr.get("regions") or [], dtype=np.int64)
        lev = np.asarray(fr.get("level") or [], dtype=np.int64)
        px = np.array([math.nan if v is None else float(v) for v in fr.get("max_px_per_m") or []], dtype=np.float64)
        ok = (ids >= 0) & (ids < n)
        ids, lev, px = ids[ok], lev[ok], px[ok]
        seen[ids] += 1
        np.maximum.at(max_px, ids, np.nan_to_num(px, nan=-np.inf))
        np.maximum.at(top, ids, lev)
        for r, lv in zip(ids, lev):
            secs[r, :lv + 1] += dt
        if len(lev):
            any_s[:int(lev.max()) + 1] += dt
    regions = []
    for i in range(n):
        regions.append({
            "frames_seen": int(seen[i]),
            "max_px_per_m": round(float(max_px[i]), 2) if np.isfinite(max_px[i]) else None,
            "top_level": levels[int(top[i])] if top[i] >= 0 else None,
            "seconds_at_level": {lv: round(float(secs[i, k]), 3) for k, lv in enumerate(levels)},
        })
    return {"frames": len(frames), "levels": levels, "regions": regions,
            "any": {lv: round(float(any_s[k]), 3) for k, lv in enumerate(levels)}}


def _time_inside_any(poses: list[dict], centres: np.ndarray, r_high_m: np.ndarray, dt: float) -> float:
    if not poses or not len(centres):
        return 0.0
    Q = np.array([p["position"] for p in poses], dtype=float)
    hit = 0
    for a in range(0, len(Q), 512):
        d = np.linalg.norm(Q[a:a + 512, None, :] - centres[None, :, :], axis=2)
        hit += int(np.any(d <= r_high_m[None, :], axis=1).sum())
    return round(hit * dt, 3)


# ----------------------------------------------------------------------------------- HTML

_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
h1{font-size:1.5em}table{border-collapse:collapse;font-size:.9em}td,th{border:1px solid #ccc;padding:.25em .5em}
th{background:#eee}td.n{text-align:right}.ok{color:#1a7f37}.bad{color:#b42318}.muted{color:#666}
svg{border:1px solid #ccc;background:#fafafa}"""


def _svg(records: list[dict], report: dict, size: int = 520) -> str:
    rs = next(r for r in records if r.get("kind") == "run_started")
    shape = rs["grid_shape"]
    cs = float(rs["cell_size_m"])
    ox, oy = float(rs["grid_origin"][0]), float(rs["grid_origin"][1])
    W, H = shape[0] * cs, shape[1] * cs
    s = size / max(W, H)

    def xy(p) -> tuple[float, float]:
        return (float(p[0]) - ox) * s, size - (float(p[1]) - oy) * s

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size}" viewBox="0 0 {size} {size}">']
    for r in report["regions"]:
        x, y = xy(r["centre_m"])
        risk = r["accrued_risk"] if r["accrued_risk"] is not None else (1e9 if r["accrued_risk_infinite"] else 0)
        col = "#b42318" if risk > 0 else ("#f79009" if r["time_inside_r_high_s"] > 0 else "#98a2b3")
        parts.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{max(1.5, r["r_high_m"] * s):.1f}" fill="{col}" '
                     f'fill-opacity="0.25" stroke="{col}" stroke-width="0.5"/>')
    parts.extend(_track_svg(rs, records, xy, (ox, oy), cs))
    parts.append("</svg>")
    return "".join(parts)


def _track_svg(rs: dict, records: list[dict], xy, origin: tuple[float, float], cs: float) -> list[str]:
    """The map's flight overlay, the same on both pages: the reference path (dashed, cell centres
    from the grid ``origin`` (m) and cell size ``cs`` (m)), the flown poses, and a dot at each step
    flown in a non-nominal camera mode; ``xy`` maps metres to the map's pixels."""
    out = []
    ox, oy = origin
    ref = rs.get("reference") or []
    if ref:
        pts = " ".join("%.1f,%.1f" % xy([ox + (c[0] + 0.5) * cs, oy + (c[1] + 0.5) * cs]) for c in ref)
        out.append(f'<polyline points="{pts}" fill="none" stroke="#000" stroke-width="1" stroke-dasharray="4 3"/>')
    poses = [r["position"] for r in records if r.get("kind") == "pose"]
    if poses:
        pts = " ".join("%.1f,%.1f" % xy(p) for p in poses)
        out.append(f'<polyline points="{pts}" fill="none" stroke="#1570ef" stroke-width="1.5"/>')
    for st in (r for r in records if r.get("kind") == "step" and r.get("mode_index", 0) != 0):
        x, y = xy(st["position"])
        out.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="2.5" fill="#12b76a"/>')
    return out


def render_html(report: dict, records: list[dict] | None = None, private_areas=None) -> str:
    """A self-contained HTML page of the privacy report (and the run's summary), in the terms of
    the risk model the run planned with (``totals.risk_model``, by its registry capabilities): a
    model with r_high spheres (the paper's) leads with the time inside them and draws them; one
    without (the camera model) leads with the measured seconds a yard was in view at each DORI
    level and the highest px/m, draws the yards coloured by the worst level reached and sorts the
    houses by exposure. ``private_areas``: the world's private area per region
    (:class:`scmp_sim.world.private_areas.PrivateAreas` or a sequence of shapely geometries, ENU
    m), drawn on the camera page's map; without them (a report rebuilt from a log alone) it marks
    each region's centre instead. Noise figures (see :data:`NOISE_REGION_KEYS`) are shown when
    the report holds them, under either model."""
    if risk_model_traits(report["totals"].get("risk_model")).r_high_spheres:
        return _render_sphere(report, records)
    return _render_camera(report, records, private_areas)


# ----------------------------------------------------------------------------------- noise

#: Per-region keys of the noise model's figures (dBA, s), when a run's report has them: the
#: loudest A-weighted level at the region's yard and the time it was above the limit.
NOISE_REGION_KEYS = ("noise_max_dba", "noise_seconds_above_limit")
#: Keys of ``totals['noise']``: the model's name, the limit (dBA), the source's sound power level
#: L_WA (dB), the time of day the limit is for, and the time (s) the nearest yard was above it.
NOISE_TOTAL_KEYS = ("model", "limit_dba", "source_lwa_db", "time_of_day", "seconds_nearest_yard_above_limit")


def _noise_totals(report: dict) -> dict | None:
    """``totals['noise']`` when the run's report has noise figures, else None."""
    nz = report["totals"].get("noise")
    return nz if isinstance(nz, dict) else None


def _has_noise_columns(report: dict) -> bool:
    return any(k in r for r in report["regions"] for k in NOISE_REGION_KEYS)


def _num_or_none(x) -> float | None:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None


def _limit_label(nz: dict | None) -> str:
    """'55 dBA, day' from the noise totals (what the seconds above the limit are counted against)."""
    if nz is None:
        return "the limit"
    lim = _num_or_none(nz.get("limit_dba"))
    tod = nz.get("time_of_day")
    return (f"{lim:g} dBA" if lim is not None else "the limit") + (f", {tod}" if tod else "")


def _noise_items(report: dict) -> list[tuple[str, str]]:
    """The summary table's noise rows (headline figures): (label as text, value as HTML); none
    without noise figures."""
    nz = _noise_totals(report)
    out: list[tuple[str, str]] = []
    if nz is not None:
        s = _num_or_none(nz.get("seconds_nearest_yard_above_limit"))
        out.append((f"time the nearest yard was above the noise limit ({_limit_label(nz)})",
                    "–" if s is None else f"{s:.1f} s"))
    if _has_noise_columns(report):
        levels = [v for v in (_num_or_none(r.get("noise_max_dba")) for r in report["regions"]) if v is not None]
        out.append(("loudest drone noise at any yard", f"{max(levels):.1f} dBA" if levels else "–"))
    if nz is not None:
        lwa = _num_or_none(nz.get("source_lwa_db"))
        out.append(("noise model (source sound power L_WA)",
                    html.escape(str(nz.get("model", "?"))) + ("" if lwa is None else f" ({lwa:.1f} dB)")))
    return out


def _noise_heads(report: dict) -> str:
    if not _has_noise_columns(report):
        return ""
    return f"<th>max noise (dBA)</th><th>s above {html.escape(_limit_label(_noise_totals(report)))}</th>"


def _noise_cells(report: dict, r: dict) -> str:
    if not _has_noise_columns(report):
        return ""
    mx, s = _num_or_none(r.get("noise_max_dba")), _num_or_none(r.get("noise_seconds_above_limit"))
    return (f"<td class='n'>{'–' if mx is None else f'{mx:.1f}'}</td>"
            f"<td class='n'>{'–' if s is None else f'{s:.1f}'}</td>")


# ------------------------------------------------------------------------- camera-model page

#: Fill colours of the yards on the camera page's map by the worst DORI level any frame saw them
#: at (the video HUD's colours, scmp_sim.outputs.video.DORI_COLOURS, as hex); 'seen' = in some
#: frame but below the first level; 'unseen' = in no frame.
DORI_HEX = {"unseen": "#c8ccd4", "seen": "#b9a8e6", "detect": "#fadc5a", "observe": "#faaa3c",
            "recognise": "#fa6e32", "identify": "#ff3232"}


def exposure_order(regions: list[dict], levels: list[str]) -> list[dict]:
    """The regions sorted most exposed first: by the finest DORI level reached, then the seconds
    at it, then at each coarser level, then the highest px/m, the seconds above the noise limit
    (when there) and the index. ``seconds_at_level`` is cumulative (at or above), so a region with
    more time at identify sorts before one with more time at detect only."""
    lvl = {lv: k for k, lv in enumerate(levels)}

    def key(r):
        secs = r.get("seconds_at_level") or {}
        return (-lvl.get(r.get("top_level"), -1), *(-float(secs.get(lv, 0.0)) for lv in reversed(levels)),
                -(r.get("max_px_per_m") or 0.0), -(_num_or_none(r.get("noise_seconds_above_limit")) or 0.0),
                r["index"])

    return sorted(regions, key=key)


def _yard_colour(r: dict) -> str:
    if r.get("top_level"):
        return DORI_HEX.get(r["top_level"], "#ff3232")
    return DORI_HEX["seen"] if r.get("frames_seen") else DORI_HEX["unseen"]


def _area_list(private_areas) -> list | None:
    if private_areas is None:
        return None
    return list(getattr(private_areas, "polygons", private_areas))


def _svg_camera(records: list[dict], report: dict, private_areas, size: int = 520) -> str:
    """The camera page's map: building footprints, the yards coloured by their worst DORI level
    (one ``<path class="yard">`` per region with a non-empty private area; least exposed drawn
    first, so the worst lie on top), the reference path, the flown track and the cells flown
    with the camera reconfigured. Without the areas, a dot at each seen region's centre."""
    from scmp_sim.outputs.viewer.areas import polygon_parts   # shapely: only for this page

    rs = next(r for r in records if r.get("kind") == "run_started")
    shape = rs["grid_shape"]
    cs = float(rs["cell_size_m"])
    ox, oy = float(rs["grid_origin"][0]), float(rs["grid_origin"][1])
    s = size / max(shape[0] * cs, shape[1] * cs)

    def xy(p) -> tuple[float, float]:
        return (float(p[0]) - ox) * s, size - (float(p[1]) - oy) * s

    def ring(coords) -> str:
        pts = [xy(c) for c in coords]
        return "M" + " L".join(f"{x:.1f} {y:.1f}" for x, y in pts) + " Z"

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size}" viewBox="0 0 {size} {size}">']
    for b in rs.get("buildings") or []:
        fp = b.get("footprint") or []
        if len(fp) >= 3:
            parts.append(f'<path d="{ring(fp)}" fill="#e4e7ec" stroke="#98a2b3" stroke-width="0.3"/>')
    levels = list((report.get("exposure") or {}).get("levels") or [])
    order = list(reversed(exposure_order(report["regions"], levels)))     # least exposed first
    areas = _area_list(private_areas)
    e = html.escape
    for r in order:
        col = _yard_colour(r)
        worst = r.get("top_level") or ("seen" if r.get("frames_seen") else "not seen")
        tip = e(f"region {r['index']} ({r['class']}): {worst}"
                + (f", max {r['max_px_per_m']:.1f} px/m" if r.get("max_px_per_m") is not None else ""))
        if areas is not None:
            geom = areas[r["index"]] if 0 <= r["index"] < len(areas) else None
            polys = polygon_parts(geom)
            if not polys:
                continue
            tol = 0.4 / s                                   # 0.4 px: invisible, and it keeps the page small
            d = " ".join(ring(q.exterior.coords) + "".join(" " + ring(h.coords) for h in q.interiors)
                         for q in (p.simplify(tol, preserve_topology=True) for p in polys) if not q.is_empty)
            parts.append(f'<path class="yard" data-region="{r["index"]}" d="{d}" fill="{col}" fill-rule="evenodd" '
                         f'fill-opacity="0.75" stroke="{col}" stroke-width="0.4"><title>{tip}</title></path>')
        elif r.get("frames_seen"):
            x, y = xy(r["centre_m"])
            parts.append(f'<rect class="yard-centre" data-region="{r["index"]}" x="{x - 2:.1f}" y="{y - 2:.1f}" '
                         f'width="4" height="4" fill="{col}"><title>{tip}</title></rect>')
    parts.extend(_track_svg(rs, records, xy, (ox, oy), cs))
    parts.append("</svg>")
    return "".join(parts)


def _render_camera(report: dict, records: list[dict] | None, private_areas) -> str:
    """The page of a model without r_high spheres (the camera model): what the camera resolved
    of each yard, measured frame by frame, leads; the sphere figures are left to the JSON."""
    e = html.escape
    run = report["run"]
    tot = report["totals"]
    ex = report.get("exposure") or {}
    levels = list(ex.get("levels") or [])
    summary = next((r.get("summary") for r in (records or []) if r.get("kind") == "run_ended"), None) or {}
    status = run.get("status", "")
    rm = tot.get("risk_model") or "unknown"

    def fmt(x, nd=2) -> str:
        return "–" if x is None else f"{x:.{nd}f}"

    out = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
           f"<title>Privacy report: {e(str(run.get('world')))} / {e(str(run.get('planner')))}</title>",
           f"<style>{_CSS}</style></head><body>",
           f"<h1>Privacy report — {e(str(run.get('world')))}, planner {e(str(run.get('planner')))}</h1>",
           f"<p>Perception <b>{e(str(run.get('perception')))}</b>, seed {e(str(run.get('seed')))}, status "
           f"<b class='{'ok' if status == 'goal' else 'bad'}'>{e(str(status))}</b>"
           + (f" ({e(str(run.get('detail')))})" if run.get("detail") else "") + ". "
           f"This run planned with the <b>{e(str(rm))}</b> model: what the gimbal camera resolves of each "
           "house's yard (its private area), in DORI levels (detect, observe, recognise, identify).</p>",
           "<h2>Summary</h2><table>"]
    seen = [r for r in report["regions"] if r.get("frames_seen")]
    items: list[tuple[str, str]] = []
    if ex.get("measured"):
        items += [(f"time some yard was in view at {e(lv)} or higher",
                   f"{tot['seconds_any_region_at_level'][lv]:.1f} s") for lv in levels]
        top = max(seen, key=lambda r: r["max_px_per_m"] or 0.0, default=None)
        items.append(("highest pixel density any frame saw a yard at",
                      "–" if top is None or top["max_px_per_m"] is None
                      else f"{top['max_px_per_m']:.1f} px/m (region {top['index']})"))
        items.append(("yards seen in some frame", f"{tot['regions_seen']} of {tot['regions']}"))
    else:
        items.append(("time some yard was in view", "no frame was measured"))
    items += [(e(k), v) for k, v in _noise_items(report)]
    items += [("frames measured", str(tot.get("exposure_frames", 0))),
              (f"accrued privacy risk (PR, the {e(str(rm))} model)", fmt(tot.get("accrued_risk"), 3)),
              ("private regions in the world", str(tot["regions"])),
              ("known before flight / detected in flight / never detected",
               f"{tot['regions_known_before_flight']} / {tot['regions_detected_in_flight']} / "
               f"{tot['regions_never_detected']}"),
              ("flight time", fmt(tot.get("flight_time_s"), 1) + " s")]
    for k in ("steps", "completion_time_s", "intrusion_rate", "exposure_rate", "reconfigurations", "replans",
              "realtime_factor"):
        if k in summary:
            v = summary[k]
            items.append((k.replace("_", " "), fmt(v, 3) if isinstance(v, float) else e(str(v))))
    out += [f"<tr><th style='text-align:left'>{k}</th><td class='n'>{v}</td></tr>" for k, v in items]
    out.append("</table>")
    if records:
        legend = " ".join(f"<span style='background:{DORI_HEX[k]};padding:0 .4em'>{e(k)}</span>"
                          for k in ("unseen", "seen", *levels) if k in DORI_HEX)
        what = ("the yards (private areas), coloured by the highest DORI level any frame saw them at"
                if private_areas is not None else
                "a square at the centre of each yard seen (the world's private areas were not given)")
        out += ["<h2>Map</h2><p class='muted'>Top-down: grey the buildings, " + what + "; blue the flown track, "
                "dashed black the reference path, green dots cells flown with the camera reconfigured.</p>",
                f"<p>{legend}</p>", _svg_camera(records, report, private_areas)]
    noisy = [r for r in report["regions"] if not r.get("frames_seen")
             and (_num_or_none(r.get("noise_seconds_above_limit")) or 0.0) > 0]
    rows = exposure_order(seen + noisy, levels)
    out += [f"<h2 id='exposure'>Houses by exposure ({len(seen)} of {tot['regions']} seen"
            + (f", {len(noisy)} more above the noise limit" if noisy else "") + ")</h2>",
            f"<p class='muted'>{e(ex.get('method', EXPOSURE_METHOD))}. Sorted by the seconds at the finest level "
            "reached, then at each coarser one. Houses never in a frame"
            + (" nor above the noise limit" if _has_noise_columns(report) else "")
            + " are left out here; the JSON report lists all.</p>",
            "<table class='exposure'><tr><th>region</th><th>class</th><th>cell</th><th>top level</th>"
            + "".join(f"<th>s at &ge; {e(lv)}</th>" for lv in levels)
            + "<th>max px/m</th><th>frames seen</th>" + _noise_heads(report)
            + "<th>min distance (m)</th><th>accrued risk</th><th>detected</th></tr>"]
    for r in rows:
        px = "–" if r["max_px_per_m"] is None else f"{r['max_px_per_m']:.1f}"
        risk = "inf" if r["accrued_risk_infinite"] else fmt(r["accrued_risk"], 3)
        top = r["top_level"] or ("below " + (levels[0] if levels else "any level") if r["frames_seen"] else "not seen")
        out.append(f"<tr data-region='{r['index']}'><td class='n'>{r['index']}</td><td>{e(r['class'])}</td>"
                   f"<td>{tuple(r['cell'])}</td><td>{e(top)}</td>"
                   + "".join(f"<td class='n'>{r['seconds_at_level'].get(lv, 0.0):.1f}</td>" for lv in levels)
                   + f"<td class='n'>{px}</td><td class='n'>{r['frames_seen']}</td>" + _noise_cells(report, r)
                   + f"<td class='n'>{fmt(r['min_distance_m'], 1)}</td><td class='n'>{risk}</td>"
                   f"<td>{e(r['detected'])}</td></tr>")
    out.append("</table>")
    out.append("<p class='muted'>min distance: the least distance (m) from the pose samples and cell arrivals "
               f"to the region's cell centre; accrued risk: the region's share of the {e(str(rm))} model's PR, as the "
               "mission loop logged it per step. The JSON report holds every figure of every region.</p>")
    out.append("</body></html>")
    return "\n".join(out)


def _render_sphere(report: dict, records: list[dict] | None) -> str:
    """The page of a model with r_high spheres (the paper's): it leads with the time inside them."""
    e = html.escape
    run = report["run"]
    tot = report["totals"]
    summary = next((r.get("summary") for r in (records or []) if r.get("kind") == "run_ended"), None) or {}
    status = run.get("status", "")
    rows = sorted((r for r in report["regions"]
                   if r["time_inside_r_high_s"] > 0 or (r["accrued_risk"] or 0) > 0 or r["accrued_risk_infinite"]
                   or (r["min_distance_m"] is not None and r["min_distance_m"] <= 2 * r["r_high_m"])),
                  key=lambda r: (-(math.inf if r["accrued_risk_infinite"] else (r["accrued_risk"] or 0.0)),
                                 r["min_distance_m"] if r["min_distance_m"] is not None else math.inf))

    def fmt(x, nd=2) -> str:
        return "–" if x is None else f"{x:.{nd}f}"

    out = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
           f"<title>Privacy report: {e(str(run.get('world')))} / {e(str(run.get('planner')))}</title>",
           f"<style>{_CSS}</style></head><body>",
           f"<h1>Privacy report — {e(str(run.get('world')))}, planner {e(str(run.get('planner')))}</h1>",
           f"<p>Perception <b>{e(str(run.get('perception')))}</b>, seed {e(str(run.get('seed')))}, status "
           f"<b class='{'ok' if status == 'goal' else 'bad'}'>{e(str(status))}</b>"
           + (f" ({e(str(run.get('detail')))})" if run.get("detail") else "") + ".</p>",
           "<h2>Summary</h2><table>"]
    items = [("accrued privacy risk (PR, eq 2)", fmt(tot.get("accrued_risk"), 3)),
             ("private regions in the world", tot["regions"]),
             ("known before flight / detected in flight / never detected",
              f"{tot['regions_known_before_flight']} / {tot['regions_detected_in_flight']} / "
              f"{tot['regions_never_detected']}"),
             ("regions whose r_high sphere the UAV entered or that accrued risk", tot["regions_entered"]),
             ("time inside some r_high sphere", f"{tot['time_inside_any_r_high_s']:.1f} s"),
             ("flight time", fmt(tot.get("flight_time_s"), 1) + " s")]
    items[5:5] = _noise_items(report)
    for k in ("steps", "completion_time_s", "intrusion_rate", "exposure_rate", "reconfigurations", "replans",
              "realtime_factor"):
        if k in summary:
            v = summary[k]
            items.append((k.replace("_", " "), fmt(v, 3) if isinstance(v, float) else e(str(v))))
    out += [f"<tr><th style='text-align:left'>{e(str(k))}</th><td class='n'>{v}</td></tr>" for k, v in items]
    out.append("</table>")
    if records:
        out += ["<h2>Map</h2><p class='muted'>Top-down: blue the flown track, dashed black the reference path, "
                "green dots cells flown with the camera reconfigured; circles are the private regions' r_high "
                "(red: risk accrued, orange: entered, grey: not approached).</p>", _svg(records, report)]
    out += [f"<h2>Regions approached ({len(rows)} of {tot['regions']})</h2>",
            f"<p class='muted'>{e(report['method'])}. Regions never within 2 r_high of the UAV are left out here; "
            "the JSON report lists all.</p>",
            "<table><tr><th>region</th><th>class</th><th>cell</th><th>min distance (m)</th><th>r_high (m)</th>"
            "<th>time inside r_high (s)</th><th>camera while inside</th><th>accrued risk</th>"
            + _noise_heads(report) + "<th>detected</th></tr>"]
    for r in rows:
        cam = ", ".join(f"{e(k)} {v:.1f} s" for k, v in r["camera_inside_s"].items()) or "–"
        risk = "inf" if r["accrued_risk_infinite"] else fmt(r["accrued_risk"], 3)
        out.append(f"<tr><td class='n'>{r['index']}</td><td>{e(r['class'])}</td><td>{tuple(r['cell'])}</td>"
                   f"<td class='n'>{fmt(r['min_distance_m'], 1)}</td><td class='n'>{r['r_high_m']:.0f}</td>"
                   f"<td class='n'>{r['time_inside_r_high_s']:.1f}</td><td>{cam}</td><td class='n'>{risk}</td>"
                   + _noise_cells(report, r) + f"<td>{e(r['detected'])}</td></tr>")
    out.append("</table>")
    out += _exposure_html(report)
    out.append("</body></html>")
    return "\n".join(out)


#: Rows of the HTML report's table of the most exposed regions.
TOP_REGIONS = 15


def _exposure_html(report: dict) -> list[str]:
    """The measured-exposure section: run totals and the most exposed regions (highest level,
    then longest at it, then densest)."""
    e = html.escape
    tot = report["totals"]
    ex = report.get("exposure") or {}
    levels = list(ex.get("levels") or [])
    out = ["<h2 id='exposure'>Measured exposure (camera frames)</h2>"]
    rm = tot.get("risk_model") or "unknown"
    if not ex.get("measured"):
        return out + [f"<p class='muted'>No frame was measured (pose-only frames, a world without private areas "
                      f"or physical camera modes). The planner's risk model: {e(str(rm))}.</p>"]
    out.append(f"<p class='muted'>{e(ex.get('method', ''))}. Measured whichever risk model planned; this run "
               f"planned with the <b>{e(str(rm))}</b> model.</p>")
    items = [("risk model the planner used", e(str(rm))), ("frames measured", tot["exposure_frames"]),
             ("regions seen in some frame", f"{tot['regions_seen']} of {tot['regions']}")]
    items += [(f"time with some region at {e(lv)} or higher", f"{tot['seconds_any_region_at_level'][lv]:.1f} s")
              for lv in levels]
    out.append("<table>")
    out += [f"<tr><th style='text-align:left'>{k}</th><td class='n'>{v}</td></tr>" for k, v in items]
    out.append("</table>")
    seen = [r for r in report["regions"] if r.get("frames_seen")]
    lvl = {lv: k for k, lv in enumerate(levels)}

    def key(r):
        k = lvl.get(r["top_level"], -1)
        at_top = r["seconds_at_level"].get(r["top_level"], 0.0) if r["top_level"] else 0.0
        return (-k, -at_top, -(r["max_px_per_m"] or 0.0), r["index"])

    rows = sorted(seen, key=key)[:TOP_REGIONS]
    out += [f"<h3>Most exposed regions ({len(rows)} of {len(seen)} seen)</h3>",
            "<table class='exposure'><tr><th>region</th><th>class</th><th>cell</th><th>frames seen</th>"
            "<th>max px/m</th><th>top level</th>" + "".join(f"<th>s at &ge; {e(lv)}</th>" for lv in levels) + "</tr>"]
    for r in rows:
        px = "–" if r["max_px_per_m"] is None else f"{r['max_px_per_m']:.1f}"
        out.append(f"<tr><td class='n'>{r['index']}</td><td>{e(r['class'])}</td><td>{tuple(r['cell'])}</td>"
                   f"<td class='n'>{r['frames_seen']}</td><td class='n'>{px}</td>"
                   f"<td>{e(r['top_level'] or 'below ' + (levels[0] if levels else 'any level'))}</td>"
                   + "".join(f"<td class='n'>{r['seconds_at_level'][lv]:.1f}</td>" for lv in levels) + "</tr>")
    out.append("</table>")
    return out


# ----------------------------------------------------------------------------------- files


def _write(path: Path, text: str) -> None:
    """Write via a temporary file and rename: a half-written output never replaces a whole one."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def write_summary(out_dir: str | Path, summary: dict) -> Path:
    p = Path(out_dir) / SUMMARY_JSON
    _write(p, json.dumps(summary, indent=1, default=_default))
    return p


@dataclass(frozen=True)
class NoiseContext:
    """What the report needs to measure what residents heard: the world's yards (a PrivateAreas,
    one per region), the time of day whose limit applies, and the noise model the run planned
    with (its name; ``none`` is measured all the same, with the same physics, and says so)."""

    areas: Any
    time_of_day: str
    model: str


def add_noise(report: dict, records: list[dict], ctx: NoiseContext) -> dict:
    """Put the noise figures into ``report`` (in place; returned): per region
    :data:`NOISE_REGION_KEYS` (:func:`scmp_sim.world.noise.house_noise` over the run's pose
    samples, each standing for 1 / pose rate seconds) and ``totals['noise']``
    (:data:`NOISE_TOTAL_KEYS`; the time the nearest, i.e. loudest, yard was above the limit)."""
    # shapely and the noise model: only for a run with yards
    from scmp_sim.vehicle.acoustics import load_noise
    from scmp_sim.world.noise import house_noise, level_at_nearest_yard

    rs = next(r for r in records if r.get("kind") == "run_started")
    dt = 1.0 / float((rs.get("settings") or {}).get("pose_hz") or 5.0)
    pos = np.array([p["position"] for p in records if p.get("kind") == "pose"], dtype=float).reshape(-1, 3)
    params = load_noise()
    houses = house_noise(pos, dt, ctx.areas, params, ctx.time_of_day)
    for o in report["regions"]:
        i = int(o["index"])                      # the world's region index: the areas' order
        if 0 <= i < len(houses):
            o["noise_max_dba"] = None if houses[i]["noise_max_dba"] is None else round(houses[i]["noise_max_dba"], 2)
            o["noise_seconds_above_limit"] = round(houses[i]["noise_seconds_above_limit"], 3)
    rated = params.rated_limit_dba(ctx.time_of_day)
    above = sum(1 for q in pos if level_at_nearest_yard(q, ctx.areas, params)[0] > rated)
    report["totals"]["noise"] = {"model": ctx.model, "limit_dba": params.limit_dba(ctx.time_of_day),
                                 "source_lwa_db": params.source_lwa_db, "time_of_day": ctx.time_of_day,
                                 "seconds_nearest_yard_above_limit": round(above * dt, 3),
                                 "rated_limit_dba": rated}
    return report


def write_privacy_report(out_dir: str | Path, records: list[dict], private_areas=None,
                         noise: NoiseContext | None = None) -> tuple[Path, Path]:
    """``privacy_report.json`` and ``privacy_report.html`` of a run's records; ``private_areas``
    (the world's, one per region: ``Scenario.private_areas()``) are drawn on the HTML map of a
    model without r_high spheres (see :func:`render_html`); ``noise``: measure what the yards
    heard (:func:`add_noise`)."""
    rep = privacy_report(records)
    if noise is not None:
        add_noise(rep, records, noise)
    pj = Path(out_dir) / REPORT_JSON
    ph = Path(out_dir) / REPORT_HTML
    _write(pj, json.dumps(rep, indent=1, default=_default))
    _write(ph, render_html(rep, records, private_areas))
    return pj, ph


def _default(x: Any):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


# ----------------------------------------------------------------------------- on screen

def _fmt(v, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _shown(path: Path, out: Path) -> str:
    """A file's name relative to the output directory, or its whole path when it lies elsewhere."""
    try:
        return str(Path(path).resolve().relative_to(Path(out).resolve()))
    except ValueError:
        return str(path)


def screen_summary(s: dict, out: Path, files: list[Path]) -> str:
    """The few lines ``scmp-sim run`` prints at the end of a run: outcome, budget, metrics, outputs."""
    lines = [f"{s['world']}: {s['planner']} with {s['perception']} perception, seed {s['seed']}: "
             f"{s['status'].upper()}" + (f" ({s['detail']})" if s.get("detail") else ""),
             f"  steps {s['steps']} of T_plan {s['t_plan']:g}; completion {_fmt(s['completion_time_s'], 1)} s "
             f"(budget {s['time_budget_s']:.0f} s + {s['time_allowance_s']:.0f} s allowance: "
             f"{'within' if s['within_budget'] else 'NOT within'})",
             f"  PR {_fmt(s['pr'], 3)}   intrusion {100 * s['intrusion_rate']:.1f}%   exposure "
             f"{100 * s['exposure_rate']:.1f}%   reconfigured {100 * s['reconfiguration_rate']:.1f}% "
             f"({s['reconfigurations']} mode changes)   replans {s['replans']}",
             f"  regions {s['regions']}: {s['regions_known_before_flight']} known before flight, "
             f"{s['regions_detected_in_flight']} detected in flight ({s['extra_regions']} extra believed); "
             f"{s['frames']} frames, {s['detections']} detections",
             f"  crash: {'YES' if s['crashed'] else 'no'}   sim {s['sim_time_s']:.1f} s in {s['wall_time_s']:.1f} s "
             f"wall: {_fmt(s['realtime_factor'], 1)}x real time",
             f"  outputs in {out}/: " + ", ".join(_shown(p, out) for p in files)]
    if s.get("event_errors"):
        lines.append("  subscriber errors: " + "; ".join(s["event_errors"]))
    return "\n".join(lines)
