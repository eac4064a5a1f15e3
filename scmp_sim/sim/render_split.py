"""A camera frame rendered by two processes at once: this one and a helper holding a replica scene.

Why: a SIL mission's camera frames are most of its work (63 % of a Portland mission's wall time
on the Xeon, BENCHMARKS.md "Software in the loop"), and TinyRenderer is one thread that holds
the GIL (two render clients in two threads of one process take as long as one after the
other, measured here), so the second core of a lone mission sat idle. The rows of a frame are
independent, so :class:`SplitRender` renders rows ``[0, s)`` here and ``[s, H)`` in a helper
process at the same time, each through the same :meth:`Renderer.render_rows` (the band's own
pinhole camera: the same intrinsics with the principal point moved up by the band's first
row, so every pixel samples the same ray as in the whole frame; the city look's ground, grain
and shadows depend on the ray alone, the sky gradient on the row in the whole frame). The
split row follows the two processes' measured times (the cost of a row is far from uniform: a
frame looking down on the city is dearer where the roofs are), so both finish together.

The split frame is the whole frame's: TinyRenderer's band through the shifted principal point
rasterises the same pixels with the same colours and segmentation, the ground and the look's
pass compute each ray from the pixel's row in the whole frame, and the split row is even with
one row of overlap above it (the look marches shadows on even rows and fills the others in from
the rows around them). Only the depth of rasterised pixels (buildings, trees, the UAV) may
differ, in the float32 z-buffer's last bits (TinyRenderer interpolates it from the band's own
screen coordinates): measured up to 0.13 m at 100-200 m, a relative 1e-3; the ground's depth
is computed and equal. tests/test_render_split.py checks all of it.

The helper is spawned (not forked: the parent's numba/OpenMP threads) with the scene's city,
meshes and look, builds its own render client (about 1-2 s, while the vehicle takes off), and
runs one thread of each pool (:func:`scmp_sim.threads.apply`). Until it is ready, and if it
fails or is closed, frames are rendered here whole.

Imports: numpy, the standard library's multiprocessing, :mod:`scmp_sim.threads`; in the helper
pybullet and this package's scene and camera modules.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass

import numpy as np

from scmp_sim import threads

#: Bounds of the share of rows rendered here (the rest by the helper), and the smoothing of
#: the share from one frame to the next (weight of the newest measurement).
MIN_SHARE, MAX_SHARE, SMOOTHING = 0.1, 0.9, 0.5
#: Seconds to wait for the helper's band before rendering it here instead.
BAND_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class ReplicaSpec:
    """What the helper builds its scene from: the city, its meshes (a MeshSet), the scene's
    keyword arguments (look, look_seed, streets, render_dir) and the renderer kind."""

    city: object
    mesh_set: object
    scene_kw: dict
    renderer: str
    light_direction: tuple[float, float, float]


def build_replica(spec: ReplicaSpec):
    """(scene, renderer): a CityScene of ``spec`` in this process, with its own physics client and
    its render client started, and a Renderer of the spec's kind and light: the replica a helper
    process renders with (frame bands here, the run video's chase view in
    :func:`scmp_sim.assembly.video_recorder`)."""
    # pybullet and numba (the scene, the renderer, the city look): heavy, in the helper only
    import pybullet as p

    from .camera import Renderer
    from .scene import CityScene

    client = p.connect(p.DIRECT)
    scene = CityScene(spec.city, spec.mesh_set, client, **spec.scene_kw)
    renderer = Renderer(spec.renderer, light_direction=spec.light_direction)
    scene.render_world(renderer.name)
    return scene, renderer


def replica_of(scene, renderer) -> ReplicaSpec:
    """The spec a helper rebuilds ``scene`` and ``renderer`` from (the default scene keywords:
    the simulator's own scene)."""
    return ReplicaSpec(scene.city, scene.mesh_set, {"look": scene.look, "look_seed": scene.look_seed},
                       renderer.name, tuple(renderer.light_direction))


def _helper(conn, spec: ReplicaSpec) -> None:
    """The helper process: build the replica, then render the bands it is sent until told to stop."""
    threads.apply(1)
    try:
        scene, renderer = build_replica(spec)
        conn.send(("ready", renderer.name))
    except Exception as e:                       # the parent renders whole frames instead
        conn.send(("failed", f"{type(e).__name__}: {e}"))
        return
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        if msg is None:
            break
        eye, rot, k, rows, uav_pose, segmentation = msg
        t0 = time.perf_counter()
        try:
            out = renderer.render_rows(scene, eye, rot, k, rows, uav_pose, segmentation)
            conn.send(("band", out, time.perf_counter() - t0))
        except Exception as e:
            conn.send(("failed", f"{type(e).__name__}: {e}"))
    scene.close()


class SplitRender:
    """Renders frames of a scene with a helper process (see the module docstring).
    ``render(renderer, scene, eye, rot, k, uav_pose, segmentation)`` -> (rgb, depth, seg) of the
    whole frame, as :meth:`Renderer.render_rows` of all rows would give it."""

    def __init__(self, spec: ReplicaSpec) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_helper, args=(child, spec), daemon=True, name="scmp-render-helper")
        self._proc.start()
        child.close()
        self.state = "starting"          # starting | ready | failed | closed
        self.detail = ""
        self.share = 0.5                 # rows rendered here
        self.frames_split = 0
        self.frames_whole = 0
        self.last_times = (0.0, 0.0)     # (here, helper) seconds of the last split frame

    def _poll_ready(self) -> bool:
        if self.state == "starting" and self._conn.poll():
            kind, detail = self._conn.recv()
            self.state = "ready" if kind == "ready" else "failed"
            self.detail = str(detail)
        return self.state == "ready"

    def render(self, renderer, scene, eye, rot, k, uav_pose, segmentation: bool):
        h = int(k.height)
        if h < 4 or not self._poll_ready():
            self.frames_whole += 1
            return renderer.render_rows(scene, eye, rot, k, (0, h), uav_pose, segmentation)
        # an even split row: the look's shadows are marched on even rows and filled in between
        s = min(h - 2, max(2, 2 * int(round(self.share * h / 2))))
        self._conn.send((eye, rot, k, (s, h), uav_pose, segmentation))
        t0 = time.perf_counter()
        # one row more than kept: the band's last (odd) row takes its shadows from the row below
        top = renderer.render_rows(scene, eye, rot, k, (0, s + 1), uav_pose, segmentation)
        top = tuple(None if a is None else a[:s] for a in top)
        t_here = time.perf_counter() - t0
        if not self._conn.poll(BAND_TIMEOUT_S):
            self.state, self.detail = "failed", f"no band from the helper within {BAND_TIMEOUT_S:g} s"
            bottom = renderer.render_rows(scene, eye, rot, k, (s, h), uav_pose, segmentation)
            t_there = t_here
        else:
            msg = self._conn.recv()
            if msg[0] != "band":
                self.state, self.detail = "failed", str(msg[1])
                bottom = renderer.render_rows(scene, eye, rot, k, (s, h), uav_pose, segmentation)
                t_there = t_here
            else:
                bottom, t_there = msg[1], float(msg[2])
        self.frames_split += 1
        self.last_times = (t_here, t_there)
        # the share that would have made both take as long, from each side's seconds per row
        rate_here, rate_there = t_here / s, t_there / (h - s)
        if rate_here > 0 and rate_there > 0:
            want = rate_there / (rate_here + rate_there)
            self.share = min(MAX_SHARE, max(MIN_SHARE, (1 - SMOOTHING) * self.share + SMOOTHING * want))
        rgb = np.concatenate([top[0], bottom[0]])
        depth = np.concatenate([top[1], bottom[1]])
        seg = None if top[2] is None else np.concatenate([top[2], bottom[2]])
        return rgb, depth, seg

    def close(self) -> None:
        if self.state == "closed":
            return
        self.state = "closed"
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=2.0)
        self._conn.close()
