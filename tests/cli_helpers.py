"""Running ``scmp-sim`` as a user would, for the tests that go through the command line: a real
subprocess (``python -m scmp_sim``, so this checkout's code runs, not an installed console script),
real files."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(*args: str, env: dict | None = None, timeout: float = 600, cwd: Path | None = None
        ) -> subprocess.CompletedProcess:
    """``python -m scmp_sim ARGS`` in ``cwd`` (default the repository root), stdout and stderr
    captured as text, killed after ``timeout`` seconds; ``env``: variables set on top of this
    process's environment."""
    return subprocess.run([sys.executable, "-m", "scmp_sim", *args], capture_output=True, text=True,
                          cwd=cwd or REPO, timeout=timeout, env={**os.environ, **(env or {})})
