"""The experiments' tables and figure: what ``scmp-sim experiment`` prints and draws.

Text tables of the grid summaries (:func:`scmp_sim.experiments.grid.summarise`) beside the
paper's published numbers (``scmp_sim/data/paper_tables.json``, Luo et al. Tables I and II, in
percent), the Fig. 3 data and plot, and the ``--sim`` comparison table (each mission beside its
grid episode). Ours are printed as mean ± 95% CI over worlds, rates in percent.

Imports: numpy, :mod:`scmp_sim.resources`, :mod:`scmp_sim.experiments.conditions`; matplotlib
only inside :func:`plot_fig3`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from planner.choices import Choices
from scmp_sim.experiments.conditions import FIG3_ER, FIG3_PANELS, FIG3_R
from scmp_sim.resources import PAPER_TABLES

#: The paper's Table I claims, about its three named methods: the intrusion rates order as
#: SC-MP < PP < SC in every cell, and SC's rate falls as the view radius R grows.
PAPER_ORDER = ("SC-MP", "PP", "SC")
SLOPE_PLANNER = "SC"


def paper_tables() -> dict:
    """The paper's Tables I and II (percent), as shipped in scmp_sim/data/paper_tables.json."""
    return json.loads(PAPER_TABLES.read_text())


def _pct(mean: float, half: float) -> str:
    if not math.isfinite(mean):
        return "n/a"
    return f"{100 * mean:5.1f}±{100 * half:3.1f}" if math.isfinite(half) else f"{100 * mean:5.1f}"


def _find(summary: list[dict], planner: str, **cond) -> dict | None:
    for s in summary:
        if s["planner"] == planner and all(math.isclose(s[k], v) for k, v in cond.items()):
            return s
    return None


def intrusion_metric(choices: Choices | None) -> str:
    """The summary key of the intrusion rate: the mean of the episodes' rates, or pooled."""
    return "intrusion_pooled" if choices is not None and choices.intrusion_mean == "pooled" else "intrusion_rate"


def replanning_metric(choices: Choices | None) -> str:
    """The summary key of Table II's replanning rate: trajectory changed, or segment searched."""
    return "replan_attempt_rate" if choices is not None and choices.replanning == "attempts" else "replanning_rate"


def _profile_line(label: str | None, choices: Choices | None) -> str:
    if not label:
        return ""
    ch = choices or Choices()
    parts = [f"profile {label}"]
    if ch.budget == "code":
        parts.append("budget from the authors' code (T_opt/T_plan in steps: Table I and Fig. 3 36/45, Table II "
                     "30/45 and 36/45)")
    if ch.fixed_map is not None:
        parts.append(f"one world per setting (world {ch.fixed_map}), only the prior redrawn per run")
    if ch.intrusion_mean == "pooled":
        parts.append("intrusion pooled over episodes (all intrusions / all moves; delta-method CI)")
    return "; ".join(parts) + "\n"


def format_table1(summary: list[dict], planners: tuple[str, ...], choices: Choices | None = None,
                  label: str | None = None) -> str:
    paper = paper_tables()["table1"]
    cols = paper["columns"]
    metric = intrusion_metric(choices)
    head = "Table I: probability of privacy intrusion (%), lambda_o=0.3 lambda_p=0.1 T_b=32 delta=0.125\n"
    head += _profile_line(label, choices)
    head += "ours: mean ± 95% CI over worlds; paper: Luo et al. Table I\n"
    hdr = f"{'strategy':<12}" + "".join(f"{f'R={r} ER={er}':>22}" for r, er in cols)
    lines = [head, hdr, f"{'':<12}" + "".join(f"{'ours':>13}{'paper':>9}" for _ in cols)]
    for p in planners:
        cells = []
        for ci, (r, er) in enumerate(cols):
            s = _find(summary, p, view_radius=r, exploration_rate=er)
            ours = _pct(s[metric], s[metric + "_ci95"]) if s and metric in s else "n/a"
            pv = paper["rows"].get(p)
            cells.append(f"{ours:>13}{(f'{pv[ci]:.1f}' if pv else '/'):>9}")
        lines.append(f"{p:<12}" + "".join(cells))
    lines.append(_extra(summary, planners, [dict(view_radius=r, exploration_rate=er) for r, er in cols],
                        [f"R={r} ER={er}" for r, er in cols]))
    return "\n".join(lines)


def format_table2(summary: list[dict], planners: tuple[str, ...], choices: Choices | None = None,
                  label: str | None = None) -> str:
    paper = paper_tables()["table2"]
    tbs = paper["columns"]
    rmetric = replanning_metric(choices)
    lines = ["Table II: probability of camera configuration / trajectory replanning (%),",
             "lambda_o=0.2 lambda_p=0.1 R=3 ER=0.5; ours: mean ± 95% CI; paper: Luo et al. Table II"]
    if label:
        lines.append(_profile_line(label, choices).rstrip()
                     + ("; replanning = steps that searched a segment" if rmetric == "replan_attempt_rate" else ""))
    lines.append("")
    hdr = f"{'strategy':<12}" + "".join(f"{f'camera T_b={t}':>22}" for t in tbs) + "".join(
        f"{f'replanning T_b={t}':>22}" for t in tbs)
    lines += [hdr, f"{'':<12}" + f"{'ours':>13}{'paper':>9}" * (2 * len(tbs))]
    for p in planners:
        cells = []
        for metric, key in (("reconfiguration_rate", "reconfiguration_rate"), (rmetric, "replanning_rate")):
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


def format_fig3(summary: list[dict], planners: tuple[str, ...], choices: Choices | None = None,
                label: str | None = None) -> str:
    lines = ["Fig. 3 data: PR and completion time (mean ± 95% CI), T_b=32 delta=0.125"]
    if label:
        lines.append(_profile_line(label, choices).rstrip())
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


def plot_fig3(summary: list[dict], planners: tuple[str, ...], path: Path, label: str | None = None) -> None:
    """Fig. 3 layout: one column per (lambda_o, lambda_p); PR on top, completion time below;
    x = view radius R, one colour per method, one line style per ER."""
    # matplotlib: heavy, only for fig3 (the tables need none of it)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib, as above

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
    fig.suptitle("Mission completion time and privacy violation risk (10x10x10, T_b=32, δ=0.125)"
                 + (f", profile {label}" if label and label != "paper" else ""))
    fig.tight_layout(rect=(0, 0.08, 1, 0.96))
    fig.savefig(path, dpi=100)
    plt.close(fig)


#: The text table of each grid experiment.
FORMATTERS = {"table1": format_table1, "table2": format_table2, "fig3": format_fig3}


def format_sim(summary: list[dict]) -> str:
    """The --sim table: one line per (world, R, ER, planner, perception, camera), the grid
    episode's figures beside the missions' (:func:`scmp_sim.experiments.simulated.summarise_sim`)."""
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


def _gap(s: dict | None, metric: str, paper: float | None) -> float:
    """(ours - paper) in 95% CI half-widths (nan without either)."""
    if not s or paper is None or not math.isfinite(s.get(metric + "_ci95", math.nan)) or s[metric + "_ci95"] <= 0:
        return math.nan
    return (100 * s[metric] - paper) / (100 * s[metric + "_ci95"])


def _r_change(values: list[float], cols) -> float:
    """The change of a planner's rate from R=1 to R=3 (points, mean over ER)."""
    r1 = [v for v, (r, _) in zip(values, cols) if r == 1]
    r3 = [v for v, (r, _) in zip(values, cols) if r == 3]
    return float(np.mean(r3) - np.mean(r1))


def _variant_stats(summary: list[dict], ch: Choices, planners: tuple[str, ...]) -> dict:
    """One ablation variant's Table I figures: ``by`` (planner -> the summary row of each cell or
    None), the intrusion ``metric`` it counts, ``order`` (cells with SC-MP < PP < SC), ``diff``
    (PP - SC-MP, points, mean over the cells), ``slope`` (SC's change from R=1 to R=3, points) and
    ``gap`` (planner -> mean (ours - paper) / CI half-width); nan where a planner is missing."""
    paper = paper_tables()["table1"]
    cols = paper["columns"]
    metric = intrusion_metric(ch)
    by = {p: [_find(summary, p, view_radius=r, exploration_rate=er) for r, er in cols] for p in planners}
    have = {p for p in planners if all(by[p]) and all(metric in s for s in by[p])}
    rate = {p: [100 * s[metric] for s in by[p]] for p in have}
    out = {"by": by, "metric": metric, "order": math.nan, "diff": math.nan, "slope": math.nan, "gap": {}}
    best, middle, worst = PAPER_ORDER
    if set(PAPER_ORDER) <= have:
        out["order"] = sum(1 for a, b, c in zip(rate[best], rate[middle], rate[worst]) if a < b < c)
    if {middle, best} <= have:
        out["diff"] = float(np.mean(rate[middle]) - np.mean(rate[best]))
    if SLOPE_PLANNER in have:
        out["slope"] = _r_change(rate[SLOPE_PLANNER], cols)
    for p in planners:
        g = [_gap(s, metric, v) for s, v in zip(by[p], paper["rows"].get(p) or [None] * len(cols))]
        g = [x for x in g if math.isfinite(x)]
        out["gap"][p] = float(np.mean(g)) if g else math.nan
    return out


def _num(v: float, width: int, sign: bool = True) -> str:
    return (f"{v:>+{width}.1f}" if sign else f"{v:>{width}}") if math.isfinite(v) else " " * width


def format_ablation(variants: list[tuple[str, Choices, list[dict]]], planners: tuple[str, ...]) -> str:
    """The Table I ablation: one block per variant (its label, choices and summary), one line per
    planner with the intrusion rate of each Table I cell; per variant, in how many cells the
    paper's ordering SC-MP < PP < SC holds (means) and PP - SC-MP (points, mean over the cells);
    per SC line, the change from R=1 to R=3 (mean over ER, points); per line, the mean signed gap
    to the paper in CI half-widths (:func:`_variant_stats`)."""
    paper = paper_tables()["table1"]
    cols = paper["columns"]
    w0 = max(12, *(len(v[0]) for v in variants))
    hdr = (f"{'variant':<{w0}} {'planner':<7}" + "".join(f"{f'R={r} ER={er}':>12}" for r, er in cols)
           + f"{'order':>7}{'PP-SCMP':>9}{'SC R1->3':>10}{'gap/CI':>8}")
    lines = ["Table I ablation: probability of privacy intrusion (%), mean ± 95% CI; order = cells (of 6) with "
             "SC-MP < PP < SC;", "PP-SCMP = PP's rate minus SC-MP's (points, mean over the cells); SC R1->3 = SC's "
             "change from R=1 to R=3", "(points, mean over ER); gap/CI = mean over the cells of (ours - paper) / CI "
             "half-width", "", hdr, "-" * len(hdr)]
    pr = paper["rows"]
    lines.append(f"{'paper (Luo et al.)':<{w0}} {'':<7}" + " " * (12 * len(cols)) + f"{'6':>7}"
                 + f"{np.mean(pr['PP']) - np.mean(pr['SC-MP']):>+9.1f}" + f"{_r_change(pr['SC'], cols):>+10.1f}")
    for p in ("SC", "PP", "SC-MP"):
        if p in pr:
            lines.append(f"{'':<{w0}} {p:<7}" + "".join(f"{v:>12.1f}" for v in pr[p]))
    for label, ch, summary in variants:
        st = _variant_stats(summary, ch, planners)
        metric = st["metric"]
        lines.append("")
        for i, p in enumerate(planners):
            cells = "".join(f"{(_pct(s[metric], s[metric + '_ci95']) if s and metric in s else 'n/a'):>12}"
                            for s in st["by"][p])
            first = (_num(st["order"], 7, sign=False) + _num(st["diff"], 9)) if i == 0 else " " * 16
            slope = _num(st["slope"], 10) if p == SLOPE_PLANNER else " " * 10
            lines.append(f"{label if i == 0 else '':<{w0}} {p:<7}{cells}{first}{slope}{_num(st['gap'][p], 8)}")
    return "\n".join(lines)


def format_gaps(label: str, choices: Choices, summary: list[dict], planners: tuple[str, ...]) -> str:
    """Per Table I cell, how far the paper's number is from ours: (paper - ours) / CI half-width."""
    paper = paper_tables()["table1"]
    cols = paper["columns"]
    metric = intrusion_metric(choices)
    lines = [f"{label}: (paper - ours) / 95% CI half-width, per Table I cell",
             f"{'planner':<8}" + "".join(f"{f'R={r} ER={er}':>12}" for r, er in cols)]
    for p in planners:
        pv = paper["rows"].get(p)
        if not pv:
            continue
        g = [_gap(_find(summary, p, view_radius=r, exploration_rate=er), metric, pv[k]) for k, (r, er) in enumerate(cols)]
        lines.append(f"{p:<8}" + "".join(f"{-x:>+12.1f}" if math.isfinite(x) else f"{'n/a':>12}" for x in g))
    return "\n".join(lines)


def format_ablation_summary(variants: list[tuple[str, Choices, list[dict]]], planners: tuple[str, ...]) -> str:
    """One line per variant (paper-code with one choice switched back): the ordering count, PP -
    SC-MP (points), SC's change from R=1 to R=3, each planner's mean gap to the paper in CI
    half-widths (:func:`_variant_stats`), and the R=3 ER=0.3 cell of each planner."""
    cols = paper_tables()["table1"]["columns"]
    w0 = max(12, *(len(v[0]) for v in variants))
    three = tuple(p for p in ("SC", "PP", "SC-MP") if p in planners)
    hdr = (f"{'variant':<{w0}}{'order':>6}{'PP-SCMP':>9}{'SC R1->3':>9}"
           + "".join(f"{'gap ' + p:>10}" for p in three) + "".join(f"{p + ' R3/.3':>12}" for p in three))
    lines = ["Table I, paper-code with one choice at a time switched back to the paper's (intrusion %, columns as "
             "above;", "gap = mean (ours - paper) / CI half-width; R3/.3 = the R=3 ER=0.3 cell)", "", hdr,
             "-" * len(hdr)]
    k33 = next(k for k, (r, er) in enumerate(cols) if r == 3 and er == 0.3)
    for label, ch, summary in variants:
        st = _variant_stats(summary, ch, three)
        if not all(all(v) for v in st["by"].values()):
            continue
        m = st["metric"]
        cell = "".join(f"{_pct(st['by'][p][k33][m], st['by'][p][k33][m + '_ci95']):>12}" for p in three)
        lines.append(f"{label:<{w0}}{_num(st['order'], 6, sign=False)}{_num(st['diff'], 9)}{_num(st['slope'], 9)}"
                     + "".join(_num(st["gap"][p], 10) for p in three) + cell)
    return "\n".join(lines)
