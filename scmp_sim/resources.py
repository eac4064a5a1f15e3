"""Where the project's own files are: the one home of every repository path.

The checkout's folders (``worlds/``, ``assets/m100/``, the shipped detector weights) and the
defaults of the two directories a user can move (the data directory with real-city files, the
mesh cache). Modules import the names below instead of building paths from ``__file__``.

Imports: the standard library only.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The repository (the folder holding pyproject.toml) of an editable install or a checkout.
REPO_ROOT = Path(__file__).resolve().parent.parent
#: Shipped world files (``scmp-sim run NAME`` looks here).
WORLDS_DIR = REPO_ROOT / "worlds"
#: The airframe: params.toml (every number with its source), the URDF and its meshes.
M100_DIR = REPO_ROOT / "assets" / "m100"
#: The airframe's parameter file (mass, rotors, gimbal, camera modes, ...).
M100_PARAMS = M100_DIR / "params.toml"
#: The shipped detector weights (model card beside them).
DEFAULT_WEIGHTS = REPO_ROOT / "perception" / "weights" / "buildings.pt"
#: The paper's published numbers that the experiment tables print beside ours.
PAPER_TABLES = Path(__file__).resolve().parent / "data" / "paper_tables.json"
#: The evaluation profiles (paper, paper-code: the authors' code's choices, with sources).
PROFILES = Path(__file__).resolve().parent / "data" / "profiles.toml"

DATA_DIR_ENV = "SCMP_DATA_DIR"
CACHE_DIR_ENV = "SCMP_CACHE_DIR"


def data_dir(explicit: str | Path | None = None) -> Path | None:
    """The data directory with real-city files: ``explicit`` (``--data-dir``), else
    ``$SCMP_DATA_DIR``, else None (worlds that need data then fail in one line)."""
    d = explicit if explicit is not None else os.environ.get(DATA_DIR_ENV)
    return Path(d) if d else None


def data_dir_or_shared(explicit: str | Path | None = None) -> Path:
    """As :func:`data_dir`, falling back to the checkout's sibling ``../shared/data`` (where the
    project's test data lie), for commands that pick held-out data when it is present."""
    return data_dir(explicit) or REPO_ROOT.parent / "shared" / "data"


def cache_dir() -> Path:
    """The cache root: ``$SCMP_CACHE_DIR`` if set, else ``~/.cache/scmp-sim``."""
    env = os.environ.get(CACHE_DIR_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "scmp-sim"


def write_cache_file(path: Path, data: bytes) -> bool:
    """Write a cache entry atomically (a private temporary file, then a rename, so a reader never
    sees half a file); a cache that cannot be written (read-only, full) only costs the rebuild next
    time, so it returns False instead of raising."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:
        return False
    return True
