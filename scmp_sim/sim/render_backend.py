"""PyBullet's render back ends and the client plumbing that the scene and the camera share.

* :func:`resolve_renderer`: which back end renders, 'tiny' (TinyRenderer, PyBullet's CPU
  rasteriser, always there) or 'egl' (the ``eglRenderer`` plugin: OpenGL through EGL, on a GPU or
  Mesa's llvmpipe), for a requested 'tiny', 'egl' or 'auto' (default; also the environment
  variable ``SCMP_RENDERER``). 'auto' picks EGL only where :func:`egl_status` says it loads and
  renders and its GL is a GPU's (:func:`egl_is_hardware`).
* :func:`egl_status`: the EGL probe, once per process in a child process (the plugin calls
  exit() when EGL cannot start, so the probe must not run in this one); :func:`load_egl_plugin`
  loads the plugin into a client (before any visual body is made in it: it sees only bodies made
  after it).
* :func:`quiet_native_output`: what native code prints to fds 1 and 2 (the EGL plugin's GL
  banner, PyBullet's mesh-merge lines) sent to /dev/null; :func:`disconnect`: a PyBullet client
  (render or physics) disconnected, one already gone ignored.
* :class:`RendererError`: a renderer that was asked for cannot be used, or is no renderer's name
  (:class:`UnknownRenderer`); one line, a :class:`scmp_sim.vehicle.VehicleError`, so the command
  line prints it as one.

Why a module of its own: :mod:`scmp_sim.sim.scene` makes render clients (EGL plugin, renderer
choice) and :mod:`scmp_sim.sim.camera` renders a scene's clients; both import this, so the camera
may import the scene without an import loop.

Imports: pybullet, the standard library and :mod:`scmp_sim.vehicle` (VehicleError).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import pkgutil
import subprocess
import sys

import pybullet as p

from ..vehicle import VehicleError

RENDERERS = ("tiny", "egl")


class RendererError(VehicleError):
    """A renderer that was asked for cannot be used, or an unknown renderer name (one line)."""


class UnknownRenderer(RendererError, ValueError):
    """A renderer name that is none of tiny, egl, auto (a ValueError too, as a bad value)."""


def egl_plugin_path() -> str | None:
    """File of PyBullet's eglRenderer plugin, or None if this PyBullet has none."""
    try:
        loader = pkgutil.get_loader("eglRenderer")
    except (ImportError, ValueError):
        return None
    return loader.get_filename() if loader is not None else None


def _flush_all() -> None:
    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except (AttributeError, ValueError, OSError):
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def quiet_native_output(enabled: bool = True):
    """Send what native code prints to fds 1 and 2 (the EGL plugin's GL banner) to /dev/null."""
    if not enabled:
        yield
        return
    _flush_all()
    saved = []
    try:
        null = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(null, fd)
            except OSError:
                pass
        yield
    finally:
        _flush_all()             # C stdio buffers what the plugin printed: flush it to /dev/null
        for fd, old in saved:
            os.dup2(old, fd)
            os.close(old)
        os.close(null)


def load_egl_plugin(client: int, quiet: bool = True) -> int:
    """Load the EGL renderer plugin into ``client`` (before creating its visual bodies);
    returns the plugin id, or raises RendererError. quiet: hide the plugin's GL banner."""
    path = egl_plugin_path()
    if path is None:
        raise RendererError("PyBullet's eglRenderer plugin is not installed")
    with quiet_native_output(quiet):
        pid = p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=client)
    if pid < 0:
        raise RendererError(f"cannot load the EGL renderer plugin {path}")
    return int(pid)


_PROBE = r"""
import sys, pybullet as p
c = p.connect(p.DIRECT)
pid = p.loadPlugin(sys.argv[1], "_eglRendererPlugin", physicsClientId=c)
if pid < 0:
    print("SCMP_EGL fail: loadPlugin returned", pid, flush=True); sys.exit(3)
v = p.createVisualShape(p.GEOM_BOX, halfExtents=[1, 1, 1], rgbaColor=[1, 0, 0, 1], physicsClientId=c)
b = p.createMultiBody(0, -1, v, [0, 0, 0], physicsClientId=c)
vm = p.computeViewMatrix([0, 0, 10], [0, 0, 0], [0, 1, 0])
pm = p.computeProjectionMatrixFOV(60, 1, 0.1, 100)
w, h, rgb, d, seg = p.getCameraImage(32, 32, vm, pm, renderer=p.ER_BULLET_HARDWARE_OPENGL, physicsClientId=c)
import numpy as np
seg = np.asarray(seg).reshape(h, w)
ok = seg[16, 16] == b and seg[0, 0] == -1
print("SCMP_EGL ok" if ok else "SCMP_EGL fail: wrong image", flush=True)
sys.exit(0 if ok else 4)
"""

_egl_probe: tuple[bool, str] | None = None


def egl_status(timeout_s: float = 60.0) -> tuple[bool, str]:
    """(whether EGL loads and renders, one line: the GL renderer or why not), probed once per
    process in a child process."""
    global _egl_probe
    if _egl_probe is not None:
        return _egl_probe
    path = egl_plugin_path()
    if path is None:
        _egl_probe = (False, "no eglRenderer plugin in this PyBullet")
        return _egl_probe
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE, path], capture_output=True, text=True, timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        _egl_probe = (False, f"EGL probe failed: {e}")
        return _egl_probe
    out = r.stdout + r.stderr
    gl = next((ln.split("=", 1)[1].strip() for ln in out.splitlines() if ln.startswith("GL_RENDERER=")), "")
    if r.returncode == 0 and "SCMP_EGL ok" in out:
        _egl_probe = (True, gl or "EGL")
    else:
        why = next((ln for ln in out.splitlines() if ln.startswith("SCMP_EGL")), f"exit status {r.returncode}")
        _egl_probe = (False, f"{why}{' (' + gl + ')' if gl else ''}")
    return _egl_probe


#: GL renderers that rasterise on the CPU: EGL through them is slower than TinyRenderer
#: (measured: 416x416 over portland-gateway-100, llvmpipe on 2 cores ~60 ms, TinyRenderer
#: ~35 ms), so 'auto' keeps TinyRenderer there.
SOFTWARE_GL = ("llvmpipe", "softpipe", "swrast", "swiftshader", "software rasterizer")


def egl_is_hardware() -> bool:
    """Whether EGL works and renders on a GPU (not a software rasteriser such as llvmpipe)."""
    ok, gl = egl_status()
    return ok and not any(s in gl.lower() for s in SOFTWARE_GL)


def resolve_renderer(kind: str | None = None) -> str:
    """'tiny' or 'egl' for a requested kind: 'tiny', 'egl', 'auto' or None (= $SCMP_RENDERER,
    default 'auto'). 'auto': EGL if :func:`egl_status` says it loads and renders and its GL is a
    GPU's (:func:`egl_is_hardware`); else TinyRenderer, which is faster than EGL on a software
    GL (llvmpipe). Force 'egl' to use EGL on llvmpipe anyway."""
    k = (kind or os.environ.get("SCMP_RENDERER") or "auto").strip().lower()
    if k in RENDERERS:
        return k
    if k != "auto":
        where = "--renderer" if kind else "$SCMP_RENDERER"
        raise UnknownRenderer(f"{where} must be tiny, egl or auto, got {kind or os.environ.get('SCMP_RENDERER')!r}")
    return "egl" if egl_is_hardware() else "tiny"


def disconnect(client: int | None, quiet: bool = False) -> None:
    """Disconnect PyBullet client ``client`` (None: nothing to do); a client that is already gone
    (``p.error``) is ignored, so a close may run twice. quiet: hide what native code prints
    meanwhile (disconnecting a client unloads its EGL plugin, which says so on stdout)."""
    if client is None:
        return
    try:
        with quiet_native_output(quiet):
            p.disconnect(client)
    except p.error:
        pass
