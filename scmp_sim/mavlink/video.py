"""Camera video over a link: an MJPEG-over-HTTP server (the SITL endpoint's camera) and a
video source reader (the field side: ``cv2.VideoCapture`` on a URL or a device).

:class:`MjpegServer` serves ``/video.mjpg`` (``multipart/x-mixed-replace``, one JPEG per part:
what IP cameras serve and what ``cv2.VideoCapture`` / FFmpeg / browsers read) and
``/frame.jpg`` (the latest frame). It binds 127.0.0.1 unless told otherwise. Each part carries
``X-Timestamp`` (the vehicle's time of the frame, s), which plain video readers ignore.

:class:`VideoSource` opens a URL (``http://...``, ``rtsp://...``, ``udp://...``) or a device
(``0``, ``/dev/video0``) in a background thread and reads it continuously, so that the newest
frame is always at hand (a reader that stops reading lets FFmpeg's buffer go stale) and each
frame is stamped with the local monotonic time it arrived. :meth:`VideoSource.next_frame` waits
for a frame that arrived after a given time: a capture then shows the scene *after* the call,
as the simulator's capture does.
"""

from __future__ import annotations

import os
import re
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from ..vehicle import VehicleError

BOUNDARY = "scmpframe"


class VideoError(VehicleError):
    """A video source or server that cannot be used (one line)."""


class _Handler(BaseHTTPRequestHandler):
    server: "_Server"

    def log_message(self, *args) -> None:  # no request logging to stderr
        pass

    def do_GET(self) -> None:  # noqa: N802 (http.server API)
        owner = self.server.owner
        path = self.path.split("?")[0]
        if path == "/frame.jpg":
            jpeg, t, _ = owner.latest()
            if jpeg is None:
                self.send_error(503, "no frame yet")
                return
            self.send_response(200)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(jpeg)))
            self.send_header("X-Timestamp", f"{t:.4f}")
            self.end_headers()
            self.wfile.write(jpeg)
            return
        if path not in ("/", "/video.mjpg", "/video"):
            self.send_error(404, "try /video.mjpg or /frame.jpg")
            return
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-cache")
        self.end_headers()
        owner._client(+1)
        try:
            seq = -1
            while not owner.closed:
                jpeg, t, seq = owner.wait_newer(seq, 1.0)
                if jpeg is None:
                    continue
                head = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                        f"X-Timestamp: {t:.4f}\r\n\r\n").encode()
                self.wfile.write(head + jpeg + b"\r\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, socket.timeout, OSError):
            pass
        finally:
            owner._client(-1)


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    owner: "MjpegServer"


class MjpegServer:
    """MJPEG over HTTP on ``host:port`` (port 0: a free one; see :attr:`url`)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, quality: int = 85) -> None:
        try:
            self._srv = _Server((host, int(port)), _Handler)
        except OSError as e:
            raise VideoError(f"video server on {host}:{port}: {e.strerror or e}") from None
        self._srv.owner = self
        self.quality = int(quality)
        self.closed = False
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._t = 0.0
        self._seq = 0
        self.clients = 0
        self.frames_published = 0
        self._thread = threading.Thread(target=self._srv.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="mjpeg-server", daemon=True)
        self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        return self._srv.server_address[:2]

    @property
    def url(self) -> str:
        h, p = self.address
        return f"http://{h}:{p}/video.mjpg"

    def _client(self, d: int) -> None:
        with self._cond:
            self.clients += d

    def publish_rgb(self, rgb: np.ndarray, t: float) -> None:
        """Encode an (H, W, 3) uint8 RGB frame as JPEG and hand it to every client."""
        import cv2  # cv2: heavy, only for video

        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if ok:
            self.publish_jpeg(buf.tobytes(), t)

    def publish_jpeg(self, jpeg: bytes, t: float) -> None:
        with self._cond:
            self._jpeg, self._t = jpeg, float(t)
            self._seq += 1
            self.frames_published += 1
            self._cond.notify_all()

    def latest(self) -> tuple[bytes | None, float, int]:
        with self._cond:
            return self._jpeg, self._t, self._seq

    def wait_newer(self, seq: int, timeout: float) -> tuple[bytes | None, float, int]:
        with self._cond:
            if self._seq == seq:
                self._cond.wait(timeout)
            if self._seq == seq:
                return None, 0.0, seq
            return self._jpeg, self._t, self._seq

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        with self._cond:
            self._cond.notify_all()
        self._srv.shutdown()
        self._srv.server_close()


@dataclass(frozen=True, eq=False)
class VideoFrame:
    """A received frame: rgb (H, W, 3) uint8 and its local monotonic arrival time (s)."""

    t_local: float
    rgb: np.ndarray
    index: int


class VideoSource:
    """Continuous reader of a video URL or device (see the module docstring).

    open_timeout_s: how long :meth:`next_frame` waits for the stream to open before it raises.
    """

    def __init__(self, source: str, open_timeout_s: float = 10.0) -> None:
        if not isinstance(source, str) or not source.strip():
            raise VideoError("empty video source: give a URL (http://, rtsp://, udp://) or a device (0, /dev/video0)")
        s = source.strip()
        if not (re.fullmatch(r"[0-9]+", s) or s.startswith("/dev/video")
                or re.match(r"(?i)(http|https|rtsp|rtsps|rtp|udp|tcp|srt)://", s)):
            raise VideoError(f"video source {source!r}: expected a URL (http://, rtsp://, udp://, ...) or a device "
                             "(0, /dev/video0)")
        self.source = s
        self.open_timeout_s = float(open_timeout_s)
        self._frames: deque[VideoFrame] = deque(maxlen=8)
        self._cond = threading.Condition()
        self._error: str | None = None
        self._opened = False
        self._closed = False
        self._started = time.monotonic()
        self.frames_read = 0
        self._thread = threading.Thread(target=self._run, name="video-source", daemon=True)
        self._thread.start()

    def _open(self):
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")   # FFmpeg quiet: errors come back as one line
        os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
        import cv2  # cv2: heavy, only for video (after the log levels above, which it reads on import)

        timeout_ms = int(self.open_timeout_s * 1000)
        if re.fullmatch(r"[0-9]+", self.source):
            return cv2.VideoCapture(int(self.source))
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms]
        if self.source.startswith("/dev/video"):
            return cv2.VideoCapture(self.source, cv2.CAP_V4L2)
        return cv2.VideoCapture(self.source, cv2.CAP_FFMPEG, params)

    def _run(self) -> None:
        try:
            cap = self._open()
        except Exception as e:  # cv2.error and friends: report, never raise in the thread
            self._fail(f"video source {self.source}: cannot open ({str(e).splitlines()[0] if str(e) else e})")
            return
        if not cap.isOpened():
            self._fail(f"video source {self.source}: cannot open (unreachable, or not a video stream)")
            return
        with self._cond:
            self._opened = True
        k = 0
        misses = 0
        while not self._closed:
            ok, img = cap.read()
            now = time.monotonic()
            if not ok or img is None:
                misses += 1
                if misses >= 3:
                    self._fail(f"video source {self.source}: the stream ended or stalled")
                    break
                time.sleep(0.05)
                continue
            misses = 0
            rgb = img[..., ::-1].copy() if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)
            with self._cond:
                self._frames.append(VideoFrame(now, rgb, k))
                self.frames_read += 1
                self._cond.notify_all()
            k += 1
        cap.release()

    def _fail(self, msg: str) -> None:
        with self._cond:
            self._error = msg
            self._cond.notify_all()

    def next_frame(self, after_local: float, timeout_s: float = 5.0) -> VideoFrame:
        """The first frame that arrived after local monotonic time ``after_local``; raises
        :class:`VideoError` when none comes within ``timeout_s`` (plus the open timeout while the
        stream is still opening) or the stream failed."""
        deadline = time.monotonic() + float(timeout_s)
        with self._cond:
            while True:
                for f in self._frames:
                    if f.t_local > after_local:
                        return f
                if self._error:
                    raise VideoError(self._error)
                now = time.monotonic()
                limit = deadline if self._opened else max(deadline, self._started + self.open_timeout_s + 1.0)
                if now >= limit:
                    what = "no frame" if self._opened else "the stream did not open"
                    raise VideoError(f"video source {self.source}: {what} within {timeout_s:g} s")
                self._cond.wait(min(0.1, limit - now))

    def close(self, join_timeout_s: float = 5.0) -> None:
        """Stop reading and wait for the reader thread to release the capture: a thread still
        inside OpenCV's FFmpeg read when the interpreter exits aborts the process ("FATAL:
        exception not rethrown")."""
        self._closed = True
        th = self._thread
        if th.is_alive() and th is not threading.current_thread():
            th.join(join_timeout_s)
