"""Grid-level evaluation of the paper's Section V.B: ``scmp-sim experiment table1|table2|fig3``.

Every experiment is a list of *conditions* (lambda_o, lambda_p, T_b, delta, R, ER). Worlds are
drawn per (lambda_o, lambda_p, T_b, delta) group and world index from
``SeedSequence([seed, group, index])``, so the same worlds are flown under every R and ER of a
group and by every planner (paired comparison), and any run is reproducible from ``--seed``.
The prior map (ER) of world i is drawn from ``SeedSequence([seed, group, index, ER*1000])``.

Outputs (``--out DIR``, default ``out/<experiment>``): ``episodes.csv`` (one row per planner,
world and condition), ``summary.csv`` and ``summary.json`` (means with 95% confidence
intervals, normal approximation mean +- 1.96 s / sqrt(n)), and for fig3 ``fig3.png``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from planner.episode import GroundTruth, run_episode
from planner.exact import phi
from planner.generate import prior_mask, random_world
from planner.model import TimeBudget
from planner.online import Mission, make_planner

DEFAULT_PLANNERS = ("SC", "PP", "SC-MP", "EXACT")

#: Metrics aggregated per condition and planner (names as in planner.episode.EpisodeResult).
METRICS = ("risk", "objective", "steps", "intrusion_rate", "exposure_rate", "reconfiguration_rate",
           "replanning_rate", "replan_attempt_rate", "plan_time_mean_s",
           "reached", "infeasible", "collision", "timeout")


@dataclass(frozen=True)
class Condition:
    lambda_o: float
    lambda_p: float
    t_b: float
    delta: float
    view_radius: float
    exploration_rate: float
    shape: tuple[int, int, int] = (10, 10, 10)

    @property
    def group(self) -> tuple:
        return (self.lambda_o, self.lambda_p, self.t_b, self.delta, self.shape)


def _group_id(group: tuple) -> int:
    """A stable integer for a world group (seeds must not depend on Python's hash salt)."""
    lo, lp, tb, de, shape = group
    return (int(round(lo * 1000)) * 1_000_003 + int(round(lp * 1000)) * 10_007
            + int(round(tb * 100)) * 101 + int(round(de * 1000)) + 7919 * int(np.prod(shape)))


def table1_conditions() -> list[Condition]:
    return [Condition(0.3, 0.1, 32, 0.125, r, er) for r in (1, 2, 3) for er in (0.3, 0.7)]


def table2_conditions() -> list[Condition]:
    return [Condition(0.2, 0.1, tb, 0.125, 3, 0.5) for tb in (30, 36)]


#: Fig. 3 panels: (lambda_o, lambda_p) settings, as in the authors' public code (4 maps).
FIG3_PANELS = ((0.1, 0.05), (0.1, 0.1), (0.1, 0.15), (0.2, 0.1))
FIG3_R = (1, 2, 3)
FIG3_ER = (0.3, 0.5, 0.7)


def fig3_conditions() -> list[Condition]:
    return [Condition(lo, lp, 32, 0.125, r, er) for lo, lp in FIG3_PANELS for r in FIG3_R for er in FIG3_ER]


EXPERIMENTS = {"table1": table1_conditions, "table2": table2_conditions, "fig3": fig3_conditions}


def run_world(seed: int, group: tuple, index: int, conditions: list[Condition],
              planners: tuple[str, ...]) -> list[dict]:
    """Fly every planner under every condition of one group on world ``index``. One task."""
    lo, lp, tb, de, shape = group
    budget = TimeBudget(tb, de)
    rng = np.random.default_rng(np.random.SeedSequence([seed, _group_id(group), index]))
    draw = random_world(rng, shape, lo, lp, max_moves=int(math.floor(budget.t_plan + 1e-9)))
    mission = Mission(draw.world, budget)
    truth = GroundTruth(mission)
    rows = []
    for c in conditions:
        prng = np.random.default_rng(
            np.random.SeedSequence([seed, _group_id(group), index, int(round(c.exploration_rate * 1000))]))
        prior = prior_mask(prng, draw.world.n_regions, c.exploration_rate)
        for name in planners:
            r = run_episode(mission, make_planner(name), prior, c.view_radius, truth)
            row = {**{k: v for k, v in asdict(c).items() if k != "shape"}, "world": index,
                   "rejected_draws": draw.rejected, **r.metrics()}
            row["objective"] = (phi(r.steps, budget.t_b, budget.t_plan, budget.eta) * r.risk
                                if r.reached else math.nan)
            for s in ("reached", "infeasible", "collision", "timeout"):
                row[s] = float(r.status == s)
            rows.append(row)
    return rows


def _ci(values: np.ndarray) -> tuple[float, float, int]:
    v = values[np.isfinite(values)]
    n = len(v)
    if n == 0:
        return math.nan, math.nan, 0
    m = float(v.mean())
    half = 1.96 * float(v.std(ddof=1)) / math.sqrt(n) if n > 1 else math.nan
    return m, half, n


def summarise(rows: list[dict]) -> list[dict]:
    """Per (condition, planner): mean, 95% CI half-width and n of every metric."""
    keys = ("lambda_o", "lambda_p", "t_b", "delta", "view_radius", "exploration_rate", "planner")
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for k, rs in groups.items():
        s = dict(zip(keys, k))
        s["worlds"] = len(rs)
        for m in METRICS:
            mean, half, n = _ci(np.array([float(r[m]) for r in rs], dtype=np.float64))
            s[m] = mean
            s[m + "_ci95"] = half
            s[m + "_n"] = n
        out.append(s)
    return out


def paper_tables() -> dict:
    return json.loads(resources.files("scmp_sim").joinpath("data/paper_tables.json").read_text())


def _pct(mean: float, half: float) -> str:
    if not math.isfinite(mean):
        return "n/a"
    return f"{100 * mean:5.1f}±{100 * half:3.1f}" if math.isfinite(half) else f"{100 * mean:5.1f}"


def _find(summary: list[dict], planner: str, **cond) -> dict | None:
    for s in summary:
        if s["planner"] == planner and all(math.isclose(s[k], v) for k, v in cond.items()):
            return s
    return None


def format_table1(summary: list[dict], planners: tuple[str, ...]) -> str:
    paper = paper_tables()["table1"]
    cols = paper["columns"]
    head = "Table I: probability of privacy intrusion (%), lambda_o=0.3 lambda_p=0.1 T_b=32 delta=0.125\n"
    head += "ours: mean ± 95% CI over worlds; paper: Luo et al. Table I\n"
    hdr = f"{'strategy':<12}" + "".join(f"{f'R={r} ER={er}':>22}" for r, er in cols)
    lines = [head, hdr, f"{'':<12}" + "".join(f"{'ours':>13}{'paper':>9}" for _ in cols)]
    for p in planners:
        cells = []
        for ci, (r, er) in enumerate(cols):
            s = _find(summary, p, view_radius=r, exploration_rate=er)
            ours = _pct(s["intrusion_rate"], s["intrusion_rate_ci95"]) if s else "n/a"
            pv = paper["rows"].get(p)
            cells.append(f"{ours:>13}{(f'{pv[ci]:.1f}' if pv else '/'):>9}")
        lines.append(f"{p:<12}" + "".join(cells))
    lines.append(_extra(summary, planners, [dict(view_radius=r, exploration_rate=er) for r, er in cols],
                        [f"R={r} ER={er}" for r, er in cols]))
    return "\n".join(lines)


def format_table2(summary: list[dict], planners: tuple[str, ...]) -> str:
    paper = paper_tables()["table2"]
    tbs = paper["columns"]
    lines = ["Table II: probability of camera configuration / trajectory replanning (%),",
             "lambda_o=0.2 lambda_p=0.1 R=3 ER=0.5; ours: mean ± 95% CI; paper: Luo et al. Table II", ""]
    hdr = f"{'strategy':<12}" + "".join(f"{f'camera T_b={t}':>22}" for t in tbs) + "".join(
        f"{f'replanning T_b={t}':>22}" for t in tbs)
    lines += [hdr, f"{'':<12}" + f"{'ours':>13}{'paper':>9}" * (2 * len(tbs))]
    for p in planners:
        cells = []
        for metric, key in (("reconfiguration_rate", "reconfiguration_rate"), ("replanning_rate", "replanning_rate")):
            for ti, tb in enumerate(tbs):
                s = _find(summary, p, t_b=tb)
                ours = _pct(s[metric], s[metric + "_ci95"]) if s else "n/a"
                pv = paper[key].get(p)
                cells.append(f"{ours:>13}{(f'{pv[ti]:.1f}' if pv else '/'):>9}")
        lines.append(f"{p:<12}" + "".join(cells))
    lines.append(_extra(summary, planners, [dict(t_b=t) for t in tbs], [f"T_b={t}" for t in tbs]))
    return "\n".join(lines)


def _extra(summary: list[dict], planners: tuple[str, ...], conds: list[dict], labels: list[str]) -> str:
    """The other metrics per condition: PR, completion time, exposure, outcomes, planning time."""
    lines = ["", "Other metrics (mean ± 95% CI): PR = accumulated privacy risk (eq 2, true regions),",
             "time = completion steps, expo = exposure rate %, reach = share reached %,",
             "attempts = steps that solved a replanning problem %, ms = planning ms/step"]
    for cond, label in zip(conds, labels):
        lines.append(f"  {label}")
        for p in planners:
            s = _find(summary, p, **cond)
            if not s:
                continue
            lines.append(
                f"    {p:<12} PR {s['risk']:7.2f}±{s['risk_ci95']:5.2f}  time {s['steps']:5.2f}±{s['steps_ci95']:4.2f}"
                f"  expo {_pct(s['exposure_rate'], s['exposure_rate_ci95'])}  reach {100 * s['reached']:5.1f}"
                f"  attempts {_pct(s['replan_attempt_rate'], s['replan_attempt_rate_ci95'])}"
                f"  ms {1000 * s['plan_time_mean_s']:6.3f}")
    return "\n".join(lines)


def format_fig3(summary: list[dict], planners: tuple[str, ...]) -> str:
    lines = ["Fig. 3 data: PR and completion time (mean ± 95% CI), T_b=32 delta=0.125"]
    for lo, lp in FIG3_PANELS:
        lines.append(f"  lambda_o={lo} lambda_p={lp}")
        for er in FIG3_ER:
            for r in FIG3_R:
                parts = []
                for p in planners:
                    s = _find(summary, p, lambda_o=lo, lambda_p=lp, view_radius=r, exploration_rate=er)
                    if s:
                        parts.append(f"{p} PR {s['risk']:6.2f}±{s['risk_ci95']:4.2f} t {s['steps']:5.2f}")
                lines.append(f"    ER={er} R={r}: " + " | ".join(parts))
    return "\n".join(lines)


def plot_fig3(summary: list[dict], planners: tuple[str, ...], path: Path) -> None:
    """Fig. 3 layout: one column per (lambda_o, lambda_p); PR on top, completion time below;
    x = view radius R, one colour per method, one line style per ER."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"SC": "tab:orange", "PP": "tab:blue", "SC-MP": "tab:green", "EXACT": "tab:gray",
               "EXACT-NOCAM": "tab:purple"}
    styles = dict(zip(FIG3_ER, ("-", "--", ":")))
    n = len(FIG3_PANELS)
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 7.0), sharex=True, squeeze=False)
    for col, (lo, lp) in enumerate(FIG3_PANELS):
        for row, metric, ylabel in ((0, "risk", "privacy violation risk PR"), (1, "steps", "completion time (steps)")):
            ax = axes[row][col]
            for p in planners:
                for er in FIG3_ER:
                    pts = [_find(summary, p, lambda_o=lo, lambda_p=lp, view_radius=r, exploration_rate=er)
                           for r in FIG3_R]
                    if not all(pts):
                        continue
                    y = np.array([s[metric] for s in pts])
                    e = np.array([s[metric + "_ci95"] for s in pts])
                    ax.errorbar(FIG3_R, y, yerr=e, color=colours.get(p), linestyle=styles[er], marker="o",
                                markersize=3, capsize=2, label=f"{p} ER={er}")
            if row == 0:
                ax.set_title(f"({chr(97 + col)}) λo={lo}, λp={lp}")
            else:
                ax.set_xlabel("view radius R (cells)")
            if col == 0:
                ax.set_ylabel(ylabel)
            ax.set_xticks(FIG3_R)
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8, frameon=False)
    fig.suptitle("Mission completion time and privacy violation risk (10x10x10, T_b=32, δ=0.125)")
    fig.tight_layout(rect=(0, 0.08, 1, 0.96))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    with open(path, "w", newline="") as f:
        names = list(dict.fromkeys(k for r in rows for k in r))
        w = csv.DictWriter(f, fieldnames=names)
        w.writeheader()
        w.writerows(rows)


FORMATTERS = {"table1": format_table1, "table2": format_table2, "fig3": format_fig3}


def cmd_experiment(args) -> int:
    from .cli import UserError

    if args.sim:
        return cmd_experiment_sim(args)
    if args.worlds:
        raise UserError("--worlds needs --sim (the grid experiment draws random worlds)")
    if args.runs is None:
        args.runs = 200
    if args.runs < 1:
        raise UserError(f"--runs must be >= 1, got {args.runs}")
    jobs = args.jobs if args.jobs and args.jobs > 0 else (os.cpu_count() or 1)
    planners = tuple(p.strip().upper() for p in args.planners.split(",") if p.strip())
    for p in planners:
        make_planner(p)  # validates the name
    _check_executor_args(args)
    out = Path(args.out) if args.out else Path("out") / args.name
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create output folder {out}: {e.strerror}") from None
    conditions = EXPERIMENTS[args.name]()
    from .sweep_tasks import grid_tasks

    tasks = grid_tasks(conditions, args.runs, args.seed, planners)
    t0 = time.perf_counter()
    rows, rep, where = _sweep(args, tasks, out, jobs)
    wall = time.perf_counter() - t0
    summary = summarise(rows)
    _write_csv(out / "episodes.csv", rows)
    _write_csv(out / "summary.csv", summary)
    meta = {"experiment": args.name, "runs": args.runs, "seed": args.seed, "jobs": jobs, "executor": where,
            "planners": list(planners), "episodes": len(rows), "failed": rep.failed_episodes, "wall_s": wall,
            "results": str(out / RESULTS_FILE), "conditions": [asdict(c) for c in conditions]}
    (out / "summary.json").write_text(json.dumps({"meta": meta, "summary": summary}, indent=1, default=float))
    print(FORMATTERS[args.name](summary, planners))
    if args.name == "fig3":
        plot_fig3(summary, planners, out / "fig3.png")
        print(f"\nfigure: {out / 'fig3.png'}")
    ok = [r for r in rows if r["planner"] == planners[0]]
    rejected = sum(r["rejected_draws"] for r in ok) / max(1, len(conditions))
    ran = sum(len(t.episodes) for t in tasks) * rep.ran_tasks / max(1, len(tasks))
    print(f"\n{len(rows)} episodes ({ran:.0f} run now in {wall:.1f} s on {where}; {rep.skipped_tasks} of "
          f"{rep.total_tasks} worlds already in {out / RESULTS_FILE}); worlds redrawn for an unreachable goal: "
          f"{rejected:.0f}; results in {out}/")
    _print_failures(rep)
    return 0


RESULTS_FILE = "results.jsonl"


def _sweep(args, tasks, out: Path, jobs: int):
    """Run ``tasks`` on the chosen executor into ``out/results.jsonl`` (resuming it); returns the
    successful records of these tasks (in task order, without the bookkeeping keys), the sweep
    report and a description of the executor."""
    from .cli import UserError
    from .sweep import ExecutorError, ResultsFile, make_executor, run_sweep

    path = out / RESULTS_FILE
    if getattr(args, "fresh", False) and path.exists():
        path.unlink()
    try:
        ex = make_executor(args.executor, jobs, args.scheduler, args.dashboard)
    except ExecutorError as e:
        raise UserError(str(e)) from None
    try:
        where = ex.describe()
        with ResultsFile(path) as rf:
            rep = run_sweep(tasks, rf, ex, progress=not args.no_progress, retry_failed=args.retry_failed)
            ids = [e for t in tasks for e in t.episodes]
            recs = rf.records(ids)
    finally:
        ex.close()
    rows = [{k: v for k, v in r.items() if k not in ("episode", "status_record", "worker_loads")} for r in recs
            if r.get("status_record") == "ok"]
    return rows, rep, where


def _print_failures(rep) -> None:
    if rep.failed_episodes:
        print("failures: " + "; ".join(rep.lines()[1:]).strip(), file=sys.stderr)
        print(f"{rep.failed_episodes} episode(s) failed and are left out of the tables (rerun with "
              "--retry-failed to try them again)", file=sys.stderr)


def _check_executor_args(args) -> None:
    from .cli import UserError

    if args.executor not in ("local", "dask"):
        raise UserError(f"--executor must be local or dask, got {args.executor!r}")
    if args.scheduler and args.executor != "dask":
        raise UserError("--scheduler needs --executor dask")


def register(sub) -> None:
    p = sub.add_parser("experiment", help="grid-level evaluation of Section V.B (Tables I, II, Fig. 3)",
                       description="Run PP, SC, SC-MP and EXACT on the same seeded random worlds.")
    p.add_argument("name", choices=sorted(EXPERIMENTS), help="which table or figure to reproduce")
    p.add_argument("--runs", type=int, default=None,
                   help=f"worlds per condition (default 200; with --sim: prior-map seeds per world and condition, "
                        f"default {SIM_DEFAULT_RUNS})")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--jobs", type=int, default=0, help="worker processes (default: all cores)")
    p.add_argument("--planners", default=",".join(DEFAULT_PLANNERS),
                   help=f"comma-separated planners (default {','.join(DEFAULT_PLANNERS)}; also EXACT-NOCAM)")
    p.add_argument("--out", default=None, help="output folder (default out/<name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--sim", action="store_true",
                   help="fly the conditions in the full simulation (physics + camera + perception) on --worlds, "
                        "each mission beside its grid episode")
    p.add_argument("--worlds", default=None, help=f"--sim: comma-separated worlds (default {SIM_DEFAULT_WORLDS})")
    p.add_argument("--perception", default="oracle", help="--sim: oracle and/or yolo, comma-separated (default oracle)")
    p.add_argument("--coupling", default="on",
                   help="--sim: camera coupling on (the gimbal really moves), off (perception through the nominal "
                        "camera) or both (default on)")
    p.add_argument("--conditions", default=None,
                   help="--sim: R:ER pairs instead of the experiment's, e.g. 3:0.3,3:0.7")
    p.add_argument("--data-dir", default=None, help="--sim: data directory for real-city worlds")
    p.add_argument("--cache-dir", default=None, help="--sim: mesh cache")
    p.add_argument("--executor", default="local",
                   help="local (a process pool of --jobs workers, the default) or dask (dask.distributed)")
    p.add_argument("--scheduler", default=None,
                   help="--executor dask: an existing scheduler, e.g. tcp://host:8786 (default: a LocalCluster "
                        "of --jobs workers on 127.0.0.1)")
    p.add_argument("--dashboard", default=None,
                   help="--executor dask without --scheduler: serve the Dask dashboard at this address, e.g. "
                        "127.0.0.1:8787 (default: no dashboard)")
    p.add_argument("--retry-failed", action="store_true", help="run again the episodes recorded as failed")
    p.add_argument("--fresh", action="store_true",
                   help=f"start over: delete OUT/{RESULTS_FILE} first (default: resume it, skipping done episodes)")
    p.set_defaults(func=cmd_experiment)


# ----------------------------------------------------------------------------------- --sim

SIM_DEFAULT_WORLDS = "random-10"
SIM_DEFAULT_RUNS = 2
SIM_METRICS = ("risk", "steps", "intrusion_rate", "exposure_rate", "reconfiguration_rate", "replanning_rate",
               "reached")


def sim_conditions(name: str) -> list[tuple[float, float]]:
    """The distinct (R, ER) pairs of an experiment: what --sim varies on each listed world (the
    worlds' own grid, obstacles, regions and time budget replace the random draws)."""
    seen: list[tuple[float, float]] = []
    for c in EXPERIMENTS[name]():
        k = (float(c.view_radius), float(c.exploration_rate))
        if k not in seen:
            seen.append(k)
    return seen


def sim_task(world: str, data_dir: str | None, cache_dir: str | None, run_seed: int, view_radius: float,
             er: float, planner: str, perception: str, coupled: bool, control_hz: int) -> list[dict]:
    """One SIL mission and, on the same world and prior map, its grid episode (two rows)."""
    from .events import EventBus
    from .mission import MissionConfig, run_mission

    from .sweep_tasks import cached_perception, cached_vehicle, cached_world

    sc = cached_world(world, data_dir)
    n = sc.mission.world.n_regions
    prior = prior_mask(np.random.default_rng(run_seed), n, er)
    base = {"world": sc.name, "run_seed": run_seed, "view_radius": view_radius, "exploration_rate": er,
            "planner": make_planner(planner).name, "perception": perception, "camera_coupled": coupled}
    g = run_episode(sc.mission, make_planner(planner), prior, view_radius)
    rows = [{**base, "mode": "grid", "status": g.status, "risk": g.risk, "steps": g.steps,
             "intrusion_rate": g.intrusion_rate, "exposure_rate": g.exposure_rate,
             "reconfiguration_rate": g.reconfiguration_rate, "replanning_rate": g.replanning_rate,
             "reached": float(g.reached), "realtime_factor": math.nan, "regions_detected_in_flight": math.nan}]
    per = cached_perception(perception, sc, world, data_dir, view_radius)
    v = cached_vehicle(sc, world, data_dir, cache_dir, control_hz)
    try:
        res = run_mission(sc, v, per, planner, EventBus(), seed=run_seed, exploration_rate=er,
                          config=MissionConfig(couple_camera=coupled), perception_name=perception)
    finally:
        v.close()
    s = res.summary
    rows.append({**base, "mode": "sim", "status": "reached" if res.reached else s["status"], "risk": s["pr"],
                 "steps": s["steps"], "intrusion_rate": s["intrusion_rate"], "exposure_rate": s["exposure_rate"],
                 "reconfiguration_rate": s["reconfiguration_rate"], "replanning_rate": s["replanning_rate"],
                 "reached": float(res.reached), "realtime_factor": s["realtime_factor"],
                 "regions_detected_in_flight": s["regions_detected_in_flight"]})
    return rows


def summarise_sim(rows: list[dict]) -> list[dict]:
    keys = ("world", "view_radius", "exploration_rate", "planner", "perception", "camera_coupled", "mode")
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for k, rs in groups.items():
        d = dict(zip(keys, k))
        d["n"] = len(rs)
        for m in SIM_METRICS:
            vals = np.array([r[m] for r in rs if r["reached"] or m == "reached"], dtype=float)
            mean, half, _ = _ci(vals) if len(vals) else (math.nan, math.nan, 0)
            d[m] = mean
            d[m + "_ci"] = half
        rt = [r["realtime_factor"] for r in rs if r["mode"] == "sim"]
        d["realtime_factor"] = float(np.mean(rt)) if rt else math.nan
        out.append(d)
    return out


def format_sim(summary: list[dict]) -> str:
    by = {}
    for s in summary:
        by.setdefault(tuple(s[k] for k in ("world", "view_radius", "exploration_rate", "planner", "perception",
                                           "camera_coupled")), {})[s["mode"]] = s
    head = ["world", "R", "ER", "planner", "perception", "camera", "n", "reached grid/sim", "PR grid", "PR sim",
            "intrusion grid", "intrusion sim", "exposure grid", "exposure sim", "steps grid/sim", "RTF"]
    lines = []
    for k, d in by.items():
        g, s = d.get("grid", {}), d.get("sim", {})
        lines.append([k[0], f"{k[1]:g}", f"{k[2]:g}", k[3], k[4], "coupled" if k[5] else "nominal", str(s.get("n", 0)),
                      f"{g.get('reached', math.nan):.2f}/{s.get('reached', math.nan):.2f}",
                      f"{g.get('risk', math.nan):.2f}", f"{s.get('risk', math.nan):.2f}",
                      f"{100 * g.get('intrusion_rate', math.nan):.1f}%", f"{100 * s.get('intrusion_rate', math.nan):.1f}%",
                      f"{100 * g.get('exposure_rate', math.nan):.1f}%", f"{100 * s.get('exposure_rate', math.nan):.1f}%",
                      f"{g.get('steps', math.nan):.1f}/{s.get('steps', math.nan):.1f}",
                      f"{s.get('realtime_factor', math.nan):.1f}x"])
    widths = [max(len(h), *(len(r[i]) for r in lines)) if lines else len(h) for i, h in enumerate(head)]
    fmt = "  ".join("{:<%d}" % w for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in lines])


def cmd_experiment_sim(args) -> int:
    """``scmp-sim experiment NAME --sim``: the experiment's (R, ER) conditions flown in the full
    simulation on each world of --worlds, each mission paired with its grid episode (same world,
    same prior map), so the grid model's figures can be checked against physics + perception."""
    from .cli import UserError
    from .run_cmd import PERCEPTIONS, load_world

    runs = args.runs if args.runs is not None else SIM_DEFAULT_RUNS
    if runs < 1:
        raise UserError(f"--runs must be >= 1, got {runs}")
    worlds = [w.strip() for w in (args.worlds or SIM_DEFAULT_WORLDS).split(",") if w.strip()]
    if not worlds:
        raise UserError("--worlds: no world given")
    perceptions = [p.strip().lower() for p in args.perception.split(",") if p.strip()]
    for p in perceptions:
        if p not in PERCEPTIONS:
            raise UserError(f"--perception: {p!r} is not one of {', '.join(PERCEPTIONS)}")
    coupling = {"on": [True], "off": [False], "both": [True, False]}.get(args.coupling)
    if coupling is None:
        raise UserError(f"--coupling must be on, off or both, got {args.coupling!r}")
    planners = tuple(p.strip().upper() for p in args.planners.split(",") if p.strip())
    for p in planners:
        make_planner(p)
    for w in worlds:
        sc = load_world(w, args.data_dir)        # fails fast, one line, before anything flies
        if sc.city is None:
            raise UserError(f"--worlds: {w} is a pure grid world with no city to fly in")
    out = Path(args.out) if args.out else Path("out") / f"{args.name}-sim"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create output folder {out}: {e.strerror}") from None
    conds = sim_conditions(args.name)
    if args.conditions:
        try:
            conds = [(float(a), float(b)) for a, b in (c.split(":") for c in args.conditions.split(",") if c.strip())]
        except ValueError:
            raise UserError(f"--conditions must be R:ER pairs such as 3:0.3,3:0.7, got {args.conditions!r}") from None
        for r, e in conds:
            if r < 0 or not 0 <= e <= 1:
                raise UserError(f"--conditions: R must be >= 0 and ER in [0, 1], got {r:g}:{e:g}")
    from .sweep_tasks import sim_tasks

    _check_executor_args(args)
    tasks = sim_tasks([(w, args.data_dir, args.cache_dir, args.seed * 1000 + i, r, er, p, per, cp, 240)
                       for w in worlds for (r, er) in conds for i in range(runs) for per in perceptions
                       for cp in coupling for p in planners
                       if not (per == "oracle" and cp is False and True in coupling)])  # the oracle ignores the camera
    jobs = args.jobs if args.jobs and args.jobs > 0 else 1
    t0 = time.perf_counter()
    rows, rep, where = _sweep(args, tasks, out, jobs)
    wall = time.perf_counter() - t0
    rows.sort(key=lambda r: (r["world"], r["view_radius"], r["exploration_rate"], r["planner"], r["perception"],
                             not r["camera_coupled"], r["run_seed"], r["mode"]))
    summary = summarise_sim(rows)
    _write_csv(out / "episodes.csv", rows)
    _write_csv(out / "summary.csv", summary)
    meta = {"experiment": args.name, "mode": "sim", "worlds": worlds, "runs": runs, "seed": args.seed,
            "planners": list(planners), "perception": perceptions, "coupling": args.coupling,
            "missions": len(tasks), "failed": rep.failed_episodes, "executor": where, "wall_s": wall, "conditions": [{"view_radius": r, "exploration_rate": e}
                                                                   for r, e in conds]}
    (out / "summary.json").write_text(json.dumps({"meta": meta, "summary": summary}, indent=1, default=float))
    print(format_sim(summary))
    print(f"\n{len(tasks)} SIL missions, each with its grid episode ({rep.ran_tasks} run now in {wall:.1f} s on "
          f"{where}, {rep.skipped_tasks} already in {out / RESULTS_FILE}); results in {out}/ (PR, intrusion, "
          "exposure and steps are means over reached runs)")
    _print_failures(rep)
    return 0
