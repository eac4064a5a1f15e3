"""Headless Chromium screenshots of the views (for tests and preview images), offline.

:func:`screenshot` runs ``chromium --headless --screenshot`` on a URL (a live meshcat view or a
``file://`` static HTML) with a fresh profile, no GPU (SwiftShader's software WebGL), no
background networking, and every network request sent to a local recording proxy
(:class:`RecordingProxy`) that answers nothing: ``Shot.requests`` lists what the page tried to
fetch from the network, so a test can check that a static HTML fetches nothing. Requests to
127.0.0.1 / localhost bypass the proxy (Chromium's rule), so a live view still loads.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome")


def find_chromium() -> str | None:
    """Path of a Chromium / Chrome executable ($SCMP_CHROMIUM first), or None."""
    env = os.environ.get("SCMP_CHROMIUM")
    for c in ((env,) if env else ()) + CHROMIUM_CANDIDATES:
        p = shutil.which(c) if not os.path.isabs(c) else (c if os.access(c, os.X_OK) else None)
        if p:
            return p
    return None


class RecordingProxy:
    """A TCP listener on 127.0.0.1 that records the first line of every request sent to it
    (``CONNECT host:443 HTTP/1.1`` or ``GET http://...``) and closes the connection."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = int(self.sock.getsockname()[1])
        self.requests: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except (socket.timeout, OSError):
                continue
            with conn:
                conn.settimeout(1.0)
                try:
                    data = conn.recv(4096)
                except OSError:
                    data = b""
                self.requests.append(data.split(b"\r\n", 1)[0].decode("latin-1", "replace"))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()


@dataclass
class Shot:
    """A screenshot: ``image`` (H, W, 3) uint8 RGB, ``requests`` the page sent to the network,
    the browser's exit status and the tail of its stderr."""

    image: np.ndarray | None
    requests: list[str] = field(default_factory=list)
    returncode: int = 0
    stderr: str = ""


def screenshot(url: str, out: str | Path | None = None, size: tuple[int, int] = (1280, 800),
               timeout_ms: int | None = None, virtual_time_ms: int | None = None,
               wall_timeout_s: float = 180.0, chromium: str | None = None) -> Shot:
    """Screenshot ``url``. For a live page give ``timeout_ms`` (wall time before the shot);
    for a static page ``virtual_time_ms`` (Chromium's virtual time budget). out: PNG path
    (default a temporary file, removed)."""

    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium found (install Debian's chromium or set SCMP_CHROMIUM)")
    tmp = Path(tempfile.mkdtemp(prefix="scmp-chromium-"))
    png = Path(out) if out is not None else tmp / "shot.png"
    proxy = RecordingProxy()
    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-default-apps", "--no-first-run", "--no-default-browser-check",
            "--hide-scrollbars", "--mute-audio", "--disable-domain-reliability", "--no-pings",
            "--disable-client-side-phishing-detection", "--disable-features=Translate,OptimizationHints,"
            "MediaRouter,AutofillServerCommunication,CertificateTransparencyComponentUpdater",
            f"--proxy-server=http://127.0.0.1:{proxy.port}",
            f"--user-data-dir={tmp / 'profile'}", f"--screenshot={png}",
            f"--window-size={int(size[0])},{int(size[1])}"]
    if timeout_ms is not None:
        args.append(f"--timeout={int(timeout_ms)}")
    if virtual_time_ms is not None:
        args.append(f"--virtual-time-budget={int(virtual_time_ms)}")
    args.append(url)
    try:
        r = subprocess.run(args, capture_output=True, text=True, timeout=wall_timeout_s, check=False)
        img = cv2.imread(str(png), cv2.IMREAD_COLOR) if png.is_file() else None
        if img is not None:
            img = np.ascontiguousarray(img[..., ::-1])
        return Shot(img, list(proxy.requests), r.returncode, r.stderr[-2000:])
    finally:
        proxy.close()
        shutil.rmtree(tmp, ignore_errors=True)


#: Hosts Chromium itself talks to (updates, time, accounts, safe browsing) despite the flags:
#: not the page's requests. Web fonts (fonts.googleapis.com / fonts.gstatic.com) are not here.
BROWSER_HOSTS = ("clients2.google.com", "clients1.google.com", "update.googleapis.com", "accounts.google.com",
                 "safebrowsing.googleapis.com", "optimizationguide-pa.googleapis.com", "redirector.gvt1.com",
                 "edgedl.me.gvt1.com", "content-autofill.googleapis.com", "www.googleapis.com",
                 "android.clients.google.com")


def request_host(line: str) -> str:
    """Host of a proxy request line ('CONNECT h:443 ...' or 'GET http://h/... ...')."""
    parts = line.split()
    if len(parts) < 2:
        return ""
    target = parts[1]
    if "://" in target:
        target = target.split("://", 1)[1]
    return target.split("/", 1)[0].rsplit(":", 1)[0].lower()


def page_requests(shot: "Shot") -> list[str]:
    """The shot's network requests other than Chromium's own (:data:`BROWSER_HOSTS`)."""
    return [r for r in shot.requests if request_host(r) not in BROWSER_HOSTS]


def colour_fraction(image: np.ndarray, rgb, tol: int = 40) -> float:
    """Share of pixels within ``tol`` (per channel) of ``rgb``."""
    d = np.abs(image.astype(np.int16) - np.asarray(rgb, dtype=np.int16)[None, None, :]).max(axis=2)
    return float(np.mean(d <= tol))


def screenshot_live(url: str, wait_s: float = 6.0, size: tuple[int, int] = (1280, 800), wall_timeout_s: float = 120.0,
                    chromium: str | None = None) -> Shot:
    """Screenshot a live page ``wait_s`` wall-clock seconds after navigating to it.

    Why not :func:`screenshot`: ``--screenshot`` fires at the page's load event (``--timeout``
    only caps the wait and ``--virtual-time-budget`` does not wait for websocket traffic), but a
    live meshcat page receives its scene over a websocket after loading. So this drives
    Chromium over the DevTools protocol on a pipe (``--remote-debugging-pipe``: fds 3 / 4,
    NUL-terminated JSON): attach to the page, navigate, wait, ``Page.captureScreenshot``."""


    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium found (install Debian's chromium or set SCMP_CHROMIUM)")
    tmp = Path(tempfile.mkdtemp(prefix="scmp-chromium-"))
    to_r, to_w = os.pipe()         # we write commands, chromium reads fd 3
    from_r, from_w = os.pipe()     # chromium writes fd 4, we read

    def child_fds():
        a, b = os.dup(to_r), os.dup(from_w)
        os.dup2(a, 3)
        os.dup2(b, 4)

    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-default-apps", "--no-first-run", "--no-default-browser-check", "--hide-scrollbars",
            "--mute-audio", "--remote-debugging-pipe", f"--user-data-dir={tmp / 'profile'}",
            f"--window-size={int(size[0])},{int(size[1])}", "about:blank"]
    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            close_fds=False, preexec_fn=child_fds)
    os.close(to_r)
    os.close(from_w)
    buf = b""
    deadline = time.monotonic() + wall_timeout_s
    ids = iter(range(1, 1 << 30))

    def send(method: str, params: dict | None = None, session: str | None = None) -> int:
        i = next(ids)
        msg = {"id": i, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(to_w, json.dumps(msg).encode() + b"\0")
        return i

    def reply(i: int) -> dict:
        nonlocal buf

        while True:
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                m = json.loads(raw)
                if m.get("id") == i:
                    if "error" in m:
                        raise RuntimeError(f"chromium: {m['error']}")
                    return m.get("result", {})
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("chromium did not answer in time")
            ready, _, _ = select.select([from_r], [], [], min(left, 1.0))
            if ready:
                chunk = os.read(from_r, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed its DevTools pipe")
                buf += chunk

    img = None
    err = ""
    try:
        targets = reply(send("Target.getTargets"))["targetInfos"]
        page = next(t["targetId"] for t in targets if t.get("type") == "page")
        sid = reply(send("Target.attachToTarget", {"targetId": page, "flatten": True}))["sessionId"]
        reply(send("Page.enable", session=sid))
        reply(send("Page.navigate", {"url": url}, session=sid))
        time.sleep(float(wait_s))
        data = reply(send("Page.captureScreenshot", {"format": "png"}, session=sid))["data"]
        arr = np.frombuffer(base64.b64decode(data), dtype=np.uint8)
        bgr = cv2.imdecode(arr, cv2.IMREAD_COLOR)
        img = None if bgr is None else np.ascontiguousarray(bgr[..., ::-1])
        try:
            send("Browser.close")
        except OSError:
            pass
    finally:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        err = proc.stderr.read().decode("utf-8", "replace")[-2000:] if proc.stderr else ""
        if proc.stderr:
            proc.stderr.close()
        os.close(to_w)
        os.close(from_r)
        shutil.rmtree(tmp, ignore_errors=True)
    return Shot(img, [], proc.returncode or 0, err)
