"""The files a render client loads: OBJ meshes with flat normals, PNG colour atlases.

Why files: PyBullet's EGL renderer plugin cannot build visual shapes from in-memory vertices
(``createVisualShape(vertices=...)``), only from files, and loading files is also ~3x faster with
TinyRenderer; a texture is bound from an image file (``loadTexture``). Both looks write through
here: the plain look one OBJ per building without texture coordinates
(:mod:`scmp_sim.sim.scene`), the city look one per building and tree tile with coordinates into
its atlases (:mod:`scmp_sim.sim.look.city_look`).

* :func:`flat_normals`: one unit normal per triangle (flat shading: every face one colour under a
  directional light, as roofs, walls and the data generator's clutter want).
* :func:`obj_text`: OBJ text of a triangle mesh, ENU metres, one normal per face, with or
  without texture coordinates.
* :func:`write_png`: an RGB image as PNG, written atomically (temp file + rename), so a process
  that reads the atlas never sees half a file.

Imports: numpy, cv2 (opencv-python-headless).
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import cv2
import numpy as np


def flat_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Unit normal (m, 3) of each triangle of vertices ``v`` (n, 3) and faces ``f`` (m, 3)
    (counter-clockwise seen from outside); a degenerate triangle (normal under 1e-12) gets +z."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    ln = np.linalg.norm(n, axis=1)
    bad = ln < 1e-12
    n[bad] = (0.0, 0.0, 1.0)
    ln[bad] = 1.0
    return n / ln[:, None]


def obj_text(v: np.ndarray, f: np.ndarray, uv: np.ndarray | None = None, face_uv: np.ndarray | None = None) -> str:
    """OBJ text: vertices ``v`` (n, 3, metres; 4 decimals = 0.1 mm), one flat normal per face,
    faces ``f`` (m, 3, 0-based). With ``uv`` (k, 2: texture coordinates, 0..1) and ``face_uv``
    (m,: index into ``uv`` per face) every corner of a face takes its face's coordinate
    (``v/vt/vn``); without, faces are ``v//vn``."""
    n = flat_normals(v, f)
    textured = uv is not None
    out = ["# scmp-sim city-look visual (flat normals, atlas texture coordinates)" if textured else
           "# scmp-sim building visual (flat normals)"]
    out += [f"v {a:.4f} {b:.4f} {c:.4f}" for a, b, c in v.tolist()]
    if textured:
        out += [f"vt {a:.6f} {b:.6f}" for a, b in uv.tolist()]
    out += [f"vn {a:.5f} {b:.5f} {c:.5f}" for a, b, c in n.tolist()]
    ff = (f + 1).tolist()
    if textured:
        tt = (np.asarray(face_uv) + 1).tolist()
        out += [f"f {a}/{t}/{k} {b}/{t}/{k} {c}/{t}/{k}" for k, ((a, b, c), t) in enumerate(zip(ff, tt), start=1)]
    else:
        out += [f"f {a}//{k} {b}//{k} {c}//{k}" for k, (a, b, c) in enumerate(ff, start=1)]
    return "\n".join(out) + "\n"


def write_png(path: Path, rgb: np.ndarray) -> None:
    """The RGB uint8 image ``rgb`` (H, W, 3) as PNG at ``path``, written atomically."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:6]}.png")
    if not cv2.imwrite(str(tmp), np.ascontiguousarray(rgb[..., ::-1])):
        raise OSError(f"cannot write {tmp}")
    os.replace(tmp, path)
