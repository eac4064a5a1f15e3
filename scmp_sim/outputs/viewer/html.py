"""Static HTML of a whole run: one self-contained file, animated, that opens from disk.

    rec = HtmlRecorder("run.html"); bus.subscribe(rec)   # ... fly ...; bus.close() writes it

On ``close()`` the recorder draws the run into a meshcat server of its own (started on
127.0.0.1 for the few seconds this takes, then stopped), adds a ``meshcat.animation.Animation``
of the flight, and saves meshcat's ``static_html()``: the page inlines meshcat's JavaScript
(three.js included) and every drawing command as ``data:`` URLs, so it needs no server and
fetches nothing from the network (checked by tests/test_viewer_html.py with a browser whose
every network request would go through a recording proxy).

What it shows: the scene of :class:`scmp_sim.outputs.viewer.meshcat_view.MeshcatView` (buildings,
risk spheres, reference black, phase-1 blue, phase-2 green, the M100 and its frustum; the
regions' private areas, one flat translucent mesh per class, when ``private_areas`` is given), and
an animation played at ``speed`` x (default: fast enough that the flight lasts about a minute):
the M100 and its gimbal follow the recorded poses (keyframes at ``keyframe_hz`` simulated Hz),
each plan version of the trajectory shows from the time it was made until the next replaces
it, regions' spheres turn from grey to red / orange when they become known. A caption (top left)
gives the flight time, the risk accrued, the camera mode and the planner phase as the animation
plays, and a legend. Open ``run.html#t=end`` (or ``#t=<seconds of flight>``) to start paused at
that moment: the final Fig. 2 picture with ``#t=end``. meshcat's own controls (top right, "Open
Controls" > Animations) play, pause and scrub.
"""

from __future__ import annotations

import html as html_lib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import meshcat.animation as ma
import numpy as np

from scmp_sim.outputs.viewer import areas as pa
from scmp_sim.outputs.viewer import scene3d as s3
from scmp_sim.outputs.viewer.drawing import RunDrawing
from scmp_sim.outputs.viewer.server import MeshcatServer
from scmp_sim.world.risk_model import risk_model_traits


@dataclass
class _Recording:
    started: object = None
    ended: object = None
    poses: list = field(default_factory=list)        # (t, position, attitude, pitch, yaw)
    timeline: list = field(default_factory=list)     # (t, risk, mode, phase)
    plans: list = field(default_factory=list)        # ("plan", ev) / ("step", ev)
    known: list = field(default_factory=list)        # (t, indices)
    notes: list = field(default_factory=list)


class HtmlRecorder:
    """Collects a run's events; ``close()`` writes the self-contained animated HTML to ``path``.

    keyframe_hz: pose keyframes per simulated second (5 keeps a 10-minute flight ~3,000 keys);
    speed: playback speed-up (None: the flight plays in about ``target_s`` seconds, never slower
    than real time); private_areas: one geometry per planner region (``Scenario.private_areas()``),
    drawn by region class (:class:`~scmp_sim.outputs.viewer.drawing.RunDrawing`), or None."""

    def __init__(self, path, *, keyframe_hz: float = 5.0, speed: float | None = None, target_s: float = 60.0,
                 private_areas=None) -> None:
        self.path = Path(path)
        self.private_areas = private_areas
        self.area_classes: dict[str, int] = {}
        self.keyframe_hz = float(keyframe_hz)
        self.speed = speed
        self.target_s = float(target_s)
        self.rec = _Recording()
        self._last_key_t = -math.inf
        self._last_pose = None
        self.closed = False
        self.written: Path | None = None

    # --- collecting ----------------------------------------------------------------------------
    def on_event(self, ev) -> None:
        kind = getattr(ev, "kind", "")
        r = self.rec
        if kind == "run_started":
            self.rec = r = _Recording(started=ev)
            self._last_key_t = -math.inf
        elif r.started is None:
            return
        elif kind == "pose":
            self._last_pose = ev
            if ev.t - self._last_key_t >= 1.0 / self.keyframe_hz - 1e-9:
                self._key(ev)
        elif kind in ("plan", "step"):
            r.plans.append((kind, ev))
        elif kind == "map_update":
            if ev.known_regions:
                r.known.append((float(ev.t), tuple(int(i) for i in ev.known_regions)))
        elif kind == "vehicle":
            r.notes.append(ev)
        elif kind == "run_ended":
            r.ended = ev

    def _key(self, ev) -> None:
        self._last_key_t = float(ev.t)
        self.rec.poses.append((float(ev.t), np.asarray(ev.position, dtype=float).copy(),
                               np.asarray(ev.attitude, dtype=float).copy(), float(ev.gimbal_pitch), float(ev.gimbal_yaw)))
        self.rec.timeline.append((round(float(ev.t), 2), round(float(ev.risk), 4), str(ev.camera_mode), str(ev.phase)))

    # --- writing -------------------------------------------------------------------------------
    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._last_pose is not None and (not self.rec.poses or self.rec.poses[-1][0] < self._last_pose.t):
            self._key(self._last_pose)
        self.written = self.write(self.path)

    def write(self, path) -> Path:
        """Write the HTML of what was recorded so far to ``path`` (parents made); returns it."""

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if self.rec.started is None:
            path.write_text("<!DOCTYPE html><html><head><meta charset=utf-8><title>scmp-sim run</title></head>"
                            "<body><p>This run published no RunStarted event: nothing to show.</p></body></html>\n")
            return path
        with MeshcatServer() as server:
            vis = server.visualizer()
            speed = self._draw(vis)
            page = vis.static_html()
        page = self._decorate(page, speed)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(page, encoding="utf-8")
        tmp.replace(path)
        return path

    def _duration(self) -> float:
        r = self.rec
        ts = [p[0] for p in r.poses] + [ev.t for _, ev in r.plans]
        if r.ended is not None:
            ts.append(float(r.ended.t))
        return max(ts) if ts else 0.0

    def _draw(self, vis) -> float:


        r = self.rec
        d = RunDrawing(vis, self.private_areas)
        d.start(r.started)
        self.area_classes = dict(d.area_classes)
        duration = self._duration()
        speed = self.speed if self.speed else max(1.0, duration / max(self.target_s, 1.0))
        fps = 30.0
        frame = lambda t: float(t) / speed * fps      # noqa: E731 - flight seconds -> animation frames
        anim = ma.Animation(default_framerate=fps)

        # trajectory versions: one group each, visible from its time to the next one's
        versions: list[tuple[float, str]] = []
        seen_sig = None
        for kind, ev in r.plans:
            if kind == "plan":
                if ev.phase == "abort":
                    continue
                d.tracker.change(ev.phase, ev.cells, ev.modes)
            else:
                d.tracker.arrive(ev.cell)
            sig = tuple(d.tracker.edges())
            if sig == seen_sig:
                continue
            seen_sig = sig
            name = f"world/paths/trajectory/v{len(versions):04d}"
            d.draw_trajectory(name)
            if versions and abs(versions[-1][0] - float(ev.t)) < 1e-9:   # same moment: replace
                vis[versions[-1][1]].delete()
                versions[-1] = (float(ev.t), name)
            else:
                versions.append((float(ev.t), name))
        if not versions:
            d.draw_trajectory("world/paths/trajectory/v0000")
            versions.append((0.0, "world/paths/trajectory/v0000"))
        end_frame = frame(max(duration, versions[-1][0])) + 1.0
        for i, (t0, name) in enumerate(versions):
            t1 = versions[i + 1][0] if i + 1 < len(versions) else None
            node = anim.at_frame(vis, 0)[name]
            node.set_property("visible", "boolean", i == 0 or t0 <= 0.0)
            if t0 > 0.0:
                anim.at_frame(vis, frame(t0))[name].set_property("visible", "boolean", True)
            if t1 is not None:
                anim.at_frame(vis, frame(t1))[name].set_property("visible", "boolean", False)
            anim.at_frame(vis, end_frame)[name].set_property("visible", "boolean", t1 is None)

        # regions becoming known
        for t, idx in r.known:
            grp = d.add_known(idx)
            if grp is None:
                continue
            anim.at_frame(vis, 0)[grp].set_property("visible", "boolean", t <= 0.0)
            anim.at_frame(vis, frame(t))[grp].set_property("visible", "boolean", True)
            anim.at_frame(vis, end_frame)[grp].set_property("visible", "boolean", True)

        for ev in r.notes:
            p = d.note(ev)
            if p is not None:
                anim.at_frame(vis, 0)[p].set_property("visible", "boolean", False)
                anim.at_frame(vis, frame(ev.t))[p].set_property("visible", "boolean", True)
                anim.at_frame(vis, end_frame)[p].set_property("visible", "boolean", True)

        # the vehicle
        for t, pos, att, pitch, yaw in r.poses:
            body, head, fr = d.uav_matrices(pos, att, pitch, yaw)
            f = anim.at_frame(vis, frame(t))
            f["world/uav"].set_transform(body)
            f["world/uav/model/gimbal"].set_transform(head)
            f["world/uav/frustum"].set_transform(fr)
        if r.poses:
            t, pos, att, pitch, yaw = r.poses[0]
            d.pose_uav(pos, att, pitch, yaw)
        vis.set_animation(anim, play=True, repetitions=1)
        return speed

    @staticmethod
    def _area_swatch(name: str) -> str:
        r, g, b = (round(255 * x) for x in pa.area_rgb(name))
        return f"rgba({r},{g},{b},{pa.AREA_OPACITY_3D})"

    def _decorate(self, page: str, speed: float) -> str:
        """Add the title, the legend, the caption (time, risk, mode, phase) and the #t= handling."""
        r = self.rec
        st = r.started
        title = f"scmp-sim: {st.planner} on {st.world}"
        status = "" if r.ended is None else f" - {r.ended.status}"
        sw = lambda rgb: f"rgb{tuple(int(x) for x in rgb)}"      # noqa: E731
        legend = "".join(
            f'<div><span class="sw" style="background:{c}"></span>{html_lib.escape(n)}</div>' for c, n in [
                (sw(s3.PATH_COLOURS["reference"]), "reference path (offline)"),
                (sw(s3.PATH_COLOURS["phase1"]), "phase 1: risk-free detour (7)"),
                (sw(s3.PATH_COLOURS["phase2"]), "phase 2: camera reconfigured (8)"),
                (sw(s3.PATH_COLOURS["full"]), "full re-solve (EXACT)"),
                ("#c00000", "r_low sphere (denied)")]
            + ([] if not risk_model_traits(getattr(st, "risk_model", "")).r_high_spheres else
               [("#ff8c00", "r_high sphere (risk)"), ("#9090a0", "region not yet known")])
            + [
                ("rgb(205,60,50)", "residential (red, darker = taller)"),
                ("rgb(46,100,170)", "commercial / obstacle (blue)"),
                ("#ffd700", "camera frustum; M100 drawn ~1 cell wide")]
            + [(self._area_swatch(c), f"{pa.AREA_LABEL}: {c}") for c in self.area_classes])
        timeline = json.dumps(r.timeline, separators=(",", ":"))
        box = (f'<div id="scmp-caption"><b>{html_lib.escape(title)}{html_lib.escape(status)}</b>'
               f'<div id="scmp-state">t = 0 s</div><div class="legend">{legend}</div>'
               f'<div class="hint">playback {speed:.3g}x; open with #t=end for the final picture</div></div>')
        style = ("<style>#scmp-caption{position:absolute;left:8px;top:8px;background:rgba(255,255,255,.85);"
                 "font:12px sans-serif;padding:6px 8px;border-radius:4px;max-width:330px;z-index:10}"
                 "#scmp-caption .sw{display:inline-block;width:12px;height:12px;margin-right:6px;"
                 "vertical-align:middle;border:1px solid #555}#scmp-caption .hint{color:#555;margin-top:4px}</style>")
        script = """<script>
(function(){
  var SPEED = %s, TL = %s;
  function wanted(){ var m = /[#&]t=([^&]+)/.exec(location.hash); return m ? m[1] : null; }
  function stateAt(t){
    var lo = 0, hi = TL.length - 1, k = -1;
    while (lo <= hi){ var mid = (lo + hi) >> 1; if (TL[mid][0] <= t){ k = mid; lo = mid + 1; } else hi = mid - 1; }
    return k < 0 ? null : TL[k];
  }
  function show(){
    var a = window.viewer && viewer.animator, el = document.getElementById("scmp-state");
    if (!a || !el) return;
    var t = (a.actions.length ? a.actions[0].time : 0) * SPEED, s = stateAt(t);
    el.textContent = "t = " + t.toFixed(1) + " s" + (s ? "   risk " + s[1].toFixed(3) + "   camera " + s[2] + "   phase " + s[3] : "");
  }
  var tries = 0;
  function settle(){
    var a = window.viewer && viewer.animator;
    if (!a || !a.actions.length || !(a.duration > 0)){ if (tries++ < 600) setTimeout(settle, 50); return; }
    var w = wanted();
    if (w !== null){
      var t = (w === "end") ? a.duration : Math.max(0, parseFloat(w) / SPEED);
      a.pause(); a.seek(Math.min(a.duration, t)); a.display_progress(t);
    }
    document.title = document.title + " [ready]";
    setInterval(show, 200); show();
  }
  window.addEventListener("load", function(){ setTimeout(settle, 0); });
})();
</script>""" % (json.dumps(speed), timeline)
        page = page.replace("<title>MeshCat</title>", f"<title>{html_lib.escape(title)}</title>", 1)
        i = page.rfind("</body>")
        return page[:i] + style + box + script + page[i:]
