"""One CPU-thread policy for a process: numba's, torch's and BLAS's thread pools sized together.

Why: each of numba (the renderer's city-look pixel pass, the camera model's kernels), torch (the
detector) and OpenBLAS (numpy) starts as many threads as the machine has cores. In one process
they take turns, but side by side (two sweep workers, a mission beside a test suite) every
process's threads want every core: measured on a 2-core AMD EPYC (issue 24), two SIL missions
side by side ran 9.0x real time each by default and 19.0x each with numba on one thread, the
same as one alone. So a process is given a number of cores (``--threads``, default all it may
use) and sizes every pool to it; a sweep's workers get one each (:func:`worker_policy`).

The pools are sized at run time (``numba.set_num_threads``, ``torch.set_num_threads``,
threadpoolctl for BLAS), for the libraries already imported and, through :data:`POLICY`, for
those imported later (the detector reads it when it loads). Idle OpenMP threads sleep rather
than spin (``OMP_WAIT_POLICY=PASSIVE``, set by :mod:`scmp_sim` before numba or torch load,
unless the environment says otherwise): a spinning pool thread takes a core from the process
beside it, or from its own process's next serial step.

Imports: the standard library, threadpoolctl; numba and torch only where they are imported
already (see :func:`apply`).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from threadpoolctl import threadpool_limits


#: ``SCMP_THREAD_POLICY=none``: no policy (the libraries' own pools, spinning OpenMP threads, no
#: split frames): what the code did before it, kept to measure it (``scmp-sim bench sil``).
OFF_ENV = "SCMP_THREAD_POLICY"


def enabled() -> bool:
    """False where ``SCMP_THREAD_POLICY=none``: :func:`apply` then leaves every pool as it is."""
    return os.environ.get(OFF_ENV, "").strip().lower() != "none"


def cores_available() -> int:
    """The cores this process may run on (its CPU affinity, e.g. under ``taskset``), else the count."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class ThreadPolicy:
    """How many threads each pool of this process may use. threads: the cores given; numba,
    torch, blas: the pools' sizes (all = threads: one process's stages run one after another,
    so a pool may use every core it was given while it runs)."""

    threads: int

    @property
    def numba(self) -> int:
        return self.threads

    @property
    def torch(self) -> int:
        return self.threads

    @property
    def blas(self) -> int:
        return self.threads

    @property
    def parallel(self) -> bool:
        """Whether more than one core was given (work may be split between processes)."""
        return self.threads > 1


#: The environment variables the pools read when they start: numba's (its maximum, read when
#: numba is imported), OpenMP's (torch's intra-op pool) and the BLAS libraries' (read when
#: numpy loads them). Children (spawned workers, the ffmpeg encoder) inherit them.
POOL_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

#: The policy in force in this process (:func:`apply` sets it); None: not set (the libraries'
#: own defaults, as a plain library user gets).
POLICY: ThreadPolicy | None = None


def policy_for(threads: int | None) -> ThreadPolicy:
    """``threads`` cores (None or 0: every core this process may use), at least 1 and at most that."""
    have = cores_available()
    n = have if not threads else int(threads)
    if n < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    return ThreadPolicy(min(n, have))


def apply(threads: int | None = None) -> ThreadPolicy:
    """Size this process's pools for ``threads`` cores (see :func:`policy_for`) and record the
    policy in :data:`POLICY`: the pools already started are resized now, the others through
    :data:`POOL_ENV` when they start (importing numba or torch here would cost ~0.3-2 s a
    command may not need)."""
    global POLICY
    if not enabled():
        return policy_for(threads)
    POLICY = policy_for(threads)
    for var in POOL_ENV:                 # for the pools not started yet (read once, when they start)
        if not (var == "NUMBA_NUM_THREADS" and "numba" in sys.modules):   # numba's is fixed once imported
            os.environ[var] = str(POLICY.threads)
    size_numba()
    size_torch()
    size_blas()
    return POLICY


def size_numba() -> None:
    """numba's pool to the policy (if numba is imported and a policy is set)."""
    if POLICY is None or "numba" not in sys.modules:
        return
    import numba  # numba: imported already (checked above)

    numba.set_num_threads(max(1, min(POLICY.numba, numba.config.NUMBA_NUM_THREADS)))


def size_torch() -> None:
    """torch's intra-op pool to the policy (if torch is imported and a policy is set)."""
    if POLICY is None or "torch" not in sys.modules:
        return
    import torch  # torch: imported already (checked above)

    torch.set_num_threads(POLICY.torch)


def torch_threads(default: int = 1) -> int:
    """The torch intra-op threads a model loaded now should use: the policy's, else ``default``."""
    return POLICY.torch if POLICY is not None else default


_BLAS_LIMIT = None


def size_blas() -> None:
    """OpenBLAS's (numpy's) pool to the policy, through threadpoolctl."""
    global _BLAS_LIMIT
    if POLICY is None:
        return
    _BLAS_LIMIT = threadpool_limits(limits=POLICY.blas, user_api="blas")


def share(workers: int) -> int:
    """The cores each of ``workers`` processes on this process's cores gets (at least 1): what a
    pool's initializer passes to :func:`apply`."""
    return max(1, cores_available() // max(1, int(workers)))
