"""``scmp-sim bench planner``: the planner's timing benchmark (its BENCHMARKS.md section: Planner).

``scmp-sim bench planner`` measures, on seeded random worlds (:func:`planner.generate.random_world`,
obstacle density 0.3, private density 0.1, start (0, 0, 0), goal the opposite corner,
T_plan = 1.2 x the Manhattan distance D, i.e. TimeBudget(t_b = 1.2 D / 1.125, delta = 0.125)):

(a) the exact full-horizon solve of (8) (:func:`planner.online.solve_full`, camera on, every
    region known; the cost field is built before timing, so this is the solver alone);
(b) one SC-MP planning step (:meth:`planner.online.SCMP.step`) along a grid episode with view
    radius 3 and exploration rate 0.5: the median over every step of every episode;
(c) the pure-Python heap label-setting baseline (:mod:`planner.labelsetting`) on the problem of
    (a), with a wall-time cap; a capped run is reported as '> cap' and its ratio as a lower bound;
(d) grid episodes per minute on 10x10x10 with SC-MP on all cores (a process pool, each task
    flying a chunk of episodes; world generation and ground truth included).

Each figure is the median over ``--repeats`` worlds (one world per repeat, the same worlds for
(a), (b) and (c)). Times are wall seconds (``time.perf_counter``).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import re
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import labelsetting
from planner.episode import GroundTruth, run_episode
from planner.exact import Infeasible, Plan
from planner.generate import prior_mask, random_world
from planner.model import TimeBudget
from planner.online import SCMP, Knowledge, Mission, full_window, solve_full

from scmp_sim.bench.report import emit_section, format_load, load_average, log, machine_info, section_intro
from scmp_sim.errors import UserError

SECTION = "planner"
TITLE = "Planner"
#: What ``scmp-sim bench planner --help`` says (the paragraph above the list of figures).
DESCRIPTION = __doc__.split("\n\n")[1]

DEFAULT_SIZES = "10x10x10,50x50x10,100x100x10"
OBSTACLE_DENSITY = 0.3
PRIVATE_DENSITY = 0.1
BUDGET_FACTOR = 1.2      # T_plan = 1.2 * D
DELTA = 0.125
VIEW_RADIUS = 3.0
EXPLORATION_RATE = 0.5
THROUGHPUT_SHAPE = (10, 10, 10)

GOAL_EXACT_S = 0.2           # exact (8) on 100x100x10
GOAL_EXACT_SHAPE = (100, 100, 10)
GOAL_STEP_S = 0.010          # SC-MP step, median
GOAL_EPISODES_PER_MIN = 2000.0
GOAL_CORES = 2


@dataclass(frozen=True)
class Preset:
    """Settings an option left out takes: sizes (XxYxZ list), repeats (worlds per size), cap
    (heap baseline wall-time cap, s), episodes (throughput figure; 0 skips it), jobs (worker
    processes, at most os.cpu_count(); None: os.cpu_count())."""

    sizes: str
    repeats: int
    cap: float
    episodes: int
    jobs: int | None


#: The full benchmark (what BENCHMARKS.md reports) and ``--quick`` (tiny, for tests).
FULL = Preset(sizes=DEFAULT_SIZES, repeats=7, cap=60.0, episodes=2000, jobs=None)
QUICK = Preset(sizes="6x6x4,8x8x4", repeats=2, cap=5.0, episodes=8, jobs=2)


# ----------------------------------------------------------------------------- settings


def parse_sizes(text: str) -> list[tuple[int, int, int]]:
    """'10x10x10,50x50x10' -> [(10, 10, 10), (50, 50, 10)]; UserError on anything else."""
    out = []
    for part in str(text).split(","):
        part = part.strip().lower()
        if not part:
            continue
        m = re.fullmatch(r"(\d+)x(\d+)x(\d+)", part)
        if not m:
            raise UserError(f"bad grid size {part!r}: expected XxYxZ, e.g. 50x50x10")
        shape = tuple(int(g) for g in m.groups())
        if min(shape) < 1:
            raise UserError(f"bad grid size {part!r}: every dimension must be >= 1")
        if shape[0] * shape[1] * shape[2] < 3:
            raise UserError(f"bad grid size {part!r}: too small for a start, a goal and one more cell")
        out.append(shape)
    if not out:
        raise UserError("no grid sizes given")
    return out


def size_name(shape) -> str:
    return "x".join(str(k) for k in shape)


def budget_for(shape) -> TimeBudget:
    """T_plan = 1.2 * D with D the corner-to-corner Manhattan distance."""
    d = sum(k - 1 for k in shape)
    return TimeBudget(t_b=BUDGET_FACTOR * d / (1.0 + DELTA), delta=DELTA)


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed)] + [int(k) for k in key]))


def make_mission(shape, seed: int, index: int) -> tuple[Mission, np.ndarray, int]:
    """The seeded world ``index`` of this size, its mission, ER prior mask and rejected draws."""
    rng = _rng(seed, index, *shape)
    budget = budget_for(shape)
    draw = random_world(rng, tuple(shape), OBSTACLE_DENSITY, PRIVATE_DENSITY, start=(0, 0, 0),
                        max_moves=int(math.floor(budget.t_plan + 1e-9)))
    mission = Mission(draw.world, budget)
    prior = prior_mask(rng, draw.world.n_regions, EXPLORATION_RATE)
    return mission, prior, draw.rejected


# ----------------------------------------------------------------------------- measurements


class _Timed:
    """Wraps an online planner and records the wall time of each ``step`` call."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.times: list[float] = []

    def start(self, mission, knowledge):
        return self.inner.start(mission, knowledge)

    def step(self, t, traj, knowledge):
        t0 = time.perf_counter()
        out = self.inner.step(t, traj, knowledge)
        self.times.append(time.perf_counter() - t0)
        return out


def time_exact(mission: Mission) -> tuple[float, Plan | Infeasible]:
    """Wall time of the full-horizon (8) solve with every region known (cost built beforehand)."""
    kn = Knowledge(mission.world, mission.camera, np.ones(mission.world.n_regions, dtype=bool))
    kn.cost_best()  # build and cache the field: time the solver only
    t0 = time.perf_counter()
    plan = solve_full(mission, kn, mission.world.start, 0, with_camera=True)
    return time.perf_counter() - t0, plan


def time_heap(mission: Mission, cap: float):
    """Wall time of the label-setting baseline on the same (8) problem, and its result."""
    kn = Knowledge(mission.world, mission.camera, np.ones(mission.world.n_regions, dtype=bool))
    cost = kn.cost_best()[0]
    t0 = time.perf_counter()
    res = labelsetting.solve(cost, mission.world.start, mission.world.goal,
                             full_window(mission.budget, 0), time_cap=cap)
    return time.perf_counter() - t0, res


def time_scmp_steps(mission: Mission, prior: np.ndarray) -> tuple[list[float], str]:
    """Every SC-MP step time along one episode (view radius 3), and the episode's status."""
    planner = _Timed(SCMP())
    res = run_episode(mission, planner, prior, VIEW_RADIUS)
    return planner.times, res.status


def _episode_chunk(seed: int, indices: list[int], shape) -> tuple[int, dict]:
    """Worker: generate and fly episodes ``indices`` with SC-MP; (count, status counts)."""
    statuses: dict[str, int] = {}
    for i in indices:
        mission, prior, _ = make_mission(shape, seed, 10_000_000 + i)
        res = run_episode(mission, SCMP(), prior, VIEW_RADIUS, truth=GroundTruth(mission))
        statuses[res.status] = statuses.get(res.status, 0) + 1
    return len(indices), statuses


def episodes_per_minute(episodes: int, jobs: int, seed: int, shape=THROUGHPUT_SHAPE) -> dict:
    """Fly ``episodes`` grid episodes on ``jobs`` worker processes; wall time includes the pool."""
    chunks_n = max(1, min(episodes, jobs * 4))
    idx = list(range(episodes))
    chunks = [idx[k::chunks_n] for k in range(chunks_n)]
    statuses: dict[str, int] = {}
    done = 0
    t0 = time.perf_counter()
    if jobs <= 1:
        for ch in chunks:
            n, st = _episode_chunk(seed, ch, shape)
            done += n
            for k, v in st.items():
                statuses[k] = statuses.get(k, 0) + v
    else:
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            futs = [ex.submit(_episode_chunk, seed, ch, shape) for ch in chunks]
            for f in futs:
                n, st = f.result()
                done += n
                for k, v in st.items():
                    statuses[k] = statuses.get(k, 0) + v
    wall = time.perf_counter() - t0
    return dict(episodes=done, jobs=jobs, chunks=chunks_n, wall_s=wall,
                per_min=60.0 * done / wall if wall > 0 else math.inf, statuses=statuses,
                shape=tuple(shape))


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return time.perf_counter() - t0


def cpu_scaling(jobs: int, n: int = 5_000_000) -> float:
    """How many cores' worth of pure-Python work ``jobs`` processes get at once (ideal: jobs)."""
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        t1 = ex.submit(_burn, n).result()
        tn = max(ex.map(_burn, [n] * jobs))
    return jobs * t1 / tn if tn > 0 else float(jobs)


@dataclass
class SizeResult:
    shape: tuple[int, int, int]
    t_plan: float
    exact_s: list[float] = field(default_factory=list)
    heap_s: list[float] = field(default_factory=list)
    heap_capped: list[bool] = field(default_factory=list)
    ratios: list[float] = field(default_factory=list)   # heap / exact per world (lower bound if capped)
    step_s: list[float] = field(default_factory=list)   # every SC-MP step, all episodes
    episodes: dict = field(default_factory=dict)        # SC-MP episode statuses
    mismatches: int = 0                                 # heap objective != exact objective
    rejected: int = 0                                   # world draws rejected (unreachable)
    heap_skipped: int = 0                               # repeats not run after a capped one

    @property
    def any_capped(self) -> bool:
        return any(self.heap_capped)


def bench_planner(sizes, repeats: int, cap: float, episodes: int, jobs: int, seed: int = 0,
                  log=None) -> dict:
    """Run the whole planner benchmark; returns the results as a dict (see :func:`render`)."""
    log = log or (lambda msg: None)
    started = _dt.datetime.now(_dt.timezone.utc)
    load_start = load_average()
    t_all = time.perf_counter()
    results: list[SizeResult] = []
    for shape in sizes:
        budget = budget_for(shape)
        sr = SizeResult(tuple(shape), budget.t_plan)
        warmed = False
        for r in range(repeats):
            mission, prior, rejected = make_mission(shape, seed, r)
            sr.rejected += rejected
            if not warmed:  # one untimed solve per size: imports, allocator, caches
                time_exact(mission)
                warmed = True
            te, plan = time_exact(mission)
            sr.exact_s.append(te)
            steps, status = time_scmp_steps(mission, prior)
            sr.step_s.extend(steps)
            sr.episodes[status] = sr.episodes.get(status, 0) + 1
            if sr.any_capped:
                sr.heap_skipped += 1  # capped once: the others would hit the same cap
                log(f"  {size_name(shape)} #{r + 1}: exact {te * 1e3:.2f} ms, "
                    f"SC-MP step median {_median_ms(steps)}, heap skipped (capped before)")
                continue
            th, res = time_heap(mission, cap)
            capped = isinstance(res, labelsetting.Capped)
            sr.heap_s.append(th)
            sr.heap_capped.append(capped)
            sr.ratios.append(th / te if te > 0 else math.inf)
            if not capped and isinstance(plan, Plan) != isinstance(res, Plan):
                sr.mismatches += 1
            elif isinstance(plan, Plan) and isinstance(res, Plan) and not math.isclose(
                    plan.objective, res.objective, rel_tol=1e-9, abs_tol=1e-12):
                sr.mismatches += 1
            log(f"  {size_name(shape)} #{r + 1}: exact {te * 1e3:.2f} ms, "
                f"SC-MP step median {_median_ms(steps)}, heap "
                f"{'> ' if capped else ''}{_fmt_s(th)}")
        results.append(sr)
    log(f"  throughput: {episodes} episodes on {jobs} worker(s) ...")
    thr = episodes_per_minute(episodes, jobs, seed) if episodes > 0 else None
    if thr is not None and jobs > 1:
        # A one-worker reference on a share of the episodes, to show how the pool scales.
        n1 = max(1, episodes // (2 * jobs))
        log(f"  throughput reference: {n1} episodes on 1 worker ...")
        thr["serial"] = episodes_per_minute(n1, 1, seed)
        thr["cpu_scaling"] = cpu_scaling(jobs)
    return dict(started=started, total_s=time.perf_counter() - t_all, sizes=results,
                load=(load_start, load_average()),
                throughput=thr, settings=dict(repeats=repeats, cap=cap, episodes=episodes,
                                              jobs=jobs, seed=seed))


def _median_ms(xs) -> str:
    return f"{statistics.median(xs) * 1e3:.2f} ms" if xs else "n/a"


# ----------------------------------------------------------------------------- reporting


def _fmt_ratio(r: float) -> str:
    return f"{r:.1f}x" if r < 10 else f"{r:,.0f}x"


def _fmt_s(x: float) -> str:
    if x < 1e-3:
        return f"{x * 1e6:.0f} us"
    if x < 1.0:
        return f"{x * 1e3:.2f} ms"
    return f"{x:.2f} s"


def _row(sr: SizeResult, cap: float) -> list[str]:
    ex = statistics.median(sr.exact_s)
    step = _fmt_s(statistics.median(sr.step_s)) if sr.step_s else "n/a"
    p90 = _fmt_s(float(np.percentile(sr.step_s, 90))) if sr.step_s else "n/a"
    if sr.any_capped:
        heap = f"> {_fmt_s(cap)}"
        ratio = f">= {_fmt_ratio(cap / ex)}" if ex > 0 else "inf"
    else:
        heap = _fmt_s(statistics.median(sr.heap_s))
        ratio = _fmt_ratio(statistics.median(sr.ratios))
    reached = sr.episodes.get("reached", 0)
    n_ep = sum(sr.episodes.values())
    return [size_name(sr.shape), f"{sr.t_plan:.1f}", _fmt_s(ex),
            f"{step} ({p90}, {len(sr.step_s)})", heap, ratio, f"{reached}/{n_ep}"]


HEADERS = ["grid", "T_plan", "exact (8)", "SC-MP step median (p90, n steps)", "heap baseline",
           "heap/exact", "episodes reached"]


def goals(res: dict) -> list[tuple[str, str, str]]:
    """(goal, figure, PASS/MISS/n.a.) rows."""
    out = []
    by_shape = {sr.shape: sr for sr in res["sizes"]}
    sr = by_shape.get(GOAL_EXACT_SHAPE)
    if sr is not None:
        ex = statistics.median(sr.exact_s)
        out.append((f"exact (8) on {size_name(GOAL_EXACT_SHAPE)} <= {GOAL_EXACT_S} s", _fmt_s(ex),
                    "PASS" if ex <= GOAL_EXACT_S else "MISS"))
    else:
        out.append((f"exact (8) on {size_name(GOAL_EXACT_SHAPE)} <= {GOAL_EXACT_S} s",
                    "not measured", "n/a"))
    for sr in res["sizes"]:
        if sr.step_s:
            st = statistics.median(sr.step_s)
            out.append((f"SC-MP step median <= {GOAL_STEP_S * 1e3:.0f} ms ({size_name(sr.shape)})",
                        _fmt_s(st), "PASS" if st <= GOAL_STEP_S else "MISS"))
    thr = res.get("throughput")
    label = f">= {GOAL_EPISODES_PER_MIN:.0f} grid episodes/min on the {GOAL_CORES}-core machine"
    if thr is None:
        out.append((label, "not measured", "n/a"))
    else:
        fig = f"{thr['per_min']:,.0f}/min on {thr['jobs']} worker(s)"
        verdict = "PASS" if thr["per_min"] >= GOAL_EPISODES_PER_MIN else "MISS"
        mi = machine_info()
        if mi["usable"] != GOAL_CORES or thr["jobs"] != GOAL_CORES:
            verdict += f" (measured with {thr['jobs']} workers on {mi['usable']} usable cores)"
        out.append((label, fig, verdict))
    return out


def _table(headers: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]
    fmt = "  ".join("{:<%d}" % w for w in widths)
    lines = [fmt.format(*headers), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*r) for r in rows]
    return "\n".join(lines)


def render_text(res: dict) -> str:
    cap = res["settings"]["cap"]
    rows = [_row(sr, cap) for sr in res["sizes"]]
    out = [_table(HEADERS, rows, markdown=False)]
    thr = res.get("throughput")
    if thr:
        out.append(f"\nthroughput: {thr['episodes']} SC-MP episodes on {size_name(thr['shape'])} in "
                   f"{thr['wall_s']:.2f} s with {thr['jobs']} worker(s): {thr['per_min']:,.0f} episodes/min "
                   f"(world generation included); statuses {thr['statuses']}")
        if thr.get("serial"):
            one = thr["serial"]
            out.append(f"  1-worker reference: {one['episodes']} episodes, {one['per_min']:,.0f} episodes/min; "
                       f"speed-up with {thr['jobs']} workers {thr['per_min'] / one['per_min']:.2f}x "
                       f"(pure-Python CPU loop: {thr['cpu_scaling']:.2f} of {thr['jobs']} cores' worth)")
    mism = sum(sr.mismatches for sr in res["sizes"])
    out.append(f"heap objective == exact objective on every uncapped world: {'yes' if mism == 0 else f'NO ({mism} mismatches)'}")
    out.append("\ngoals:")
    out.append(_table(["goal", "measured", "verdict"], [list(g) for g in goals(res)], markdown=False))
    return "\n".join(out)


def markdown_lines(res: dict, machine: dict | None = None) -> list[str]:
    """The '## Planner' section of BENCHMARKS.md as lines, from the BEGIN marker up to (not
    including) the END marker, as :func:`scmp_sim.bench.report.emit_section` takes them."""
    m = machine or machine_info()
    s = res["settings"]
    cap = s["cap"]
    rows = [_row(sr, cap) for sr in res["sizes"]]
    thr = res.get("throughput")
    mism = sum(sr.mismatches for sr in res["sizes"])
    rejected = sum(sr.rejected for sr in res["sizes"])
    lines = section_intro(SECTION, TITLE, "scmp-sim bench planner", "scmp_sim/bench/planner.py") + [
        "### Machine",
        "",
        f"- CPU: {m['cpu']}, {m['cores']} logical cores ({m['usable']} usable by this process)",
        f"- RAM: {m['ram']}",
        f"- {m['os']}, Python {m['python']}, numpy {m['numpy']}",
        f"- date: {res['started'].strftime('%Y-%m-%d %H:%M UTC')}, commit {m['commit']} "
        "(the working tree may have had uncommitted changes)",
        f"- total benchmark wall time: {res['total_s']:.0f} s; load average (1/5/15 min) "
        f"{format_load(res.get('load', (None, None))[0])} at the start, "
        f"{format_load(res.get('load', (None, None))[1])} at the end (other work on the machine "
        "skews the figures; the benchmark itself keeps about one core busy, all of them in (d))",
        "",
        "### Settings",
        "",
        f"- worlds: `planner.generate.random_world`, obstacle density {OBSTACLE_DENSITY}, private density "
        f"{PRIVATE_DENSITY}, start (0, 0, 0), goal the opposite corner; T_plan = {BUDGET_FACTOR} x D "
        f"(D the Manhattan distance), i.e. `TimeBudget(t_b={BUDGET_FACTOR}*D/{1 + DELTA}, delta={DELTA})`; "
        f"draws whose goal is unreachable within T_plan are redrawn (rejected draws: {rejected}). Camera: the default "
        "modes (nominal ws 0.5, privacy ws 1.0).",
        f"- {s['repeats']} seeded worlds per size (seed {s['seed']}); each figure is the median over "
        "them; (a), (b), (c) use the same worlds.",
        "- (a) **exact (8)**: `planner.online.solve_full(..., with_camera=True)` from the start, every "
        "region known; the cost field (`Knowledge.cost_best`) is built before timing, so the figure "
        "is the time-layered DP solver alone. One untimed warm-up solve per size.",
        f"- (b) **SC-MP step**: `SCMP.start()` then every `SCMP.step()` of a grid episode "
        f"(`planner.episode.run_episode`, view radius {VIEW_RADIUS:g}, exploration rate "
        f"{EXPLORATION_RATE}); the median over all the steps of all the episodes, with the 90th percentile and the "
        "number of steps in brackets.",
        f"- (c) **heap baseline**: `planner.labelsetting.solve`, a pure-Python label-setting search "
        "over (cell, steps) states with a binary heap, on the (8) problem of (a), capped at "
        f"{cap:g} s of wall time. Its objective is checked against (a) on every world. When a run "
        "hits the cap the figure is '> cap', the ratio a lower bound (cap / exact), and the "
        "remaining repeats of that size are skipped. It stops as soon as no label left in the heap "
        "can beat the best goal label found (phi >= 1 times its PR), a standard bound; a variant "
        "that settles every (cell, step) label before stopping did not finish within 60 s on "
        "100x100x10 when the project was planned.",
        f"- (d) **throughput**: {s['episodes']} SC-MP grid episodes on "
        f"{size_name(THROUGHPUT_SHAPE)}, {s['jobs']} worker processes "
        "(`concurrent.futures.ProcessPoolExecutor`, each task flying a chunk of episodes); "
        "**world generation, prior mask and ground-truth fields are included** in the per-episode "
        "work, and the wall time includes starting the pool.",
        "",
        "### Results",
        "",
        _table(HEADERS, rows, markdown=True),
        "",
        f"Heap baseline objective equal to the exact solver's on every uncapped world: "
        f"{'yes' if mism == 0 else f'**NO** ({mism} mismatches)'}.",
        "",
    ]
    if thr:
        lines += [
            f"Throughput: {thr['episodes']} episodes on {size_name(thr['shape'])} in "
            f"{thr['wall_s']:.2f} s with {thr['jobs']} worker(s) ({thr['chunks']} chunks): "
            f"**{thr['per_min']:,.0f} grid episodes per minute**; episode statuses {thr['statuses']}.",
            "",
        ]
        if thr.get("serial"):
            one = thr["serial"]
            lines += [
                f"One-worker reference (same code, {one['episodes']} episodes, no pool): "
                f"{one['per_min']:,.0f} episodes per minute, so {thr['jobs']} workers give a "
                f"{thr['per_min'] / one['per_min']:.2f}x speed-up on this machine. For comparison, a "
                f"pure-Python CPU loop run in {thr['jobs']} processes at once gets "
                f"{thr['cpu_scaling']:.2f} cores' worth of work (ideal {thr['jobs']}): the speed-up is "
                "bounded by how much parallel CPU the machine really provides.",
                "",
            ]
    lines += [
        "### Goals",
        "",
        _table(["goal", "measured", "verdict"], [list(g) for g in goals(res)], markdown=True),
        "",
    ]
    return lines


def render_markdown(res: dict, machine: dict | None = None) -> str:
    """The '## Planner' section of BENCHMARKS.md, markers included."""
    return "\n".join(markdown_lines(res, machine) + [f"<!-- END {SECTION} -->"]) + "\n"


# ----------------------------------------------------------------------------- command


def settings(args) -> tuple[list[tuple[int, int, int]], int, float, int, int]:
    """(sizes, repeats, cap s, episodes, jobs) from the parsed options: each one given, else the
    preset's (:data:`QUICK` with ``--quick``, else :data:`FULL`); UserError for a bad value."""
    preset = QUICK if args.quick else FULL
    cpus = os.cpu_count() or 1
    sizes = parse_sizes(args.sizes if args.sizes is not None else preset.sizes)
    repeats = args.repeats if args.repeats is not None else preset.repeats
    cap = args.cap if args.cap is not None else preset.cap
    episodes = args.episodes if args.episodes is not None else preset.episodes
    jobs = args.jobs if args.jobs is not None else (min(preset.jobs, cpus) if preset.jobs else cpus)
    if repeats < 1:
        raise UserError(f"--repeats must be >= 1, got {repeats}")
    if not (cap > 0) or not math.isfinite(cap):
        raise UserError(f"--cap must be a positive number of seconds, got {cap}")
    if episodes < 0:
        raise UserError(f"--episodes must be >= 0, got {episodes}")
    if jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {jobs}")
    return sizes, repeats, cap, episodes, jobs


def run(args) -> int:
    """``scmp-sim bench planner``: options sizes, repeats, cap, episodes, jobs, seed, quick, out."""
    sizes, repeats, cap, episodes, jobs = settings(args)
    if args.out != "-":
        parent = Path(args.out).resolve().parent
        if not parent.is_dir():
            raise UserError(f"--out: directory {parent} does not exist")
    log(f"bench planner: sizes {', '.join(size_name(s) for s in sizes)}, {repeats} repeats, "
        f"heap cap {cap:g} s, {episodes} episodes on {jobs} worker(s)")
    res = bench_planner(sizes, repeats, cap, episodes, jobs, seed=args.seed, log=log)
    emit_section(args.out, SECTION, TITLE, markdown_lines(res), screen=render_text(res))
    return 0
