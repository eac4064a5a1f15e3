"""The run video: an H.264 MP4 of a chase view and the onboard gimbal view side by side.

    rec = VideoRecorder("run.mp4", chase=ChaseCamera(vehicle.scene)); bus.subscribe(rec)

Frames are written on PoseSample events at ``rate`` frames per *simulated* second: a pose at
time t brings the video up to frame floor((t - t_first) rate) (a pose rate below ``rate``
repeats frames, above it skips poses), so a run of T simulated seconds gives floor(T rate) + 1
frames and plays in real time. ``rate`` is ``fps``, or the run's pose rate where RunStarted
names a lower one (``settings['pose_hz']``, the mission loop's): the picture only changes on a
pose, so a faster file would hold each picture twice or more, encoded and piped to ffmpeg for
nothing (``match_pose_rate=False`` writes at ``fps`` regardless, repeating frames). So the chase
view is rendered once per written frame, at most ``rate`` times per simulated second, and at
the left panel's size (a chase camera with a ``resize`` method is told that size). Each frame:

* left half: ``chase(pose)`` (e.g. :class:`scmp_sim.sim.chase.ChaseCamera`); without a chase
  callable (or when it returns None) a top-down map drawn from the RunStarted event: buildings
  by class, the reference path black, phase-1 detours blue, phase-2 segments green (the 3D
  views' colours), the UAV as a yellow arrow;
* right half: the latest onboard frame (FrameCaptured; held until the next one), letterboxed,
  with its detection boxes (perception.api.BoxDetection: residential classes red, others
  blue, with name and score): drawn once per onboard frame, only its caption line (pitch, age)
  per video frame;
* a HUD (cv2.putText, the Hershey fonts built into OpenCV: nothing to download): simulated
  time, risk accrued, camera mode, planner phase, the run's planner and world, and the DORI
  level of the onboard frame shown (FrameExposed: its ``top_level``, ``none`` below every level;
  absent for a frame not measured), top right over the onboard view. Its layout is drawn for a
  360 px high frame and scaled with the height (``ui``: 2 at the default 1280 x 720, font scale
  and stroke width both doubled), so that it reads the same at any size.

Encoding: imageio-ffmpeg's bundled ffmpeg with libx264 (OpenCV's wheel cannot write H.264
here), yuv420p, CRF ``crf`` (27), preset ``veryfast`` with the diamond motion search and
one-step subpixel refinement (``X264_PARAMS``: ``me=dia:subme=1``), ``+faststart`` so browsers
start playing before the file is loaded. Why those: at 1280 x 720 x264 costs four times what it
did at 640 x 360, and in its own process it shares the same two cores; on frames of the main job
``me=dia:subme=1`` took about a quarter less CPU than plain ``veryfast`` for 5 % more bytes
(``superfast``: a third less CPU but 80 % more bytes; ``ultrafast`` 2.6 times the bytes). The
frames are converted to x264's YUV 4:2:0 in this process (``cv2.cvtColor``, BT.601 studio
range, as ffmpeg converts RGB by default) and handed to ffmpeg's pipe as they are (no bytes
copy), both in a thread of the recorder's own (``_PipeFeeder``: cv2 and the pipe's write release
the GIL, and the write waits whenever x264 is behind): at 1280 x 720 the conversion is 1.2 ms
against 3.4 ms less for ffmpeg's own and half the bytes through the pipe (same file size), and
the run's thread only composes. Sizes must be even.
"""

from __future__ import annotations

import math
import queue
import subprocess
import threading
from pathlib import Path
from typing import Callable

import cv2
import imageio_ffmpeg
import numpy as np

from perception.types import PRIVATE_CLASSES
from scmp_sim.outputs.viewer import scene3d as s3
from scmp_sim.outputs.viewer.scene3d import PlanTracker

#: Detection names drawn red: the detector's private classes and the generic names.
RESIDENTIAL = PRIVATE_CLASSES | {"private", "residential"}
FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX
#: The run video's frame (width, height px): chase view | onboard view, 640 x 720 each.
VIDEO_SIZE = (1280, 720)
#: x264 settings (see the module doc: chosen for encoding time and file size at 1280 x 720).
CRF = 27
PRESET = "veryfast"
X264_PARAMS = ("-x264-params", "me=dia:subme=1")
#: HUD colour of a frame's DORI level (RGB): green none, yellow to red as the level rises;
#: another level name is drawn red.
DORI_COLOURS = {"none": (120, 220, 120), "detect": (250, 220, 90), "observe": (250, 170, 60),
                "recognise": (250, 110, 50), "identify": (255, 50, 50)}


def _cv2():

    return cv2


class _PipeFeeder:
    """Feeds ffmpeg's stdin (an imageio-ffmpeg ``write_frames`` generator, primed) from a thread
    of its own: each queued picture is converted to YUV 4:2:0 (when ``yuv``) and written
    ``count`` times. Why a thread: the conversion (cv2) and the pipe's write both release the
    GIL, and a write waits whenever x264 is behind, so the run's thread hands a picture over and
    goes back to the mission (at most ``depth`` pictures queued, 2.7 MB each at 1280 x 720).
    The first error (ffmpeg gone) is kept; later pictures are dropped and :meth:`check` or
    :meth:`close` raise it in the caller's thread."""

    def __init__(self, writer, yuv: bool, depth: int = 4) -> None:
        self.writer = writer
        self.yuv = bool(yuv)
        self.error: BaseException | None = None
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._thread = threading.Thread(target=self._run, name="video-pipe", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            if self.error is not None:
                continue                   # ffmpeg failed: drain, so that put() never blocks
            frame, count = item
            try:
                if self.yuv:               # x264's own planes (BT.601 studio range: what ffmpeg makes of rgb24)
                    frame = cv2.cvtColor(frame, cv2.COLOR_RGB2YUV_I420)
                for _ in range(count):
                    self.writer.send(frame)    # written as it is (C-contiguous): no bytes copy
            except BaseException as e:     # noqa: BLE001 - raised in the caller's thread by check()
                self.error = e

    def check(self) -> None:
        """Raise the writer's error, if any, here."""
        if self.error is not None:
            raise self.error

    def put(self, frame: np.ndarray, count: int) -> None:
        """Queue ``frame`` (never touched again by the caller) to be written ``count`` times."""
        self.check()
        self._q.put((frame, int(count)))

    def close(self) -> None:
        """Write what is queued, finish the file (ffmpeg exits), raise a kept error."""
        self._q.put(None)
        self._thread.join()
        self.writer.close()
        self.check()


class VideoRecorder:
    """Record a run's events into an H.264 MP4 at ``path`` (see module doc). chase: a callable
    (PoseSample) -> RGB uint8 image or None (with a ``resize((w, h))`` method it is asked for the
    left panel's size); fps: frames per simulated second, at most the run's pose rate unless
    ``match_pose_rate`` is False (``rate``: the one written); size: (width, height) of the whole
    frame in px, both even (default 1280 x 720: two 640 x 720 panels); crf, preset, x264_params:
    the encoder's settings; yuv_in_process: hand ffmpeg YUV 4:2:0 frames converted here rather
    than RGB (see the module doc)."""

    def __init__(self, path, chase: Callable | None = None, fps: float = 10, size: tuple[int, int] = VIDEO_SIZE,
                 *, crf: int = CRF, preset: str = PRESET, x264_params: tuple[str, ...] = X264_PARAMS,
                 yuv_in_process: bool = True, match_pose_rate: bool = True,
                 noise_at: Callable | None = None, noise_limit_dba: float | None = None) -> None:
        w, h = (int(size[0]), int(size[1]))
        if w < 64 or h < 64 or w % 2 or h % 2:
            raise ValueError(f"video size must be even and at least 64x64, got {size!r}")
        if not (fps > 0 and math.isfinite(fps)):
            raise ValueError(f"fps must be > 0, got {fps!r}")
        self.path = Path(path)
        self.chase = chase
        self.fps = float(fps)
        self.rate = self.fps           # frames per simulated second written (see the module doc)
        self.match_pose_rate = bool(match_pose_rate)
        self.size = (w, h)
        self.crf = int(crf)
        self.preset = preset
        self.x264_params = tuple(x264_params)     # extra ffmpeg output options (``X264_PARAMS``)
        self.yuv_in_process = bool(yuv_in_process)  # frames to ffmpeg as YUV 4:2:0 (see the module doc)
        self.left_w = (w // 2) & ~1
        self.right_w = w - self.left_w
        #: HUD scale: the layout is drawn for a 360 px high frame (fonts, strokes, offsets)
        self.ui = h / 360.0
        self.stroke = max(1, int(round(self.ui)))      # text and line width, px
        if chase is not None and callable(getattr(chase, "resize", None)):
            chase.resize((self.left_w, h))
        self.frames_written = 0
        self.frames_composed = 0       # distinct pictures (each written once, or repeated)
        self.panels_drawn = 0          # onboard panels drawn (once per onboard frame shown)
        self.chase_failures = 0
        self.t0: float | None = None
        self.started = None
        self.status = ""
        self._onboard = None          # (rgb, detections, t)
        #: DORI level of the onboard frame shown (FrameExposed.exposure.top_level, "none" below
        #: every level; None: the frame was not measured), drawn in the HUD
        self.dori: str | None = None
        #: (position m) -> (dBA, region) at the nearest yard (:func:`scmp_sim.world.noise.level_at_nearest_yard`
        #: over the world's yards), drawn in the HUD beside the rated limit (dBA; red above it)
        self.noise_at = noise_at
        self.noise_limit_dba = noise_limit_dba
        self._panel = None            # (the onboard panel without its caption, the _onboard it shows)
        self._writer = None
        self._map = None
        self._tracker = None
        self.closed = False

    # --- events ---------------------------------------------------------------------------------
    def on_event(self, ev) -> None:
        kind = getattr(ev, "kind", "")
        if kind == "run_started":
            self.started = ev
            pose_hz = (getattr(ev, "settings", None) or {}).get("pose_hz")
            if self.match_pose_rate and self._writer is None and pose_hz and 0 < float(pose_hz) < self.fps:
                self.rate = float(pose_hz)

            self._tracker = PlanTracker()
            self._tracker.start(ev.reference)
            self._map = None
        elif kind == "frame":
            rgb = getattr(ev.frame, "rgb", None)
            if rgb is not None:
                self._onboard = (np.asarray(rgb), tuple(ev.detections), float(ev.t))
                self.dori = None       # until this frame's exposure arrives (none without a meter)
        elif kind == "exposure":
            top = ev.exposure.top_level
            top = top() if callable(top) else top
            self.dori = str(top) if top else "none"
        elif kind == "plan" and self._tracker is not None and ev.phase != "abort":
            self._tracker.change(ev.phase, ev.cells, ev.modes)
        elif kind == "step" and self._tracker is not None:
            self._tracker.arrive(ev.cell)
        elif kind == "run_ended":
            self.status = str(ev.status)
        elif kind == "pose":
            self._pose(ev)

    def _pose(self, ev) -> None:
        t = float(ev.t)
        if self.t0 is None:
            self.t0 = t
        due = int(math.floor((t - self.t0) * self.rate + 1e-6)) + 1
        if due <= self.frames_written:
            return
        if self._writer is not None:
            self._writer.check()           # ffmpeg failed on an earlier picture: say so now
        frame = self.compose(ev)
        self.frames_composed += 1
        self._open().put(frame, due - self.frames_written)
        self.frames_written = due

    def _open(self):
        if self._writer is None:

            self.path.parent.mkdir(parents=True, exist_ok=True)
            gen = imageio_ffmpeg.write_frames(
                str(self.path), self.size, fps=self.rate, codec="libx264",
                pix_fmt_in="yuv420p" if self.yuv_in_process else "rgb24",
                pix_fmt_out="yuv420p", quality=None, macro_block_size=2, ffmpeg_log_level="error",
                output_params=["-crf", str(self.crf), "-preset", self.preset, *self.x264_params, "-movflags", "+faststart"])
            gen.send(None)
            self._writer = _PipeFeeder(gen, self.yuv_in_process)
        return self._writer

    # --- drawing --------------------------------------------------------------------------------
    def compose(self, pose) -> np.ndarray:
        """The (H, W, 3) RGB frame for a pose (chase or map | onboard, HUD)."""
        cv2 = _cv2()
        w, h = self.size
        out = np.empty((h, w, 3), dtype=np.uint8)      # every pixel is written below
        left = None
        if self.chase is not None:
            try:
                left = self.chase(pose)
            except Exception:   # noqa: BLE001 - a failing chase view falls back to the map
                self.chase_failures += 1
                left = None
        if left is None:
            left = self._map_view(pose)
        left = np.asarray(left, dtype=np.uint8)
        if left.shape[:2] != (h, self.left_w):
            left = cv2.resize(left, (self.left_w, h), interpolation=cv2.INTER_AREA)
        out[:, :self.left_w] = left[..., :3]
        self._onboard_into(out, pose)
        cv2.line(out, (self.left_w, 0), (self.left_w, h - 1), (255, 255, 255), 1)
        self._hud(out, pose)
        return out

    def _u(self, v: float) -> int:
        """``v`` px of the 360 px high layout at this frame's size (px)."""
        return int(round(v * self.ui))

    def _onboard_into(self, out: np.ndarray, pose) -> None:
        """The right panel into the frame ``out``: the onboard panel of the frame shown (drawn once
        per onboard frame, :meth:`_onboard_panel`), then this pose's caption line on top."""
        x0, h = self.left_w, self.size[1]
        if self._onboard is None:
            out[:, x0:] = 24
            self._text(out, "onboard camera: no frame yet", (x0 + self._u(8), h // 2), 0.45, (200, 200, 200))
            return
        rgb, dets, t = self._onboard
        if self._panel is None or self._panel[1] is not self._onboard:
            self._panel = (self._onboard_panel(rgb, dets), self._onboard)
            self.panels_drawn += 1
        out[:, x0:] = self._panel[0]
        age = float(pose.t) - t
        self._text(out, f"onboard  pitch {math.degrees(float(pose.gimbal_pitch)):+.0f} deg  "
                        f"{len(dets)} det  frame -{age:.1f} s", (x0 + self._u(6), h - self._u(8)), 0.38, (230, 230, 230))

    def _onboard_panel(self, rgb, dets) -> np.ndarray:
        """The onboard panel of one frame: the image letterboxed, its boxes, the title (all but
        the caption line, which changes with every pose)."""
        cv2 = _cv2()
        w, h = self.right_w, self.size[1]
        panel = np.full((h, w, 3), 24, dtype=np.uint8)
        fh, fw = rgb.shape[:2]
        top, bottom = self._u(24), self._u(16)       # the HUD bar above, the caption line below
        s = min(w / fw, (h - top - bottom) / fh)
        nw, nh = max(1, int(fw * s)), max(1, int(fh * s))
        x0, y0 = (w - nw) // 2, top + (h - top - bottom - nh) // 2
        # INTER_AREA averages when shrinking; enlarging (a 416 px frame in a 640 px panel) it
        # would repeat pixels, so bilinear there
        panel[y0:y0 + nh, x0:x0 + nw] = cv2.resize(np.ascontiguousarray(rgb[..., :3]), (nw, nh),
                                                   interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        for d in dets:
            x1, y1, x2, y2 = (float(getattr(d, a)) for a in ("x1", "y1", "x2", "y2"))
            name = str(getattr(d, "name", "") or getattr(d, "cls", ""))
            col = (255, 60, 40) if name in RESIDENTIAL else (60, 140, 255)
            p1 = (int(x0 + x1 * s), int(y0 + y1 * s))
            p2 = (int(x0 + x2 * s), int(y0 + y2 * s))
            cv2.rectangle(panel, p1, p2, col, self.stroke, cv2.LINE_AA)
            label = f"{name} {float(getattr(d, 'score', 1.0)):.2f}"
            self._text(panel, label, (p1[0], max(self._u(10), p1[1] - self._u(3))), 0.33, col)
        self._text(panel, "onboard gimbal camera", (self._u(6), self._u(36)), 0.38, (255, 255, 255))
        return panel

    def _map_view(self, pose) -> np.ndarray:
        """Top-down map (left panel without a chase view)."""
        cv2 = _cv2()

        w, h = self.left_w, self.size[1]
        u = self._u
        ev = self.started
        if ev is None:
            return np.full((h, w, 3), 40, dtype=np.uint8)
        frame = s3.GridFrame.of(ev)
        lo, hi = frame.extent()
        sc = min((w - u(16)) / max(hi[0] - lo[0], 1e-6), (h - u(56)) / max(hi[1] - lo[1], 1e-6))
        ox, oy = (w - sc * (hi[0] - lo[0])) / 2, u(40) + (h - u(56) - sc * (hi[1] - lo[1])) / 2

        def px(xy) -> np.ndarray:
            xy = np.asarray(xy, dtype=float).reshape(-1, 2)
            return np.stack([ox + (xy[:, 0] - lo[0]) * sc, h - (oy + (xy[:, 1] - lo[1]) * sc)], axis=1)

        if self._map is None:
            base = np.full((h, w, 3), 235, dtype=np.uint8)
            for b in sorted(ev.buildings, key=lambda b: b.height_m):
                rgb = (s3.building_rgb(b.cls, b.height_m) * 255).astype(int).tolist()
                pts = np.round(px(b.footprint) * 4).astype(np.int32)
                cv2.fillPoly(base, [pts], rgb, cv2.LINE_AA, shift=2)
            self._map = base
        img = self._map.copy()
        ref = self._tracker.reference if self._tracker else []
        if len(ref) > 1:
            pts = np.round(px([frame.centre(c)[:2] for c in ref]) * 4).astype(np.int32)
            cv2.polylines(img, [pts], False, s3.PATH_COLOURS["reference"], self.stroke, cv2.LINE_AA, shift=2)
        if self._tracker is not None:
            for a, b, lab in self._tracker.edges():
                if lab == "reference":
                    continue
                p = np.round(px([frame.centre(a)[:2], frame.centre(b)[:2]]) * 4).astype(np.int32)
                cv2.line(img, tuple(p[0]), tuple(p[1]), s3.PATH_COLOURS.get(lab, (150, 0, 200)), 2 * self.stroke,
                         cv2.LINE_AA, shift=2)
        q = px(np.asarray(pose.position, dtype=float)[:2])[0]
        v = np.asarray(pose.velocity, dtype=float)
        yaw = math.atan2(v[1], v[0]) if math.hypot(v[0], v[1]) > 0.3 else 0.0
        tip = q + u(9) * np.array([math.cos(yaw), -math.sin(yaw)])
        cv2.circle(img, (int(q[0]), int(q[1])), u(5), (255, 200, 0), -1, cv2.LINE_AA)
        cv2.circle(img, (int(q[0]), int(q[1])), u(5), (0, 0, 0), self.stroke, cv2.LINE_AA)
        cv2.line(img, (int(q[0]), int(q[1])), (int(tip[0]), int(tip[1])), (0, 0, 0), 2 * self.stroke, cv2.LINE_AA)
        self._text(img, "map (no chase view)", (u(6), u(36)), 0.38, (255, 255, 255))
        return img

    def _text(self, img, s: str, org, scale: float, colour, box: bool = True) -> None:
        """Text at ``org`` (baseline left, px), on a dark box so it reads over any picture;
        ``scale``: the font scale of the 360 px high layout (times ``ui`` here)."""
        cv2 = _cv2()
        x, y = int(org[0]), int(org[1])
        scale *= self.ui
        if box:
            (tw, th), base = cv2.getTextSize(s, FONT, scale, self.stroke)
            pad = self._u(2)
            x0, y0 = max(0, x - pad), max(0, y - th - self._u(3))
            x1, y1 = min(img.shape[1], x + tw + pad), min(img.shape[0], y + base + self._u(1))
            img[y0:y1, x0:x1] = (img[y0:y1, x0:x1].astype(np.uint16) // 4).astype(np.uint8)
        cv2.putText(img, s, (x, y), FONT, scale, tuple(int(c) for c in colour), self.stroke, cv2.LINE_AA)

    def _hud(self, img, pose) -> None:

        w, h = self.size
        u = self._u
        img[:u(22)] = 20
        phase = str(pose.phase)
        pcol = s3.PATH_COLOURS.get(s3.PHASE_LABEL.get(phase, phase), (200, 200, 200))
        pcol = {(0, 0, 0): (230, 230, 230), (0, 0, 255): (110, 150, 255)}.get(tuple(pcol), pcol)
        self._text(img, f"t {float(pose.t):6.1f} s   risk {float(pose.risk):.3f}   camera {pose.camera_mode}",
                   (u(6), u(15)), 0.45, (255, 255, 255), box=False)
        self._text(img, f"phase {phase}", (w - u(140), u(15)), 0.45, pcol, box=False)
        if self.dori is not None:
            cv2 = _cv2()
            txt = f"DORI {self.dori}"
            (tw, _), _ = cv2.getTextSize(txt, FONT, 0.45 * self.ui, self.stroke)
            col = DORI_COLOURS.get(self.dori, (255, 80, 60))
            self._text(img, txt, (w - tw - u(8), u(38)), 0.45, col)
        if self.noise_at is not None:
            cv2 = _cv2()
            level, _ = self.noise_at(np.asarray(pose.position, dtype=float))
            if math.isfinite(level):
                loud = self.noise_limit_dba is not None and level > self.noise_limit_dba
                lim = "" if self.noise_limit_dba is None else f" (rated limit {self.noise_limit_dba:g})"
                txt = f"nearest yard {level:.0f} dBA{lim}"
                (tw, _), _ = cv2.getTextSize(txt, FONT, 0.45 * self.ui, self.stroke)
                self._text(img, txt, (w - tw - u(8), u(58)), 0.45, (255, 80, 60) if loud else (200, 230, 255))
        ev = self.started
        if ev is not None:
            label = f"{ev.planner} | {ev.world}" + (f" | {self.status}" if self.status else "")
            self._text(img, label, (u(6), h - u(8)), 0.38, (255, 255, 255))

    # --- lifetime -------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the file (an MP4 is only playable once closed). A run with no pose writes none."""
        if self.closed:
            return
        self.closed = True
        if self._writer is not None:
            w, self._writer = self._writer, None
            w.close()

    def __enter__(self) -> "VideoRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def timelapse(src, dst, factor: float = 4.0, crf: int = 27, preset: str = "veryfast") -> Path:
    """Re-encode the MP4 ``src`` into ``dst`` played ``factor`` times faster at the same frame
    rate (ffmpeg drops the frames in between), H.264 again (CRF ``crf``, x264 preset ``preset``:
    a slower preset spends encoding time for a smaller file at the same quality): how the demo
    clips in videos/ are made short from full ``--record`` flights."""


    if not factor >= 1.0:
        raise ValueError(f"factor must be >= 1, got {factor!r}")
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-i", str(src), "-an",
           "-vf", f"setpts=PTS/{float(factor):g}", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", str(int(crf)),
           "-preset", str(preset), "-movflags", "+faststart", str(dst)]
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"ffmpeg failed on {src}: {r.stderr.strip()[-300:]}")
    return dst
