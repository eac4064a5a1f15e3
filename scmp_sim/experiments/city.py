"""``scmp-sim experiment city``: the planners on real cities, measured in DORI seconds.

The paper's grid experiments draw random voxel worlds; this one flies real city worlds (by
default Portland's Gateway district, 100x100 and 50x50 cells of 10 m) under the camera risk model
(or the sphere model, ``--risk-model sphere``), with many start/goal pairs and prior maps per
world, and reports what a resident would care about: for how many seconds the camera saw some
private area at each DORI level (IEC EN 62676-4: detect, observe, recognise, identify). The grid
episodes sense with the world's sensing model (``--sensing``; default the risk model's:
``camera``, what the mode flown can find, under the camera model; the paper's ``radius`` under
the sphere model); each row records it (``sensing``) and the episode ids name it.

Episodes. Run ``i`` of a world flies start/goal pair ``i`` (:func:`draw_pairs`; pair 0 is the
world file's own) with the prior map ``prior_mask(default_rng(seed * 1000 + i), N, ER)`` (ER the
world's: the share of regions its own prior map knows), every planner on the same pair and prior
(a paired comparison). Pairs ``i >= 1`` come from ``SeedSequence([seed, world_key(world), i])``:
a start and a goal drawn uniformly among the *eligible* cells of the flight layer (``--layer``,
default the layer of the world's own start; with another layer, pair 0 is the world's own start
and goal columns on that layer): not an obstacle, not within r_low of a region centre under either risk
model (so both models fly the same pairs), at least half the layer's diagonal apart (Manhattan, in
cells), and joined by a free path that fits the pair's budget. The budget keeps the world's slack:
``T_b(pair) = T_b(world) * manhattan(pair) / manhattan(world's own pair)``, with the world's delta
and eta. The prior-map seed is the ``--sim`` convention (``default_rng(seed * 1000 + i)``), so a
SIL mission (``run_mission(seed=...)``) flies the very prior of its grid episode.

Seconds at each DORI level (:func:`seconds_at_levels`): ``levels`` is the camera model's level
field (``CameraStencils.levels``, (K, X, Y, Z) int8, the highest DORI level index at which some
private area is seen from a cell in a mode, -1 none); a flown step into cell c with mode k adds
``step_seconds`` (cell size / cruise speed) to every level <= ``levels[k, c]``. Under the sphere
model the same field is built for the sphere world's own modes (``camera_stencils`` on the same
scenario), so both models are measured in the same physical units; only ``risk`` is in the
planning model's own units (eq 2 under the sphere model, the camera model's exposure otherwise).

Imports: numpy, :mod:`planner`, :mod:`scmp_sim.world` (scenario types), :mod:`scmp_sim.experiments`
(grid's grouped and put_ci95, workers' caches).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace

import numpy as np

from planner.episode import run_episode
from planner.exact import shortest_free_distance
from planner.generate import prior_mask
from planner.model import GridWorld, TimeBudget, manhattan
from planner.online import Mission, make_planner
from planner.risk import cost_field
from scmp_sim.errors import UserError
from scmp_sim.experiments.grid import grouped, put_ci95
from scmp_sim.world.noise import measuring_build

#: The worlds flown by default (real Portland, needs the data directory) and the fallback.
CITY_DEFAULT_WORLDS = ("portland-gateway-100", "portland-gateway-50")
CITY_FALLBACK_WORLD = "default"
#: Runs (start/goal pairs, each with its own prior map) per world: the default command takes
#: about CITY_DEFAULT_MINUTES minutes on 2 cores (measured, docs/results.md).
CITY_DEFAULT_RUNS = 40
CITY_DEFAULT_MINUTES = 2
#: Draws tried per pair before giving up (a world whose flight layer is walled off).
PAIR_TRIES = 400
#: Metrics summarised over the reached episodes (``reached`` over all), besides the seconds at
#: each DORI level (``seconds_<level>``, added per world from its level names).
CITY_METRICS = ("risk", "reconfiguration_rate", "replanning_rate", "replan_attempt_rate", "steps", "completion_s",
                "intrusion_rate", "exposure_rate", "plan_time_mean_s")
#: The noise model's metrics of a city row (:func:`noise_metrics`), with its ``layer_share_<k>``.
NOISE_METRICS = ("noise_seconds_above_limit", "noise_cost", "height_mean_m")


@dataclass(frozen=True)
class Pair:
    """A start/goal pair (cells) and its time budget T_b (steps); ``index`` 0 is the world's own."""

    index: int
    start: tuple[int, int, int]
    goal: tuple[int, int, int]
    t_b: float

    def as_json(self) -> dict:
        return {"index": self.index, "start": list(self.start), "goal": list(self.goal), "t_b": self.t_b}

    @staticmethod
    def from_json(d: dict) -> "Pair":
        return Pair(int(d["index"]), tuple(int(v) for v in d["start"]), tuple(int(v) for v in d["goal"]),
                    float(d["t_b"]))


def world_key(name: str) -> int:
    """A stable integer for a world name (seeds must not depend on Python's hash salt)."""
    return zlib.crc32(name.encode("utf-8")) & 0x7FFFFFFF


def prior_seed(seed: int, index: int) -> int:
    """The prior-map seed of run ``index``: ``default_rng(seed * 1000 + index)``, the --sim rule."""
    return int(seed) * 1000 + int(index)


def exploration_rate(scenario) -> float:
    """The world's ER: the share of its regions that its own prior map knows."""
    n = scenario.mission.world.n_regions
    return float(scenario.prior.sum()) / n if n else 0.0


def r_low_cells(scenario) -> float:
    """The largest r_low (cells) of either risk model on this world: the sphere classes' r_low
    and the camera model's ``r_low_m`` over the cell size."""
    r = max((float(rc.r_low) for rc in scenario.mission.world.risk_classes), default=0.0)
    cr = scenario.camera_risk
    if cr is not None:
        r = max(r, float(cr.privacy.r_low_m) / float(scenario.cell_size))
    return r


def blocked_mask(world: GridWorld, r_low: float) -> np.ndarray:
    """Obstacles and every cell within ``r_low`` cells (Euclidean) of a region centre: where no
    flight may go under either model."""
    out = world.obstacles.copy()
    if world.n_regions == 0:
        return out
    rr = int(math.floor(r_low))
    ax = np.arange(-rr, rr + 1)
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    g = g[np.sqrt(np.sum(g * g, axis=1)) <= r_low]
    shape = np.array(world.shape)
    for off in g:
        c = world.region_centres + off
        ok = np.all((c >= 0) & (c < shape), axis=1)
        c = c[ok]
        out[c[:, 0], c[:, 1], c[:, 2]] = True
    return out


def draw_pairs(scenario, seed: int, n: int, layer: int | None = None) -> list[Pair]:
    """``n`` start/goal pairs of the scenario's world on grid layer ``layer`` (default: its own
    start's; see the module docstring); pair 0 is the world's own (its columns on ``layer``), pair
    ``i`` depends on ``(seed, world, layer, i)`` only. A world with no eligible pair is a one-line
    UserError."""
    m = scenario.mission
    w = m.world
    blocked = blocked_mask(w, r_low_cells(scenario))
    cost = np.where(blocked, np.inf, 0.0)
    own_d = manhattan(w.start, w.goal)
    own_layer = int(w.start[2])
    layer = own_layer if layer is None else int(layer)
    if not 0 <= layer < w.shape[2]:
        raise UserError(f"--layer must be in 0..{w.shape[2] - 1} for world {scenario.name}, got {layer}")
    if layer == own_layer:
        pairs = [Pair(0, tuple(w.start), tuple(w.goal), float(m.budget.t_b))]
    else:
        s0, g0 = (w.start[0], w.start[1], layer), (w.goal[0], w.goal[1], layer)
        for name, c in (("start", s0), ("goal", g0)):
            if blocked[c]:
                raise UserError(f"world {scenario.name}: its {name} column is blocked on layer {layer} {c}")
        t0 = float(m.budget.t_b) * manhattan(s0, g0) / own_d if own_d else float(m.budget.t_b)
        pairs = [Pair(0, s0, g0, t0)]
    X, Y = w.shape[0], w.shape[1]
    min_d = int(math.ceil(0.5 * math.hypot(X - 1, Y - 1)))
    free = np.argwhere(~blocked[:, :, layer])
    if n > 1 and len(free) < 2:
        raise UserError(f"world {scenario.name}: no free cells on flight layer {layer} to draw start/goal pairs on")
    for i in range(1, n):
        key = [int(seed), world_key(scenario.name), i] + ([] if layer == own_layer else [1000 + layer])
        rng = np.random.default_rng(np.random.SeedSequence(key))
        for _ in range(PAIR_TRIES):
            a, b = free[rng.integers(len(free))], free[rng.integers(len(free))]
            s, g = (int(a[0]), int(a[1]), layer), (int(b[0]), int(b[1]), layer)
            d = manhattan(s, g)
            if d < min_d:
                continue
            t_b = float(m.budget.t_b) * d / own_d if own_d else float(m.budget.t_b)
            budget = TimeBudget(t_b, m.budget.delta, m.budget.eta)
            sd = shortest_free_distance(cost, s, g)
            if sd is None or sd > math.floor(budget.t_plan + 1e-9):
                continue
            pairs.append(Pair(i, s, g, t_b))
            break
        else:
            raise UserError(f"world {scenario.name}: no start/goal pair at least {min_d} cells apart with a free path "
                            f"in the budget on layer {layer} after {PAIR_TRIES} draws (pair {i})")
    return pairs


def pair_mission(scenario, pair: Pair) -> Mission:
    """The scenario's mission flown between ``pair``'s cells with its budget (the world's own
    mission, via cells included, where the pair is its own start and goal)."""
    m = scenario.mission
    if (pair.start, pair.goal) == (tuple(m.world.start), tuple(m.world.goal)):
        return m
    gw = replace(m.world, start=pair.start, goal=pair.goal)     # stencils, cost stencils and views kept
    return Mission(gw, TimeBudget(pair.t_b, m.budget.delta, m.budget.eta), m.camera, sensing=m.sensing)


_NOISE: dict[int, tuple[object, object]] = {}


def measured_noise(sc):
    """The scenario's noise build: its own where it plans with one, else the spherical model's
    measured with weight 0 (the same level field; built once per scenario), None for a grid world."""
    if sc.noise_build is not None or sc.grid is None:
        return sc.noise_build
    hit = _NOISE.get(id(sc))
    if hit is None or hit[0] is not sc:
        hit = _NOISE[id(sc)] = (sc, measuring_build(sc.grid, sc.mission.world, sc.private_areas(), sc.time_of_day,
                                                    float(sc.step_seconds)))
    return hit[1]


def noise_metrics(sc, mission: Mission, cells: np.ndarray, modes: np.ndarray) -> dict:
    """A flown path's (``cells`` (n+1, 3) start first, as run_episode records them) seconds with
    some yard above the noise limit (:func:`measured_noise`), noise cost as planned (0 where the
    run did not plan with noise), mean height (m) and share of steps on each layer."""
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 3)[1:]
    nb = measured_noise(sc)
    out: dict = {}
    if nb is not None:
        out["noise_seconds_above_limit"] = nb.seconds_above_limit(c, float(sc.step_seconds))
    w = mission.world
    if w.cost_stencils is not None and len(c):
        out["noise_cost"] = float(np.sum(cost_field(w)[c[:, 0], c[:, 1], c[:, 2]]))
    else:
        out["noise_cost"] = 0.0
    z = w.shape[2]
    share = np.bincount(c[:, 2], minlength=z) / max(len(c), 1) if len(c) else np.zeros(z)
    out["height_mean_m"] = float(np.mean((c[:, 2] + 0.5) * sc.cell_size)) if len(c) else 0.0
    for k in range(z):
        out[f"layer_share_{k}"] = float(share[k])
    return out


def seconds_at_levels(levels: np.ndarray, cells: np.ndarray, modes: np.ndarray, step_seconds: float,
                      n_levels: int) -> np.ndarray:
    """Seconds at each of ``n_levels`` DORI levels of a flown path (see the module docstring):
    ``cells`` (n+1, 3) start first and ``modes`` (n+1,) the camera mode index per cell, as
    :func:`planner.episode.run_episode` records them (the start cell is not a flown step); step
    j >= 1 adds ``step_seconds`` (s) to every level l <= ``levels[modes[j], *cells[j]]``."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    modes = np.asarray(modes, dtype=np.int64).reshape(-1)
    fc, fm = cells[1:], modes[1:]
    if len(fc) == 0:
        return np.zeros(n_levels)
    seen = levels[fm, fc[:, 0], fc[:, 1], fc[:, 2]].astype(np.int64)
    return np.array([step_seconds * float(np.count_nonzero(seen >= lv)) for lv in range(n_levels)])


def level_names(scenario) -> tuple[str, ...]:
    """The DORI level names of the scenario's camera model (coarsest first)."""
    if scenario.camera_risk is None:
        raise UserError(f"world {scenario.name}: its camera modes have no physical setting, so seconds at each "
                        "DORI level cannot be measured (use the camera model's modes: nominal, reduced, privacy)")
    return tuple(scenario.camera_risk.privacy.levels)


def _pair_tag(index: int, layer: int | None) -> str:
    """``p<index>``, with ``L<layer>`` where --layer chose the layer (its pairs differ)."""
    return f"p{index}" + ("" if layer is None else f"L{int(layer)}")


def _models(risk_model: str, sensing: str | None) -> str:
    """``<risk model>``, with ``+<sensing>`` where a grid sensing model was named."""
    return risk_model + (f"+{sensing}" if sensing else "")


def city_episode_id(world: str, risk_model: str, index: int, planner: str, seed: int,
                    layer: int | None = None, sensing: str | None = None) -> str:
    return f"city/{world}/{_models(risk_model, sensing)}/{_pair_tag(index, layer)}/{planner}@{seed}"


def city_sim_episode_id(world: str, risk_model: str, index: int, planner: str, perception: str, seed: int,
                        layer: int | None = None, sensing: str | None = None) -> str:
    return f"city-sim/{world}/{_models(risk_model, sensing)}/{_pair_tag(index, layer)}/{planner}/{perception}@{seed}"


def _base(sc, risk_model: str, pair: Pair, pseed: int, er: float) -> dict:
    return {"world": sc.name, "risk_model": risk_model, "pair": pair.index,
            "start": ",".join(str(v) for v in pair.start), "goal": ",".join(str(v) for v in pair.goal),
            "distance": manhattan(pair.start, pair.goal), "t_b": pair.t_b, "prior_seed": pseed,
            "exploration_rate": er, "view_radius": float(sc.view_radius), "step_seconds": float(sc.step_seconds),
            "noise_model": sc.noise_model, "time_of_day": sc.time_of_day, "sensing": sc.mission.sensing}


def run_city_pair(sc, truth, levels: np.ndarray, risk_model: str, pair: Pair, seed: int,
                  planners: tuple[str, ...]) -> list[dict]:
    """Every planner on one pair and prior of a loaded world (one row each, planner order).
    ``truth``: the world's :class:`planner.episode.GroundTruth` (start/goal independent);
    ``levels``: its DORI level field."""
    names = level_names(sc)
    mission = pair_mission(sc, pair)
    er = exploration_rate(sc)
    pseed = prior_seed(seed, pair.index)
    prior = prior_mask(np.random.default_rng(pseed), mission.world.n_regions, er)
    rows = []
    for name in planners:
        # seed: a drawing sensing model's (camera-detector) draws, the prior's seed (paired across planners)
        r = run_episode(mission, make_planner(name), prior, sc.view_radius, truth, record=True, seed=pseed)
        row = {**_base(sc, risk_model, pair, pseed, er), **r.metrics(),
               "regions_known": r.regions_known, "false_alarms": r.false_alarms,
               "completion_s": r.steps * float(sc.step_seconds), "levels": ",".join(names)}
        for s in ("reached", "infeasible", "collision", "timeout"):
            row[s] = float(r.status == s)
        secs = seconds_at_levels(levels, r.path, r.modes, float(sc.step_seconds), len(names))
        for lv, v in zip(names, secs):
            row[f"seconds_{lv}"] = float(v)
        row.update(noise_metrics(sc, mission, r.path, r.modes))
        row["detail"] = r.detail
        rows.append(row)
    return rows


def summarise_city(rows: list[dict]) -> list[dict]:
    """Per (world, risk model, planner[, mode]): n, the mean, 95% CI half-width (``<m>_ci95``) of
    every metric over the reached episodes, ``reached`` and a SIL mission's modelled and measured
    seconds (the same flown path, whether it reached the goal or not) over all."""
    keys = ("world", "risk_model", "planner", "mode")
    out = []
    for s, rs in grouped(rows, keys, default="grid"):
        s["n"] = len(rs)
        s["statuses"] = {st: sum(1 for r in rs if r["status"] == st) for st in sorted({r["status"] for r in rs})}
        # the level names in their order (records come back from results.jsonl with sorted keys)
        s["levels"] = str(rs[0]["levels"]).split(",")
        for k in ("noise_model", "time_of_day"):     # the noise model planned with (rows of this change on)
            if k in rs[0]:
                s[k] = rs[0][k]
        secs = [c for c in rs[0] if c.startswith("seconds_")]
        noise = tuple(c for c in NOISE_METRICS if c in rs[0]) + tuple(c for c in rs[0] if c.startswith("layer_share_"))
        for m in ("reached",) + CITY_METRICS + tuple(secs) + noise:
            if m not in rs[0]:
                continue
            # measured vs modelled seconds compare on the path really flown: every mission counts
            every = m == "reached" or m.startswith(("seconds_model_", "seconds_measured_"))
            put_ci95(s, m, [float(r[m]) for r in rs if (r["reached"] or every)])
        out.append(s)
    return out


def _pm(mean: float, half: float, scale: float = 1.0, nd: int = 1) -> str:
    if not math.isfinite(mean):
        return "n/a"
    m = f"{scale * mean:.{nd}f}"
    return f"{m}±{scale * half:.{nd}f}" if math.isfinite(half) else m


def format_city(summary: list[dict], planners: tuple[str, ...], notes: dict[str, str] | None = None) -> str:
    """The city table: one block per (world, risk model), one line per planner."""
    notes = notes or {}
    lines = ["Real cities: mean ± 95% CI over the reached episodes (reach over all); seconds = flight time during "
             "which some private area was seen at >= that DORI level (camera-model level field, same units under "
             "either model); PR the privacy risk alone in the risk model's units (the noise it plans with is not in it); "
             "noise s = flight time with some yard above the noise limit (spherical model, measured under either); "
             "height m = mean flight height"]
    blocks: dict[tuple, dict] = {}
    for s in summary:
        if s.get("mode", "grid") != "grid":
            continue
        blocks.setdefault((s["world"], s["risk_model"]), {})[s["planner"]] = s
    for (world, rm), by in blocks.items():
        any_s = next(iter(by.values()))
        lv = any_s["levels"]
        lines.append("")
        nm = f", noise {any_s['noise_model']} ({any_s.get('time_of_day', 'day')})" if "noise_model" in any_s else ""
        lines.append(f"{world}, {rm} model{nm}{notes.get(world, '')}")
        noise = "noise_seconds_above_limit" in any_s
        head = ["planner", "n", "reach %", "PR"] + [f"{v} s" for v in lv] + (["noise s", "height m"] if noise else []) \
            + ["reconf %", "replan %", "steps", "time s"]
        rows = []
        for p in planners:
            s = by.get(p)
            if s is None:
                continue
            rows.append([p, str(s["n"]), _pm(s["reached"], s["reached_ci95"], 100),
                         _pm(s["risk"], s["risk_ci95"], 1, 2)]
                        + [_pm(s[f"seconds_{v}"], s[f"seconds_{v}_ci95"]) for v in lv]
                        + ([_pm(s["noise_seconds_above_limit"], s["noise_seconds_above_limit_ci95"]),
                            _pm(s["height_mean_m"], s["height_mean_m_ci95"], 1, 0)] if noise else [])
                        + [_pm(s["reconfiguration_rate"], s["reconfiguration_rate_ci95"], 100),
                           _pm(s["replanning_rate"], s["replanning_rate_ci95"], 100),
                           _pm(s["steps"], s["steps_ci95"]), _pm(s["completion_s"], s["completion_s_ci95"], 1, 0)])
        widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
        fmt = "  ".join("{:>%d}" % w if i else "{:<%d}" % w for i, w in enumerate(widths))
        lines += [fmt.format(*head)] + [fmt.format(*r) for r in rows]
    return "\n".join(lines)


def format_city_sim(summary: list[dict], planners: tuple[str, ...], perception: str = "yolo") -> str:
    """The --sim table: per (world, risk model, planner), the SIL missions' measured seconds at each
    DORI level beside the modelled seconds of the same flown path, and the grid episodes'.
    ``perception``: the kind the SIL missions flew with (named in the heading)."""
    by: dict[tuple, dict] = {}
    for s in summary:
        by.setdefault((s["world"], s["risk_model"], s["planner"]), {})[s.get("mode", "grid")] = s
    lines = [f"SIL missions (perception {perception} in the loop) beside their grid episodes: seconds at each DORI level, modelled "
             "(level field on the flown cells and modes) and measured (rendered frames: segmentation + depth)"]
    for (world, rm, p), d in by.items():
        sim = d.get("sim")
        if sim is None:
            continue
        grid = d.get("grid-paired", {})
        lv = sim["levels"]
        lines.append("")
        st = ", ".join(f"{k} {v}" for k, v in sim["statuses"].items())
        lines.append(f"  {world} {rm} {p}: {sim['n']} mission(s) ({st}); steps of the reached ones "
                     f"{_pm(sim['steps'], sim['steps_ci95'])}; grid episodes of the same pairs reached "
                     f"{_pm(grid.get('reached', math.nan), grid.get('reached_ci95', math.nan), 100)} %")
        for v in lv:
            g = grid.get(f"seconds_{v}", math.nan)
            mod = sim.get(f"seconds_model_{v}", math.nan)
            mea = sim.get(f"seconds_measured_{v}", math.nan)
            lines.append(f"    {v:<10} grid episode (reached) {g:7.1f} s   SIL path, modelled {mod:7.1f} s   "
                         "measured " + (f"{mea:7.1f} s" if math.isfinite(mea) else "    n/a"))
    return "\n".join(lines)
