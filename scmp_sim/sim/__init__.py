"""The PyBullet simulator: the M100 airframe, rotor physics, flight controller, gimbal camera
and the city scene. Everything PyBullet-specific stays in this package; the mission code sees
only the :class:`scmp_sim.vehicle.Vehicle` protocol.

Importing the package loads PyBullet with its native start-up banner ("pybullet build time:
...", written to the process's stderr by the C library) sent to /dev/null: a command's error
is one line on stderr, and the banner said nothing a user needs.
"""

import os
import sys


def _import_pybullet_quietly() -> None:
    """Import pybullet (heavy: the physics engine) with fds 1 and 2 pointing at /dev/null."""
    if "pybullet" in sys.modules:
        return
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        saved = [(fd, os.dup(fd)) for fd in (1, 2)]
    except OSError:
        import pybullet  # noqa: F401  (pybullet: heavy; no /dev/null here, so the banner shows)
        return
    try:
        for fd, _ in saved:
            os.dup2(null, fd)
        import pybullet  # noqa: F401  (pybullet: heavy, what this package is for)
    finally:
        for fd, old in saved:
            os.dup2(old, fd)
            os.close(old)
        os.close(null)


_import_pybullet_quietly()
