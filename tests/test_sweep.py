"""Sweeps (scmp_sim.experiments.sweep): the same episodes on a process pool and on a real 2-worker Dask
LocalCluster, failures recorded, and the results file's resume rules."""

from __future__ import annotations

import json
import socket

import pytest

from scmp_sim.experiments.conditions import Condition, table1_conditions
from scmp_sim.experiments.sweep import LocalExecutor, ResultsFile, Task, make_executor, run_sweep, ExecutorError
from scmp_sim.experiments.tasks import grid_tasks

PLANNERS = ("SC", "PP", "SC-MP")


def _metrics(recs):
    return {r["episode"]: {k: v for k, v in r.items() if not k.startswith("plan_time")} for r in recs}   # timings differ


def test_local_and_dask_give_identical_episodes(tmp_path):
    pytest.importorskip("distributed")
    tasks = grid_tasks(table1_conditions()[:2], 3, 7, PLANNERS)
    with ResultsFile(tmp_path / "local.jsonl") as rf:
        rep = run_sweep(tasks, rf, LocalExecutor(2), progress=False)
        local = _metrics(rf.records())
    assert rep.ran_tasks == len(tasks) and rep.failed_episodes == 0
    ex = make_executor("dask", jobs=2)
    try:
        assert "2 worker(s)" in ex.describe()
        with ResultsFile(tmp_path / "dask.jsonl") as rf:
            run_sweep(tasks, rf, ex, progress=False)
            dask = _metrics(rf.records())
        # the LocalCluster listens on loopback only
        addr = ex.client.scheduler.address
        assert addr.startswith("tcp://127.0.0.1:"), addr
    finally:
        ex.close()
    assert set(local) == set(dask) and len(local) == sum(len(t.episodes) for t in tasks)
    for ep in local:
        assert local[ep] == dask[ep], ep


def test_a_failing_task_is_recorded_and_the_rest_completes(tmp_path):
    good = grid_tasks(table1_conditions()[:1], 2, 1, PLANNERS)
    bad_cond = Condition(1.7, 0.1, 32, 0.125, 1, 0.3)      # 170% obstacles: an impossible world
    bad = grid_tasks([bad_cond], 1, 1, PLANNERS)
    with ResultsFile(tmp_path / "r.jsonl") as rf:
        rep = run_sweep(good + bad, rf, LocalExecutor(1), progress=False)
        recs = rf.records()
    assert rep.ran_tasks == 3 and rep.failed_episodes == len(bad[0].episodes)
    errs = [r for r in recs if r["status_record"] == "error"]
    assert {r["episode"] for r in errs} == set(bad[0].episodes)
    assert all("lambda" in r["error"] or "density" in r["error"] or "obstacle" in r["error"] for r in errs), errs[0]
    assert sum(r["status_record"] == "ok" for r in recs) == sum(len(t.episodes) for t in good)
    assert any("failed" in line for line in rep.lines())


def test_resume_skips_done_tasks_and_drops_a_torn_line(tmp_path):
    tasks = grid_tasks(table1_conditions()[:1], 3, 2, PLANNERS)
    path = tmp_path / "r.jsonl"
    with ResultsFile(path) as rf:
        run_sweep(tasks[:2], rf, LocalExecutor(1), progress=False)
    full = path.read_bytes()
    path.write_bytes(full + b'{"episode": "grid/torn", "risk": 1.')     # a kill mid-write
    with ResultsFile(path) as rf:
        rep = run_sweep(tasks, rf, LocalExecutor(1), progress=False)
    assert rep.skipped_tasks == 2 and rep.ran_tasks == 1
    lines = path.read_text().splitlines()
    eps = [json.loads(l)["episode"] for l in lines]
    assert len(eps) == len(set(eps)) == sum(len(t.episodes) for t in tasks)
    assert "grid/torn" not in eps


def test_unknown_executor_and_unreachable_scheduler_are_one_line():
    with pytest.raises(ExecutorError, match="unknown executor"):
        make_executor("ray")
    with pytest.raises(ExecutorError, match="--scheduler needs"):
        make_executor("local", scheduler="tcp://127.0.0.1:1")
    pytest.importorskip("distributed")
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(ExecutorError, match="cannot reach the Dask scheduler"):
        make_executor("dask", scheduler=f"tcp://127.0.0.1:{port}", connect_timeout_s=3.0)


def test_unknown_task_kind_is_an_error_record(tmp_path):
    t = Task("no-such-kind", {}, ("x/1",))
    with ResultsFile(tmp_path / "r.jsonl") as rf:
        rep = run_sweep([t], rf, LocalExecutor(1), progress=False)
    assert rep.failed_episodes == 1 and "no runner" in rf.records()[0]["error"]


def _cli(args, **kw):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "scmp_sim", *args], capture_output=True, text=True, **kw)


def _episodes(path):
    recs = [json.loads(l) for l in open(path)]
    return recs, {r["episode"]: {k: v for k, v in r.items() if not k.startswith("plan_time")} for r in recs}


def test_sigkilled_driver_resumes_to_the_uninterrupted_result(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    args = ["experiment", "table1", "--runs", "120", "--jobs", "1", "--seed", "5", "--planners", "SC,PP,SC-MP",
            "--no-progress"]
    whole = _cli(args + ["--out", str(tmp_path / "whole")], timeout=600)
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "scmp_sim", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    res = out / "results.jsonl"
    t0 = time.time()
    while time.time() - t0 < 120 and (not res.exists() or res.stat().st_size < 20000):
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_killed = len(res.read_text().splitlines())
    full = 120 * 6 * 3
    assert 0 < n_killed < full, "the driver was not killed mid-sweep"
    again = _cli(args + ["--out", str(out)], timeout=600)
    assert again.returncode == 0, again.stderr
    recs, eps = _episodes(res)
    _, ref = _episodes(tmp_path / "whole" / "results.jsonl")
    assert len(recs) == len(eps) == full              # every episode exactly once
    assert eps == ref                                 # and the same as the uninterrupted run
    assert "already in" in again.stdout
    # the tables come from the results file: a third run runs nothing and prints the same table
    third = _cli(args + ["--out", str(out)], timeout=600)
    assert third.stdout.split("\n\n")[0] == again.stdout.split("\n\n")[0]
    assert f"0 run now" in third.stdout


@pytest.mark.slow
def test_sim_episodes_local_and_dask_agree_and_load_once_per_worker(tmp_path):
    pytest.importorskip("distributed")
    args = ["experiment", "table1", "--sim", "--worlds", "random-10", "--runs", "2", "--conditions", "3:0.5",
            "--planners", "SC-MP", "--perception", "oracle", "--no-progress"]
    a = _cli(args + ["--out", str(tmp_path / "local"), "--jobs", "1"], timeout=900)
    assert a.returncode == 0, a.stderr
    b = _cli(args + ["--out", str(tmp_path / "dask"), "--executor", "dask", "--jobs", "2"], timeout=900)
    assert b.returncode == 0, b.stderr
    skip = ("realtime_factor", "worker_loads")
    ra, ea = _episodes(tmp_path / "local" / "results.jsonl")
    rb, eb = _episodes(tmp_path / "dask" / "results.jsonl")
    assert set(ea) == set(eb) and len(ea) == 4
    for k in ea:
        assert {x: y for x, y in ea[k].items() if x not in skip} == {x: y for x, y in eb[k].items() if x not in skip}, k
    # in one worker process the second mission reused the world, meshes (and detector) of the first
    loads = [r["worker_loads"] for r in ra if "worker_loads" in r]
    assert loads[-1]["worlds"] == 1 and loads[-1]["meshes"] == 1


def test_bench_sweep_writes_its_section(tmp_path):
    out = tmp_path / "B.md"
    out.write_text("# Benchmarks\n\nkept\n")
    r = _cli(["bench", "sweep", "--grid-worlds", "2", "--missions", "0", "--profile-repeats", "1", "--out", str(out)],
             timeout=600)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "kept" in text and "<!-- BEGIN sweep -->" in text and "episodes/min" in text
    assert text.count("| grid |") == (3 if "dask (" in text else 2)
    # the profiles table: paper the baseline (1.00), paper-code beside it, the same 48 episodes
    assert "| paper | " in text and "| 1.00 |" in text and "| paper-code | " in text and "(48 episodes)" in text
