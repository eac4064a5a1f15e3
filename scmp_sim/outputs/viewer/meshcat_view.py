"""Live meshcat view of a run: subscribe it to the run's EventBus and open ``.url``.

    view = MeshcatView()              # starts a meshcat server on 127.0.0.1 (a free port from 7000)
    bus.subscribe(view); print(view.url)

What it draws (see :mod:`scmp_sim.outputs.viewer.drawing` for the scene tree and
:mod:`scmp_sim.outputs.viewer.scene3d` for the colours, after the paper's Fig. 2): buildings by class
and height, the private regions' r_low / r_high spheres (grey shells until a region is known,
then red / orange), the reference path black, phase-1 detours blue, phase-2 (camera
reconfigured) segments green, the M100 and its camera frustum following the PoseSample events;
with ``private_areas`` (``Scenario.private_areas()``: RunStarted carries no polygons) the regions'
yards, one flat translucent mesh per class on the ground.

Binding: the web server listens on ``host`` only (default 127.0.0.1; meshcat's own server
would listen on every interface, see :mod:`scmp_sim.outputs.viewer.server`); give host="0.0.0.0" to
let other machines watch. The ZeroMQ command socket is always on 127.0.0.1.

Watching a fast flight: the simulator flies many times faster than real time; ``pace`` (simulated
seconds per wall-clock second, e.g. 1.0 or 5.0) makes the view sleep on pose events so the
flight plays at that speed, and :meth:`hold` keeps serving after the run until Ctrl-C.

Cost: every drawing command is one round trip to the server (~0.2-1 ms); poses are sent at most
``max_pose_hz`` times per wall-clock second (default 30: a browser shows no more), so a fast
simulated flight is not slowed by its viewer. ``close()`` stops the server (the browser keeps
the last picture but cannot reconnect): keep a static HTML (``HtmlRecorder``) for afterwards.
"""

from __future__ import annotations

import time

from scmp_sim.outputs.viewer.drawing import RunDrawing
from scmp_sim.outputs.viewer.server import LOOPBACK, MeshcatServer


class MeshcatView:
    """Live 3D view of the event stream on a meshcat server at ``host``:``port`` (port None:
    the first free one from 7000). ``url``: what to open in a browser."""

    def __init__(self, host: str = LOOPBACK, port: int | None = None, *, max_pose_hz: float = 30.0,
                 pace: float | None = None, private_areas=None) -> None:
        if pace is not None and not pace > 0:
            raise ValueError(f"pace must be > 0 (simulated seconds per wall second), got {pace!r}")
        self.server = MeshcatServer(host=host, port=port)
        self.pace = pace
        self._pace_origin: tuple[float, float] | None = None     # (simulated t, wall time)
        self.vis = self.server.visualizer()
        self.private_areas = private_areas
        self.drawing = RunDrawing(self.vis, private_areas)
        self.max_pose_hz = float(max_pose_hz)
        self._last_pose_wall = -1e9
        self._pending_pose = None
        self._drawn_version = -1
        self.started = False
        self.closed = False
        self.events_seen = 0

    @property
    def url(self) -> str:
        return self.server.web_url

    def on_event(self, ev) -> None:
        self.events_seen += 1
        kind = getattr(ev, "kind", "")
        d = self.drawing
        if kind == "run_started":
            self.vis["world"].delete()
            self.drawing = d = RunDrawing(self.vis, self.private_areas)
            d.start(ev)
            self.started = True
            self._redraw()
        elif not self.started:
            return
        elif kind == "pose":
            self._wait_for_pace(float(ev.t))
            self._pending_pose = ev
            now = time.monotonic()
            if now - self._last_pose_wall >= 1.0 / self.max_pose_hz:
                self._flush_pose()
                self._last_pose_wall = now
        elif kind == "plan":
            if ev.phase != "abort":
                d.tracker.change(ev.phase, ev.cells, ev.modes)
                self._redraw()
        elif kind == "step":
            d.tracker.arrive(ev.cell)
            self._redraw()
        elif kind == "map_update":
            d.add_known(ev.known_regions)
        elif kind == "vehicle":
            d.note(ev)
        elif kind == "frame":
            k = getattr(getattr(ev.frame, "intrinsics", None), "hfov_deg", None)
            if k is not None and abs(float(k) - d.hfov_deg) > 0.5:
                d.hfov_deg = float(k)
                d._draw_uav()
        elif kind == "run_ended":
            self._flush_pose()

    def _wait_for_pace(self, t: float) -> None:
        """With ``pace``: sleep until wall time has caught up with simulated time / pace (the
        bus is synchronous, so this slows the whole flight down to a watchable speed)."""
        if self.pace is None:
            return
        now = time.monotonic()
        if self._pace_origin is None or t < self._pace_origin[0]:
            self._pace_origin = (t, now)
            return
        due = self._pace_origin[1] + (t - self._pace_origin[0]) / self.pace
        if due > now:
            time.sleep(min(due - now, 5.0))

    def hold(self, timeout_s: float | None = None) -> None:
        """Keep serving the view (the server runs in its own process) until Ctrl-C or
        ``timeout_s`` seconds: for a command that flew faster than anyone could watch."""
        t_end = None if timeout_s is None else time.monotonic() + float(timeout_s)
        try:
            while self.server.alive() and (t_end is None or time.monotonic() < t_end):
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass

    def _flush_pose(self) -> None:
        p = self._pending_pose
        if p is not None:
            self.drawing.pose_uav(p.position, p.attitude, p.gimbal_pitch, p.gimbal_yaw)
            self._pending_pose = None

    def _redraw(self) -> None:
        t = self.drawing.tracker
        if t.version != self._drawn_version:
            self.drawing.draw_trajectory("world/paths/trajectory/current")
            self._drawn_version = t.version

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            if self.started and self.server.alive():
                self._flush_pose()
        finally:
            self.server.close()

    def __enter__(self) -> "MeshcatView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
