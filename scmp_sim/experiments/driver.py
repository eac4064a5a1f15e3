"""The sweep driver: an experiment's tasks run on an executor, then its files and tables.

The driver is the one process that owns an experiment's output folder (the word of
:mod:`scmp_sim.experiments.sweep`: "a driver killed at any point ... loses at most the tasks in
flight"). For both experiments it does the same four things, here once:
1. run the tasks on the chosen executor into ``OUT/results.jsonl``, resuming it
   (:func:`run_tasks`; ``fresh`` deletes it first);
2. summarise the successful records of these tasks and write ``episodes.csv`` (one row per
   episode), ``summary.csv`` and ``summary.json`` (``meta`` + ``summary``) (:func:`write_results`);
3. format the table (and for fig3 draw ``fig3.png``);
4. count the failures (:func:`failure_lines`: the tables leave failed episodes out).

:func:`grid_experiment` is ``scmp-sim experiment table1|table2|fig3``, :func:`sim_experiment`
the same with ``--sim``, :func:`city_experiment` ``scmp-sim experiment city [--sim K]``. They
return what to print (:class:`ExperimentOutput`); printing is the
command line's.

Imports: :mod:`scmp_sim.errors`, :mod:`scmp_sim.command_defaults`, :mod:`scmp_sim.sensing.factory`
(the perception registry), :mod:`scmp_sim.experiments` (sweep, conditions, grid, city, workers,
simulated, tables, tasks).
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from planner.choices import Choices
from scmp_sim.command_defaults import CITY_SIM_PLANNERS
from scmp_sim.errors import UserError
from scmp_sim.sensing.factory import PERCEPTIONS
from scmp_sim.experiments.city import (draw_pairs, exploration_rate, format_city,
                                       format_city_sim, level_names, summarise_city)
from scmp_sim.experiments.conditions import COUPLINGS, EXPERIMENTS, SIM_CONTROL_HZ
from scmp_sim.experiments.grid import summarise
from scmp_sim.experiments.sweep import ResultsFile, SweepReport, Task, make_executor, run_sweep
from scmp_sim.experiments.tables import (FORMATTERS, format_ablation, format_ablation_summary, format_gaps, format_sim,
                                         plot_fig3)
from scmp_sim.experiments.tasks import city_sim_tasks, city_tasks, grid_tasks, sim_tasks

#: The append-only results of a sweep, in the output folder; tables are computed from it alone.
RESULTS_FILE = "results.jsonl"
#: Bookkeeping keys of a results record that are not episode data.
_RECORD_KEYS = ("episode", "status_record", "worker_loads")


@dataclass(frozen=True)
class SweepOptions:
    """How to run a sweep's tasks: ``executor`` local (a process pool of ``jobs`` workers) or dask
    (``scheduler`` an existing one such as tcp://host:8786, else a LocalCluster of ``jobs``
    workers, ``dashboard`` its address); ``progress`` a bar on stderr; ``retry_failed`` runs the
    episodes recorded as failed again; ``fresh`` deletes the results file first."""

    executor: str = "local"
    jobs: int = 1
    scheduler: str | None = None
    dashboard: str | None = None
    progress: bool = True
    retry_failed: bool = False
    fresh: bool = False


@dataclass
class SweepOutcome:
    """The successful records of a sweep's tasks (task order, bookkeeping keys dropped), its
    report, the executor's description and the wall time (s) of the sweep."""

    rows: list[dict]
    report: SweepReport
    where: str
    wall_s: float


@dataclass
class ExperimentOutput:
    """What an experiment has to say: ``blocks`` for stdout (each printed as one ``print``) and
    ``failures`` for stderr (empty when every episode succeeded); its files are in ``out``."""

    out: Path
    blocks: list[str] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)


def prepare_out(out: Path) -> Path:
    """Create the output folder (a one-line UserError if it cannot be)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create output folder {out}: {e.strerror}") from None
    return out


def run_tasks(tasks: list[Task], out: Path, opts: SweepOptions, keep_ids: bool = False) -> SweepOutcome:
    """Run ``tasks`` on the chosen executor into ``out/results.jsonl`` (resuming it: tasks whose
    episodes are all there are skipped); ``keep_ids``: the rows keep their ``episode`` id."""
    path = out / RESULTS_FILE
    if opts.fresh and path.exists():
        path.unlink()
    t0 = time.perf_counter()
    ex = make_executor(opts.executor, opts.jobs, opts.scheduler, opts.dashboard)
    try:
        where = ex.describe()
        with ResultsFile(path) as rf:
            rep = run_sweep(tasks, rf, ex, progress=opts.progress, retry_failed=opts.retry_failed)
            recs = rf.records([e for t in tasks for e in t.episodes])
    finally:
        ex.close()
    drop = _RECORD_KEYS[1:] if keep_ids else _RECORD_KEYS
    rows = [{k: v for k, v in r.items() if k not in drop} for r in recs if r.get("status_record") == "ok"]
    return SweepOutcome(rows, rep, where, time.perf_counter() - t0)


def write_csv(path: Path, rows: list[dict]) -> None:
    """Rows as CSV, columns in first-seen order; nothing is written for no rows."""
    if not rows:
        return
    with open(path, "w", newline="") as f:
        names = list(dict.fromkeys(k for r in rows for k in r))
        w = csv.DictWriter(f, fieldnames=names)
        w.writeheader()
        w.writerows(rows)


def write_results(out: Path, rows: list[dict], summary: list[dict], meta: dict) -> None:
    """``episodes.csv``, ``summary.csv`` and ``summary.json`` ({"meta", "summary"})."""
    write_csv(out / "episodes.csv", rows)
    write_csv(out / "summary.csv", summary)
    (out / "summary.json").write_text(json.dumps({"meta": meta, "summary": summary}, indent=1, default=float))


def failure_lines(rep: SweepReport) -> list[str]:
    """The stderr lines about failed episodes (none when all succeeded)."""
    if not rep.failed_episodes:
        return []
    return ["failures: " + "; ".join(rep.lines()[1:]).strip(),
            f"{rep.failed_episodes} episode(s) failed and are left out of the tables (rerun with "
            "--retry-failed to try them again)"]


def grid_experiment(name: str, runs: int, seed: int, planners: tuple[str, ...], out: Path,
                    opts: SweepOptions, choices: Choices | None = None, label: str | None = None) -> ExperimentOutput:
    """The grid experiment ``name`` (table1, table2, fig3): ``runs`` seeded random worlds per
    condition group, every planner on each; writes OUT's files and returns the table.
    ``choices``: the evaluation's (``planner.choices``; default the paper's), ``label`` the
    profile's name as the table prints it (None: the paper's, printed as it always was)."""
    prepare_out(out)
    ch = choices or Choices()
    conditions = EXPERIMENTS[name]()
    tasks = grid_tasks(conditions, runs, seed, planners, ch)
    sw = run_tasks(tasks, out, opts)
    rows, rep = sw.rows, sw.report
    summary = summarise(rows)
    meta = {"experiment": name, "runs": runs, "seed": seed, "jobs": opts.jobs, "executor": sw.where,
            "planners": list(planners), "episodes": len(rows), "failed": rep.failed_episodes, "wall_s": sw.wall_s,
            "results": str(out / RESULTS_FILE), "conditions": [asdict(c) for c in conditions],
            "profile": label or "paper", "choices": ch.changed()}
    write_results(out, rows, summary, meta)
    res = ExperimentOutput(out, [FORMATTERS[name](summary, planners, ch, label)], failure_lines(rep))
    if name == "fig3":
        plot_fig3(summary, planners, out / "fig3.png", label)
        res.blocks.append(f"\nfigure: {out / 'fig3.png'}")
    ok = [r for r in rows if r["planner"] == planners[0]]
    rejected = sum(r["rejected_draws"] for r in ok) / max(1, len(conditions))
    ran = sum(len(t.episodes) for t in tasks) * rep.ran_tasks / max(1, len(tasks))
    res.blocks.append(
        f"\n{len(rows)} episodes ({ran:.0f} run now in {sw.wall_s:.1f} s on {sw.where}; {rep.skipped_tasks} of "
        f"{rep.total_tasks} worlds already in {out / RESULTS_FILE}); worlds redrawn for an unreachable goal: "
        f"{rejected:.0f}; results in {out}/")
    return res


def ablation_variants(profiles: dict[str, Choices], maps: int = 5) -> list[tuple[str, Choices]]:
    """The ablation's variants: the paper, the authors' code (paper-code) on seeded worlds and on
    one fixed world (worlds 0..maps-1, one per variant), the paper with each choice of
    paper-code switched on alone (objective both ways: the code has two per-step versions), and
    paper-code with each of its choices switched back to the paper's (``paper-code without K``)."""
    paper, code = profiles["paper"], profiles["paper-code"]
    out = [("paper", paper), ("paper-code", code)]
    out += [(f"paper-code, world {k} only", replace(code, fixed_map=k)) for k in range(maps)]
    out.append(("paper-code, objective=per-step", replace(code, objective="per-step")))
    alone = dict(code.changed())
    alone["fixed_map"] = "0"
    for k in sorted(alone):
        if k in ("replanning",):  # Table II's figure: nothing to change in Table I
            continue
        out.append((f"paper + {k}={alone[k]}", paper.with_settings({k: alone[k]})))
        if k == "objective":
            out.append(("paper + objective=per-step", paper.with_settings({k: "per-step"})))
    for k in sorted(code.changed()):
        if k != "replanning":
            out.append((f"paper-code without {k}", replace(code, **{k: getattr(paper, k)})))
    return out


def ablation_experiment(runs: int, seed: int, planners: tuple[str, ...], out: Path, opts: SweepOptions,
                        profiles: dict[str, Choices], maps: int = 5) -> ExperimentOutput:
    """``experiment ablation``: Table I's conditions under every variant of
    :func:`ablation_variants`, ``runs`` worlds (or prior maps, on a fixed world) per cell, in one
    sweep (variants that differ only in summary choices share their episodes); writes
    ``summary.csv`` with a ``variant`` column and returns the ablation table, and the per-cell
    gaps of paper-code."""
    prepare_out(out)
    conditions = EXPERIMENTS["table1"]()
    variants = ablation_variants(profiles, maps)
    per_variant, tasks, seen = [], [], set()
    for label, ch in variants:
        ts = grid_tasks(conditions, runs, seed, planners, ch)
        per_variant.append([e for t in ts for e in t.episodes])
        for t in ts:
            if t.episodes[0] not in seen:
                seen.add(t.episodes[0])
                tasks.append(t)
    sw = run_tasks(tasks, out, opts, keep_ids=True)
    by_id = {r["episode"]: r for r in sw.rows}
    blocks, summary_rows, all_rows = [], [], []
    for (label, ch), eps in zip(variants, per_variant):
        rows = [{k: v for k, v in by_id[e].items() if k != "episode"} for e in eps if e in by_id]
        summ = summarise(rows)
        blocks.append((label, ch, summ))
        summary_rows += [{"variant": label, "choices": ",".join(f"{k}={v}" for k, v in sorted(ch.changed().items())),
                          **s} for s in summ]
        all_rows += [{"variant": label, **r} for r in rows]
    meta = {"experiment": "ablation", "runs": runs, "seed": seed, "planners": list(planners), "maps": maps,
            "variants": [{"label": lb, "choices": ch.changed()} for lb, ch in variants], "episodes": len(sw.rows),
            "failed": sw.report.failed_episodes, "executor": sw.where, "wall_s": sw.wall_s,
            "results": str(out / RESULTS_FILE)}
    write_results(out, all_rows, summary_rows, meta)
    full = [b for b in blocks if not b[0].startswith("paper-code without")]
    without = [b for b in blocks if b[0] in ("paper", "paper-code") or b[0].startswith("paper-code without")]
    res = ExperimentOutput(out, [format_ablation(full, planners), "\n" + format_ablation_summary(without, planners)],
                           failure_lines(sw.report))
    for label, ch, summ in full:
        if label.startswith("paper-code") and "objective=" not in label:
            res.blocks.append("\n" + format_gaps(label, ch, summ, planners))
    res.blocks.append(
        f"\n{len(variants)} variants, {len(sw.rows)} distinct episodes ({sw.report.ran_tasks} of "
        f"{sw.report.total_tasks} worlds run now in {sw.wall_s:.1f} s on {sw.where}); results in {out}/")
    return res


def sim_experiment(name: str, worlds: list[str], runs: int, seed: int, planners: tuple[str, ...],
                   perceptions: list[str], coupling: str, conditions: list[tuple[float, float]],
                   data_dir: str | None, cache_dir: str | None, out: Path, opts: SweepOptions,
                   risk_model: str | None = None, sensing: str | None = None) -> ExperimentOutput:
    """``experiment NAME --sim``: each (R, ER) of ``conditions`` flown ``runs`` times (prior-map
    seeds ``seed * 1000 + i``) on each of ``worlds`` in the full simulation, per planner,
    perception and camera coupling (``coupling``: a key of COUPLINGS), each mission beside its
    grid episode. A perception that reads no pixels (the oracle) ignores the camera, so with both
    couplings it flies coupled only.
    ``risk_model``: sphere | camera for every world (None: each world file's own); ``sensing``
    likewise the grid sensing model."""
    prepare_out(out)
    couplings = COUPLINGS[coupling]
    tasks = sim_tasks([(w, data_dir, cache_dir, seed * 1000 + i, r, er, p, per, cp, SIM_CONTROL_HZ, risk_model,
                        sensing)
                       for w in worlds for (r, er) in conditions for i in range(runs) for per in perceptions
                       for cp in couplings for p in planners
                       if not (cp is False and True in couplings and not PERCEPTIONS.capabilities(per).needs_images)])
    sw = run_tasks(tasks, out, opts)
    rows, rep = sw.rows, sw.report
    rows.sort(key=lambda r: (r["world"], r["view_radius"], r["exploration_rate"], r["planner"], r["perception"],
                             not r["camera_coupled"], r["run_seed"], r["mode"]))
    # experiments.simulated pulls in the simulator (pybullet, trimesh): heavy, only for --sim
    from scmp_sim.experiments.simulated import summarise_sim

    summary = summarise_sim(rows)
    meta = {"experiment": name, "mode": "sim", "worlds": worlds, "runs": runs, "seed": seed,
            "risk_model": risk_model, "sensing": sensing,
            "planners": list(planners), "perception": perceptions, "coupling": coupling,
            "missions": len(tasks), "failed": rep.failed_episodes, "executor": sw.where, "wall_s": sw.wall_s,
            "conditions": [{"view_radius": r, "exploration_rate": e} for r, e in conditions]}
    write_results(out, rows, summary, meta)
    return ExperimentOutput(out, [
        format_sim(summary),
        f"\n{len(tasks)} SIL missions, each with its grid episode ({rep.ran_tasks} run now in {sw.wall_s:.1f} s on "
        f"{sw.where}, {rep.skipped_tasks} already in {out / RESULTS_FILE}); results in {out}/ (PR, intrusion, "
        "exposure and steps are means over reached runs)"], failure_lines(rep))


def city_experiment(worlds: list[str], runs: int, seed: int, planners: tuple[str, ...], risk_model: str,
                    data_dir: str | None, cache_dir: str | None, out: Path, opts: SweepOptions, sim_runs: int = 0,
                    perception: str = "yolo", notes: dict[str, str] | None = None,
                    layer: int | None = None, sensing: str | None = None,
                    noise: dict | None = None) -> ExperimentOutput:
    """``experiment city``: on each world, ``runs`` start/goal pairs each with its own prior map
    (:mod:`scmp_sim.experiments.city`), every planner on each under ``risk_model``; with
    ``sim_runs`` K > 0 the first K pairs of each world are also flown in the SIL loop (SC-MP and
    PP, ``perception``) beside their grid episodes. ``notes``: per world name, text appended to
    its table title (e.g. the embedded city standing in for missing data); ``layer``: the grid
    layer the pairs are flown on (None: each world's own start layer); ``sensing``: the grid
    sensing model (None: each world's, its risk model's); ``noise``: the noise settings
    (:func:`~scmp_sim.experiments.workers.cached_world`; None: the risk model's). The worlds are loaded
    here first (a one-line error before anything runs), which also builds and disk-caches their
    stencils and DORI level fields once, so that pool workers only read the cache."""
    # the worker caches import trimesh (scmp_sim.world.mesh): only for the city experiment
    from scmp_sim.experiments.workers import cached_levels, cached_world

    prepare_out(out)
    pairs: dict[str, list] = {}
    info = []
    name_notes: dict[str, str] = {}
    sensed_with: dict[str, str] = {}
    for w in worlds:
        sc = cached_world(w, data_dir, risk_model, sensing, noise)
        sensed_with[w] = sc.mission.sensing
        level_names(sc)
        cached_levels(sc)
        pairs[w] = draw_pairs(sc, seed, runs, layer)
        if notes and w in notes:
            name_notes[sc.name] = notes[w]
        info.append({"world": w, "name": sc.name, "shape": list(sc.mission.world.shape),
                     "regions": int(sc.mission.world.n_regions), "exploration_rate": exploration_rate(sc),
                     "view_radius": float(sc.view_radius), "step_seconds": float(sc.step_seconds),
                     "noise_model": sc.noise_model, "time_of_day": sc.time_of_day,
                     "pairs": [p.as_json() for p in pairs[w]]})
    tasks = city_tasks(pairs, data_dir, risk_model, seed, planners, layer, sensing, sensed_with, noise)
    sim_planners = CITY_SIM_PLANNERS
    if sim_runs > 0:
        tasks += city_sim_tasks({w: ps[:sim_runs] for w, ps in pairs.items()}, data_dir, cache_dir, risk_model, seed,
                                sim_planners, perception, SIM_CONTROL_HZ, layer, sensing, sensed_with, noise)
    sw = run_tasks(tasks, out, opts)
    rows, rep = sw.rows, sw.report
    summary = summarise_city(rows)
    meta = {"experiment": "city", "risk_model": risk_model, "sensing": sensed_with,
            "noise": {k: v for k, v in (noise or {}).items() if v is not None}, "worlds": info, "runs": runs,
            "seed": seed,
            "layer": layer,
            "planners": list(planners), "sim_runs": sim_runs, "sim_planners": list(sim_planners) if sim_runs else [],
            "perception": perception if sim_runs else None, "episodes": len(rows), "failed": rep.failed_episodes,
            "executor": sw.where, "wall_s": sw.wall_s, "notes": notes or {}}
    write_results(out, rows, summary, meta)
    res = ExperimentOutput(out, [format_city(summary, planners, name_notes)], failure_lines(rep))
    if sim_runs > 0:
        res.blocks.append("\n" + format_city_sim(summary, sim_planners, perception))
    n_grid = sum(1 for r in rows if r.get("mode", "grid") == "grid")
    res.blocks.append(
        f"\n{n_grid} grid episodes on {len(worlds)} world(s), {runs} start/goal pairs x prior maps each"
        + (f", {sim_runs} pair(s) per world also flown in the SIL loop" if sim_runs else "")
        + f" ({rep.ran_tasks} of {rep.total_tasks} tasks run now in {sw.wall_s:.1f} s on {sw.where}; "
        f"{rep.skipped_tasks} already in {out / RESULTS_FILE}); results in {out}/")
    return res
