"""``scmp-sim plan``: plan the reference and exact paths on a world, then fly it with planners.

Without a world it flies the embedded grid default (scmp_sim.world.defaults): a seeded synthetic
city (scmp_sim.world.synthetic) of 500 m x 500 m on a 50x50x10 grid of 10 m cells, R 3, ER 0.5.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from planner.episode import GroundTruth, run_episode
from planner.exact import Infeasible
from planner.online import PLANNERS, Knowledge, make_planner, reference_plan, solve_full
from planner.risk import cost_field, true_fields

from scmp_sim.cli import options
from scmp_sim.cli.worlds import load_world
from scmp_sim.command_defaults import PLAN
from scmp_sim.errors import UserError
from scmp_sim.experiments.city import seconds_at_levels
from scmp_sim.world.noise import measuring_build


def _fmt_path(cells: np.ndarray, modes: np.ndarray, nominal: int) -> str:
    parts = []
    for c, m in zip(cells, modes):
        s = f"({c[0]},{c[1]},{c[2]})"
        parts.append(s + ("*" if m != nominal else ""))
    return " ".join(parts)


def noise_line(sc, mission, cells: np.ndarray, modes: np.ndarray) -> tuple[str, dict]:
    """The flown path's noise and altitude (cells and modes entered, the start excluded): seconds
    with some yard above the noise limit (measured with the spherical model even where the run
    did not plan with it), the risk model's own risk and the noise cost apart, and the share of
    steps on each layer; as a line and as a dict for ``--json``."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    w = mission.world
    z = np.bincount(cells[:, 2], minlength=w.shape[2]) if len(cells) else np.zeros(w.shape[2], int)
    share = z / max(len(cells), 1)
    prof = " ".join(f"{k}:{100 * v:.0f}%" for k, v in enumerate(share) if v)
    doc: dict = {"noise_model": sc.noise_model, "altitude_profile": [float(v) for v in share]}
    nb = sc.noise_build
    priced = nb is not None
    if nb is None and sc.grid is not None:   # not planned with: measured all the same (the same model, weight 0)
        nb = measuring_build(sc.grid, w, sc.private_areas(), sc.time_of_day, sc.step_seconds)
    if nb is None:
        return f"noise model {sc.noise_model}; altitude profile (share of steps per layer) {prof}", doc
    cost = cost_field(w)
    risk_all = true_fields(w, mission.camera)
    f = cells.T
    noise_cost = float(np.sum(cost[f[0], f[1], f[2]])) if len(cells) else 0.0
    risk_alone = float(np.sum(risk_all[modes, f[0], f[1], f[2]])) if len(cells) else 0.0
    lim = f"{nb.limit_dba:g} dBA {nb.time_of_day}, {nb.rated_limit_dba:g} rated"
    above = nb.seconds_above_limit(cells, sc.step_seconds)
    doc.update({"time_of_day": nb.time_of_day, "limit_dba": nb.limit_dba, "rated_limit_dba": nb.rated_limit_dba,
                "noise_seconds_above_limit": above, "noise_cost": noise_cost, "risk_alone": risk_alone,
                "noise_weight": nb.weight if priced else None})
    return (f"noise ({sc.noise_model}{'' if priced else ', not planned with'}, limit {lim}): "
            f"{above:.0f}"
            f" s with a yard above the limit, noise cost {noise_cost:.3f} (weight {nb.weight:g}), "
            f"risk alone {risk_alone:.3f}; "
            f"altitude profile (share of steps per layer) {prof}"), doc


def cmd_plan(args) -> int:
    sc = load_world(args.mission, args.data_dir, args.seed, flight=False, risk_model=args.risk_model,
                    sensing=args.sensing, **options.noise_kwargs(args))
    mission = sc.mission
    view_radius = sc.view_radius if args.view_radius is None else args.view_radius
    if view_radius < 0:
        raise UserError(f"--view-radius must be >= 0, got {view_radius}")
    names = PLANNERS.names if args.planner.strip().lower() == "all" else PLANNERS.parse_list(args.planner)
    planners = [make_planner(n) for n in names]

    ref = reference_plan(mission, Knowledge(mission.world, mission.camera, sc.prior))
    if isinstance(ref, Infeasible):
        raise UserError(f"{sc.source}: impossible mission: {ref}")
    w = mission.world
    b = mission.budget
    print(f"mission {sc.source}: grid {w.shape}, {int(w.obstacles.sum())} obstacle cells, "
          f"{w.n_regions} private regions ({int(sc.prior.sum())} known before flight), "
          f"start {w.start} goal {w.goal}, T_b {b.t_b:g} T_plan {b.t_plan:g}, R {view_radius:g}, sensing {sc.sensing}")
    print(f"reference path ((4) on the prior map; {ref.steps} steps, prior-map risk {ref.risk:.3f}): "
          f"{_fmt_path(ref.path, np.zeros(len(ref.path), dtype=int), 0)}")
    full = Knowledge(mission.world, mission.camera, np.ones(w.n_regions, dtype=bool))
    ex = solve_full(mission, full, w.start, 0, with_camera=True)
    if isinstance(ex, Infeasible):
        print(f"exact path: {ex}")
    else:
        # PR: the privacy risk alone along it (ex.risk is the field it minimised: with a noise
        # model, risk + weighted noise)
        entered = ex.path[1:].T
        pr_ex = float(np.sum(true_fields(w, mission.camera)[ex.modes, entered[0], entered[1], entered[2]]))
        cost_note = "" if w.cost_stencils is None else f", risk + noise {ex.risk:.3f}"
        print(f"exact path ((8) with every region known; {ex.steps} steps, PR {pr_ex:.3f}{cost_note}, "
              f"objective {ex.objective:.3f}): {_fmt_path(ex.path, np.concatenate([[0], ex.modes]), mission.camera.nominal)}")
    if args.gps and sc.grid is not None:
        gps = sc.grid.cell_to_gps(ref.path)
        print("reference waypoints (lat, lon, alt m): "
              + " ".join(f"({la:.7f},{lo:.7f},{al:.1f})" for la, lo, al in gps))
    truth = GroundTruth(mission)
    build = sc.camera_build                  # the camera model's level field: seconds at each DORI level
    if build is not None:
        levels = tuple(sc.camera_risk.privacy.levels)
    results, noise_docs = [], []
    for p in planners:
        r = run_episode(mission, p, sc.prior, view_radius, truth, record=True, seed=args.seed)
        results.append(r)
        print(f"\n{r.planner}: {r.status}" + (f" ({r.detail})" if r.detail else ""))
        print(f"  path ({r.steps} steps; * = camera reconfigured): "
              f"{_fmt_path(r.path, r.modes, mission.camera.nominal)}")
        print(f"  PR {r.risk:.3f}  intrusion {100 * r.intrusion_rate:.1f}%  exposure {100 * r.exposure_rate:.1f}%"
              f"  reconfigured {100 * r.reconfiguration_rate:.1f}%  replanned {100 * r.replanning_rate:.1f}%"
              f"  planning {1000 * r.plan_time_mean_s:.3f} ms/step")
        print(f"  regions known at the end {r.regions_known} of {mission.world.n_regions} "
              f"({int(sc.prior.sum())} before flight); false alarms believed {r.false_alarms}")
        if build is not None:
            secs = seconds_at_levels(build.levels, r.path, r.modes, sc.step_seconds, len(levels))
            print(f"  seconds with a yard in view at each DORI level (camera model; flight {r.steps * sc.step_seconds:.0f} s): "
                  + ", ".join(f"{n} {v:.0f}" for n, v in zip(levels, secs)))
        line, nd = noise_line(sc, mission, r.path[1:], r.modes[1:])
        noise_docs.append(nd)
        print("  " + line)
    if args.json:
        doc = {"mission": sc.source, "reference": ref.path.tolist(),
               "results": [{**r.metrics(), **nd, "path": r.path.tolist(), "modes": r.modes.tolist()}
                           for r, nd in zip(results, noise_docs)]}
        try:
            Path(args.json).write_text(json.dumps(doc, indent=1))
        except OSError as e:
            raise UserError(f"cannot write {args.json}: {e.strerror}") from None
    return 0 if all(r.reached for r in results) else 1


def register(sub) -> None:
    p = sub.add_parser("plan", help="fly one grid mission (TOML file or the embedded default)",
                       description=__doc__.splitlines()[0])
    options.world_arg(p, dest="mission")
    options.risk_model(p, PLAN)
    options.noise(p, PLAN)
    options.sensing(p, PLAN)
    options.data_dir(p)
    p.add_argument("--gps", action="store_true", help="also print the reference waypoints as lat/lon/alt")
    options.planner(p, PLAN, "(s), comma-separated, or 'all'")
    p.add_argument("--view-radius", type=float, default=None, help="override the sensing radius R (cells)")
    p.add_argument("--seed", type=int, default=0, help="seed of the embedded synthetic default world, and of a drawing sensing model's draws (camera-detector)")
    p.add_argument("--json", default=None, help="also write the result as JSON to this file")
    p.set_defaults(func=cmd_plan)
