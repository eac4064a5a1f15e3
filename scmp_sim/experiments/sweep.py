"""Experiment sweeps as pure tasks on a chosen executor, with a resumable results file.

A sweep is a list of :class:`Task` (what to run: a grid-model world or a full-simulation
episode, with every parameter and seed in it). ``run_task`` turns one task into metrics records,
one per episode, each keyed by a stable ``episode`` id; nothing else leaks in (no globals, no
clock), so the same task gives the same records on any worker.

:class:`ResultsFile` is an append-only JSON-lines file in the output directory: one record per
line, flushed and fsynced as it arrives. Re-running the same sweep reads it first and skips
every task whose episodes are all there, so a driver killed at any point (SIGKILL included)
loses at most the tasks in flight, and none is run twice: a task's records are appended
together in one write, and a torn last line (the kill came mid-write) is ignored and rewritten.
Tables and figures are computed from this file alone.

Executors (:func:`make_executor`): ``local`` is a process pool (``jobs`` workers, the
historical ``--jobs``); ``dask`` submits to an existing dask.distributed scheduler
(``tcp://host:8786``: the same code serves dask-jobqueue on HPC or a Kubernetes deployment) or,
with no scheduler given, starts a LocalCluster bound to 127.0.0.1 with no dashboard unless
asked. dask is the optional extra ``scmp-sim[cluster]``.

A task that raises is recorded as an ``error`` record (its episode ids, the error's type and
one-line message) and the sweep goes on; a summary counts failures by message. Error records
count as done (a deterministic failure would fail again) unless ``retry_failed``.

Imports: the standard library, tqdm, :mod:`scmp_sim.errors`; dask.distributed only for the
dask executor. The runners are imported by name (``RUNNERS``) where a task runs.
"""

from __future__ import annotations

import importlib
import json
import multiprocessing
import os
import sys
import time
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from tqdm import tqdm

from scmp_sim import threads
from scmp_sim.errors import UserError


@dataclass(frozen=True)
class Task:
    """One unit of work: ``kind`` names the runner (``RUNNERS``), ``params`` its arguments (JSON
    values only), ``episodes`` the ids of the records it will produce."""

    kind: str
    params: dict
    episodes: tuple[str, ...]

    @property
    def key(self) -> str:
        return self.episodes[0] if len(self.episodes) == 1 else f"{self.episodes[0]}..+{len(self.episodes) - 1}"


#: kind -> "module:function" of a callable(params) -> list of records (each with an 'episode'
#: key, in ``Task.episodes`` order); imported where the task runs (any worker, any machine).
RUNNERS: dict[str, str] = {
    "grid-world": "scmp_sim.experiments.tasks:run_grid_task",
    "sim-episode": "scmp_sim.experiments.tasks:run_sim_task",
    "city-pair": "scmp_sim.experiments.tasks:run_city_task",
    "city-sim": "scmp_sim.experiments.tasks:run_city_sim_task",
}


def _runner(kind: str) -> Callable[[dict], list[dict]]:
    mod, fn = RUNNERS[kind].split(":")
    return getattr(importlib.import_module(mod), fn)


def run_task(task: Task) -> list[dict]:
    """Run one task; never raises: a failure becomes one error record per episode."""
    try:
        fn = _runner(task.kind)
    except (KeyError, ImportError, AttributeError) as e:
        return _errors(task, f"{type(e).__name__}: no runner for task kind {task.kind!r} ({e})")
    try:
        recs = fn(task.params)
        got = [r.get("episode") for r in recs]
        if got != list(task.episodes):
            raise RuntimeError(f"runner {task.kind} returned episodes {got[:3]}..., expected {list(task.episodes)[:3]}...")
        return [{**r, "status_record": "ok"} for r in recs]
    except Exception as e:  # recorded, the sweep goes on
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        where = traceback.extract_tb(e.__traceback__)[-1]
        return _errors(task, f"{type(e).__name__}: {msg}", f"{Path(where.filename).name}:{where.lineno}")


def _errors(task: Task, message: str, where: str = "") -> list[dict]:
    return [{"episode": ep, "status_record": "error", "error": message, "where": where, "task_kind": task.kind,
             "params": task.params} for ep in task.episodes]


class ResultsFile:
    """The append-only JSON-lines results of a sweep (see the module docstring)."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._records: dict[str, dict] = {}
        self._load()
        self._fh = open(self.path, "a", encoding="utf-8")

    def _load(self) -> None:
        if not self.path.exists():
            return
        raw = self.path.read_bytes()
        good_end = 0
        for line in raw.splitlines(keepends=True):
            if not line.endswith(b"\n"):
                break                       # torn last line: the driver died mid-write
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                break
            if isinstance(rec, dict) and "episode" in rec:
                self._records[str(rec["episode"])] = rec
            good_end += len(line)
        if good_end < len(raw):             # drop the torn tail so appends start on a clean line
            with open(self.path, "r+b") as f:
                f.truncate(good_end)

    def done(self, task: Task, retry_failed: bool = False) -> bool:
        recs = [self._records.get(ep) for ep in task.episodes]
        if any(r is None for r in recs):
            return False
        return not (retry_failed and any(r.get("status_record") == "error" for r in recs))

    def append(self, records: Sequence[dict]) -> None:
        text = "".join(json.dumps(r, sort_keys=True, allow_nan=True) + "\n" for r in records)
        self._fh.write(text)                # one write per task: all its episodes or (torn) none
        self._fh.flush()
        os.fsync(self._fh.fileno())
        for r in records:
            self._records[str(r["episode"])] = r

    def records(self, episodes: Iterable[str] | None = None) -> list[dict]:
        if episodes is None:
            return list(self._records.values())
        return [self._records[e] for e in episodes if e in self._records]

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> "ResultsFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------------------------


class LocalExecutor:
    """A process pool of ``jobs`` workers (``jobs`` <= 1: in this process).

    Workers are *spawned*, not forked: the driver may have started thread pools before the sweep
    (numba's parallel stencil kernel when a world's camera-model stencils were not cached), and a
    forked child that then uses OpenMP (torch, in a SIL mission's detector) can hang on a lock a
    parent thread held; measured: a city --sim sweep after a cold stencil build stalled with its
    workers idle. Tasks are plain JSON, so nothing relies on inherited state."""

    name = "local"

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, int(jobs))
        self._pool = None

    def map_unordered(self, fn: Callable, items: Sequence) -> Iterator[tuple[Any, Any]]:
        """Yield (item, fn(item)) as results arrive."""
        if self.jobs <= 1:
            for it in items:
                yield it, fn(it)
            return
        # each worker sizes its numba, torch and BLAS pools to its share of the cores (scmp_sim.threads)
        self._pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=threads.apply, initargs=(threads.share(self.jobs),))
        futs = {self._pool.submit(fn, it): it for it in items}
        for f in as_completed(futs):
            yield futs[f], f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def describe(self) -> str:
        return f"local process pool, {self.jobs} worker(s)"


class DaskExecutor:
    """dask.distributed: an existing scheduler, or a LocalCluster on 127.0.0.1."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int = 2, dashboard: str | None = None,
                 connect_timeout_s: float = 15.0):
        try:
            # dask.distributed: the optional extra scmp-sim[cluster], only for --executor dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError("--executor dask needs dask.distributed: pip install 'scmp-sim[cluster]'") from None
        self._cluster = None
        try:
            if scheduler:
                self.client = Client(scheduler, timeout=f"{connect_timeout_s:g}s")
            else:
                self._cluster = LocalCluster(n_workers=max(1, int(workers)), threads_per_worker=1,
                                             processes=True, host="127.0.0.1",
                                             dashboard_address=dashboard, silence_logs=40)
                self.client = Client(self._cluster)
        except (OSError, TimeoutError) as e:
            self.close()
            raise ExecutorError(f"cannot reach the Dask scheduler {scheduler or '(local cluster)'}: "
                                f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
        self.scheduler = scheduler

    def map_unordered(self, fn: Callable, items: Sequence) -> Iterator[tuple[Any, Any]]:
        # dask (distributed): heavy and the optional extra, see __init__
        from distributed import as_completed as dask_completed

        item_of = {}
        for it in items:
            item_of[self.client.submit(fn, it, pure=False)] = it
        for f in dask_completed(list(item_of)):
            yield item_of[f], f.result()

    def close(self) -> None:
        c = getattr(self, "client", None)
        if c is not None:
            c.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def describe(self) -> str:
        n = len(self.client.scheduler_info().get("workers", {}))
        where = self.scheduler or "LocalCluster on 127.0.0.1"
        return f"dask ({where}), {n} worker(s)"


class ExecutorError(UserError, RuntimeError):
    """The executor cannot start (one line; the command line prints it as bad input)."""


def make_executor(name: str, jobs: int = 1, scheduler: str | None = None, dashboard: str | None = None,
                  connect_timeout_s: float = 15.0):
    if name == "local":
        if scheduler:
            raise ExecutorError("--scheduler needs --executor dask")
        return LocalExecutor(jobs)
    if name == "dask":
        return DaskExecutor(scheduler, workers=jobs, dashboard=dashboard, connect_timeout_s=connect_timeout_s)
    raise ExecutorError(f"unknown executor {name!r}: use local or dask")


# --------------------------------------------------------------------------------------------
# the sweep
# --------------------------------------------------------------------------------------------


@dataclass
class SweepReport:
    total_tasks: int
    skipped_tasks: int               # already in the results file
    ran_tasks: int
    failed_episodes: int
    failures: Counter = field(default_factory=Counter)   # error message -> episodes
    wall_s: float = 0.0

    def lines(self) -> list[str]:
        out = [f"{self.ran_tasks} task(s) run, {self.skipped_tasks} already done, "
               f"{self.failed_episodes} episode(s) failed, {self.wall_s:.1f} s"]
        for msg, n in self.failures.most_common(5):
            out.append(f"  {n} x {msg}")
        return out


def run_sweep(tasks: Sequence[Task], results: ResultsFile, executor, *, progress: bool = True,
              retry_failed: bool = False) -> SweepReport:
    """Run the tasks not yet in ``results`` on ``executor``, appending records as they come."""
    todo = [t for t in tasks if not results.done(t, retry_failed)]
    rep = SweepReport(len(tasks), len(tasks) - len(todo), 0, 0)
    t0 = time.perf_counter()
    bar = None
    if progress:
        bar = tqdm(total=len(tasks), initial=rep.skipped_tasks, unit="task", file=sys.stderr,
                   dynamic_ncols=True, desc=f"sweep ({executor.name})")
    try:
        for task, recs in executor.map_unordered(run_task, todo):
            results.append(recs)
            rep.ran_tasks += 1
            for r in recs:
                if r.get("status_record") == "error":
                    rep.failed_episodes += 1
                    rep.failures[r.get("error", "?")] += 1
            if bar:
                bar.update()
    finally:
        if bar:
            bar.close()
    # failures recorded on earlier runs count in the summary too
    if rep.skipped_tasks:
        for t in tasks:
            if t in todo:
                continue
            for r in results.records(t.episodes):
                if r.get("status_record") == "error":
                    rep.failed_episodes += 1
                    rep.failures[r.get("error", "?")] += 1
    rep.wall_s = time.perf_counter() - t0
    return rep
