"""Headless Chromium screenshots of the views (for tests and preview images), offline.

:func:`screenshot` runs ``chromium --headless --screenshot`` on a URL (a live meshcat view or a
``file://`` static HTML) with a fresh profile, no GPU (SwiftShader's software WebGL), no
background networking, and every network request sent to a local recording proxy
(:class:`RecordingProxy`) that answers nothing: ``Shot.requests`` lists what the page tried to
fetch from the network, so a test can check that a static HTML fetches nothing. Requests to
127.0.0.1 / localhost bypass the proxy (Chromium's rule), so a live view still loads.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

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
    import cv2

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
