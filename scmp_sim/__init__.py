"""scmp-sim: everything that touches the outside world (CLI, files, experiments, benchmarks).

Importing it asks OpenMP (numba's threading layer, torch's intra-op pool) to let idle threads
sleep rather than spin (``OMP_WAIT_POLICY=PASSIVE``) unless the environment already says, or
``SCMP_THREAD_POLICY=none`` turns the whole thread policy off (what every version before it
did; for measuring it): see :mod:`scmp_sim.threads`. It must be set before numba or torch
start their pools, which they do when first used, so it is set here, first.
"""

import os

#: The environment as this process was given it, before the thread policy wrote to it (the
#: pools' sizes, OMP_WAIT_POLICY): what a benchmark hands a child that is to run under another
#: setting (``bench sil``'s thread table), so the child does not inherit this process's policy.
ENV_AT_IMPORT: dict[str, str] = dict(os.environ)

if os.environ.get("SCMP_THREAD_POLICY", "").strip().lower() != "none":
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
