"""The CPU-thread policy (scmp_sim/threads.py): numba, torch and BLAS pools sized together, in
fresh processes (a policy is per process), through the CLI and in a sweep's workers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scmp_sim import threads
from scmp_sim.cli import main
from scmp_sim.experiments.sweep import LocalExecutor

REPO = Path(__file__).resolve().parents[1]

PROBE = """
import json, os, sys
import scmp_sim
from scmp_sim import threads
n = None if sys.argv[1] == "all" else int(sys.argv[1])
pol = threads.apply(n)
import numba, numpy, torch
from threadpoolctl import threadpool_info
threads.size_numba(); threads.size_torch(); threads.size_blas()
blas = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
print(json.dumps({"policy": pol.threads, "numba": numba.get_num_threads(), "torch": torch.get_num_threads(),
                  "blas": blas, "torch_threads": threads.torch_threads(1), "omp_wait": os.environ.get("OMP_WAIT_POLICY"),
                  "env": {k: os.environ.get(k) for k in threads.POOL_ENV},
                  "given": {k: scmp_sim.ENV_AT_IMPORT.get(k) for k in threads.POOL_ENV + ("OMP_WAIT_POLICY",)}}))
"""


def _probe(arg: str, env_extra: dict | None = None, cores=None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in threads.POOL_ENV + ("OMP_WAIT_POLICY",)}
    env.update(env_extra or {})
    pre = (lambda: os.sched_setaffinity(0, cores)) if cores else None
    r = subprocess.run([sys.executable, "-c", PROBE, arg], capture_output=True, text=True, env=env, cwd=REPO,
                       preexec_fn=pre, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_one_thread_sizes_every_pool():
    got = _probe("1")
    assert got["policy"] == 1 and got["numba"] == 1 and got["torch"] == 1 and got["torch_threads"] == 1
    assert got["blas"] and all(n == 1 for n in got["blas"])
    assert all(v == "1" for v in got["env"].values())
    assert got["omp_wait"] == "PASSIVE"          # idle OpenMP threads sleep (set by importing scmp_sim)
    # what a benchmark hands a child to run under another setting: the environment as given,
    # without this process's policy (bench sil's "previous" children inherited it once)
    assert all(v is None for v in got["given"].values())


def test_all_cores_is_what_the_process_may_use():
    have = len(os.sched_getaffinity(0))
    got = _probe("all")
    assert got["policy"] == have and got["numba"] == have and got["torch"] == have
    if have > 1:                                  # a process pinned to one core gets one of each
        pinned = _probe("all", cores={min(os.sched_getaffinity(0))})
        assert pinned["policy"] == 1 and pinned["numba"] == 1 and pinned["torch"] == 1


def test_the_policy_can_be_switched_off_to_measure_it():
    got = _probe("1", {"SCMP_THREAD_POLICY": "none"})
    assert got["omp_wait"] is None and got["torch_threads"] == 1
    assert all(v is None for v in got["env"].values())    # the libraries' own pools: numba's is every CPU
    assert got["numba"] == os.cpu_count()


def test_policy_bounds():
    have = threads.cores_available()
    assert threads.policy_for(None).threads == have
    assert threads.policy_for(10 * have).threads == have
    assert threads.policy_for(1).threads == 1 and not threads.policy_for(1).parallel
    with pytest.raises(ValueError, match=">= 1"):
        threads.policy_for(-1)
    assert threads.share(have) == 1 and threads.share(1) == have and threads.share(100) == 1


def test_threads_option_is_checked_in_one_line(capsys):
    assert main(["run", "random-10", "--threads", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "scmp-sim: error: --threads must be >= 1, got 0"


def _worker_pools(_item) -> dict:
    import numba

    return {"numba": numba.get_num_threads(), "env": os.environ.get("NUMBA_NUM_THREADS"), "pid": os.getpid()}


def test_sweep_workers_get_their_share_of_the_cores():
    jobs = 2
    ex = LocalExecutor(jobs)
    try:
        got = [r for _, r in ex.map_unordered(_worker_pools, list(range(6)))]
    finally:
        ex.close()
    want = threads.share(jobs)
    assert {g["numba"] for g in got} == {want} and {g["env"] for g in got} == {str(want)}
    assert len({g["pid"] for g in got}) >= 1 and all(g["pid"] != os.getpid() for g in got)
