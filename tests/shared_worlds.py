"""Where tests find the Portland data, and which city world to render when it is absent."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    return Path(os.environ.get("SCMP_DATA_DIR") or REPO.parent / "shared" / "data")


def city_world() -> str:
    if all((data_dir() / "portland" / f"1n2e34{s}.osm").is_file() for s in "abcd"):
        return "portland-gateway-100"
    warnings.warn(f"Portland OSM files not under {data_dir()}: using world 'synthetic-100' instead")
    return "synthetic-100"
