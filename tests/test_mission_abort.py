"""The mission's planner-abort path in the simulator: a world whose regions, once detected,
leave no feasible path. The planner aborts mid-flight; the loop holds, retraces flown cells back
to one whose column down to the ground is free and lands there; the run ends ``infeasible`` and
the flight log and the privacy report say why (scmp_sim/mission/loop.py: adopt_plan, safe_land).

The world (:data:`CORRIDOR`, cells of 10 m, 10 x 1 x 2): a one-cell-wide corridor flown at layer 1
(15 m) from (0, 0, 1) to (9, 0, 1). Below it, x = 2 a low *medium* house (the planner flies past
it with the camera in privacy mode), x = 3..5 and 7 warehouses (obstacles: no column there to
land in), x = 6 a *sparse* house whose r_low (1 cell here, the default is 0.5) covers the corridor
cell above it, (6, 0, 1). The prior map (ER 0) knows no region, so the reference is the straight
corridor; the oracle (view radius 3 cells) sees the sparse house from (4, 0, 1), at step 4, and
then no path exists: the corridor is closed and there is no way round. The vehicle has braked in
(4, 0, 1) (2.9 m past its centre, well short of the zone at x >= 60 m), flies back over 3 and 2
(warehouse and house below) to (1, 0, 1), whose column is free, and lands.
"""

from __future__ import annotations

import html
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from planner.episode import GroundTruth
from planner.exact import Infeasible
from planner.online import Knowledge, solve_full

from scmp_sim.assembly import RunSpec, assemble_run
from scmp_sim.cli import main
from scmp_sim.outputs.flightlog import FlightLog, read_log
from scmp_sim.outputs.report import ReportCollector, privacy_report, write_privacy_report, write_summary
from scmp_sim.world.scenario import scenario_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CORRIDOR = """\
name = "abort-corridor"
description = "A corridor closed by a house's r_low zone once the house is seen: the planner must abort"

[source]
kind = "boxes"

[[source.boxes]]          # x = 2: a low house the corridor passes over (privacy mode)
min = [20.0, 0.0]
max = [30.0, 10.0]
height = 6.0
class = "medium"

[[source.boxes]]          # x = 3..5: warehouses
min = [30.0, 0.0]
max = [60.0, 10.0]
height = 10.0
class = "obstacle"

[[source.boxes]]          # x = 6: the house whose r_low zone closes the corridor
min = [60.0, 0.0]
max = [70.0, 10.0]
height = 6.0
class = "sparse"

[[source.boxes]]          # x = 7: a warehouse
min = [70.0, 0.0]
max = [80.0, 10.0]
height = 10.0
class = "obstacle"

[grid]
cell_size = 10.0
shape = [10, 1, 2]
origin = [0.0, 0.0]
start = [0, 0, 1]
goal = [9, 0, 1]

[mission]
t_b = 12
exploration_rate = 0.0    # the prior map knows no region: the reference is the straight corridor
view_radius = 3.0
seed = 0
cruise_speed = 5.0

[risk_classes.sparse]     # r_low 1 cell: the zone reaches the corridor cell above the house
h = 8.0
r_low = 1.0
r_high = 2.0
"""

START, GOAL = (0, 0, 1), (9, 0, 1)
ABORT_STEP, ABORT_CELL, LANDING_CELL = 4, (4, 0, 1), (1, 0, 1)
PLANNERS = ("scmp", "pp", "sc", "exact", "exact-nocam")


def corridor():
    return scenario_from_dict(tomllib.loads(CORRIDOR), "abort-corridor", "test", None)


@dataclass
class Flight:
    planner: str
    sc: object
    res: object
    state: object                  # the vehicle's state after the run (before it was closed)
    events: list                   # the vehicle's events
    records: list[dict]            # the flight log's records
    report: dict                   # privacy_report.json as written
    html: str                      # privacy_report.html as written

    def abort(self) -> dict:
        plans = [p for p in self.records if p["kind"] == "plan" and p["phase"] == "abort"]
        assert len(plans) == 1, [p["phase"] for p in self.records if p["kind"] == "plan"]
        return plans[0]

    def poses_after_abort(self) -> list[dict]:
        t = self.abort()["t"]
        return [p for p in self.records if p["kind"] == "pose" and p["t"] >= t]

    def outbound(self) -> list[tuple[int, int, int]]:
        """The cells flown up to the abort, the start first."""
        t = self.abort()["t"]
        return [START] + [tuple(r["cell"]) for r in self.records if r["kind"] == "step" and r["t"] <= t]


def cell_of(sc, position) -> tuple[int, int, int]:
    origin = np.array([*sc.grid.spec.origin, 0.0])
    return tuple(int(v) for v in np.floor((np.asarray(position, dtype=float) - origin) / sc.cell_size))


def column_free(sc, c) -> bool:
    return not sc.mission.world.obstacles[c[0], c[1], :c[2]].any()


def _fly(planner: str, out: Path, cache: Path) -> Flight:
    sc = corridor()
    spec = RunSpec(planner=planner, perception="oracle", cache_dir=str(cache))
    collector = ReportCollector()
    with assemble_run(sc, spec, subscribers=(FlightLog(out / "flight_log.jsonl"), collector)) as run:
        res = run.fly()
        state, events = run.vehicle.state(), run.vehicle.events()
    write_summary(out, res.summary)
    log = read_log(out / "flight_log.jsonl")
    assert log.bad_lines == 0
    # the report from the log as written equals the live one (from the bus)
    assert json.loads(json.dumps(privacy_report(collector.records), default=str)) == \
        json.loads(json.dumps(privacy_report(log.records), default=str))
    pj, ph = write_privacy_report(out, log.records)
    return Flight(planner, sc, res, state, events, log.records, json.loads(pj.read_text()), ph.read_text())


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    cache = tmp_path_factory.mktemp("meshes")
    done: dict[str, Flight] = {}

    def get(planner: str) -> Flight:
        if planner not in done:
            done[planner] = _fly(planner, tmp_path_factory.mktemp(planner.replace("-", "_")), cache)
        return done[planner]
    return get


def test_the_world_is_infeasible_only_once_the_house_is_known():
    """The design's premises, on the grid: a free reference on the prior map; with the sparse
    house known, no path from any corridor cell before it; the landing column at x = 1."""
    sc = corridor()
    m, w = sc.mission, sc.mission.world
    assert w.n_regions == 2 and not sc.prior.any()
    names = {tuple(int(v) for v in c): w.risk_classes[int(k)].name for c, k in zip(w.region_centres, w.region_classes)}
    assert names == {(2, 0, 0): "medium", (6, 0, 0): "sparse"}
    truth = GroundTruth(m)
    assert truth.forbidden[6, 0, 1] and truth.forbidden[:, 0, 1].sum() == 1
    prior = Knowledge(w, m.camera, np.zeros(w.n_regions, dtype=bool))
    ref = solve_full(m, prior, START, 0, with_camera=False)
    assert not isinstance(ref, Infeasible) and ref.steps == 9
    full = Knowledge(w, m.camera, np.ones(w.n_regions, dtype=bool))
    for x in range(6):
        assert isinstance(solve_full(m, full, (x, 0, 1), x, with_camera=True), Infeasible)
    assert [column_free(sc, (x, 0, 1)) for x in range(10)] == [True, True] + [False] * 6 + [True, True]


@pytest.mark.parametrize("planner", PLANNERS)
def test_abort_ends_infeasible_and_lands_on_a_free_column(flights, planner):
    f = flights(planner)
    sc, res, s = f.sc, f.res, f.res.summary
    assert res.status == "infeasible", res.detail
    assert res.detail.startswith(f"planner aborted at step {ABORT_STEP}: ")
    assert res.detail.endswith(f"; landed at cell {LANDING_CELL}")
    # it flew the reference (the straight corridor) until the house was seen
    assert [tuple(c) for c in res.reference] == [(x, 0, 1) for x in range(10)]
    assert f.outbound() == [(x, 0, 1) for x in range(ABORT_STEP + 1)]
    assert [tuple(c) for c in res.cells[:ABORT_STEP + 1]] == f.outbound()
    assert not s["reached"] and not s["crashed"] and s["completion_time_s"] is None and not s["within_budget"]
    assert s["regions_detected_in_flight"] == 2
    # landed: on the ground, disarmed, no crash, no vehicle event but take-off and touchdown
    st = f.state
    assert not st.airborne and not st.armed and not st.crashed
    assert st.position[2] < 0.5
    assert [e.kind for e in f.events] == ["takeoff", "landed"]
    # ... in the column of the landing cell, which is free down to the ground
    landed = cell_of(sc, st.position)
    assert landed[:2] == LANDING_CELL[:2] and column_free(sc, LANDING_CELL)
    assert [r["event"] for r in f.records if r["kind"] == "vehicle"] == ["takeoff", "landed"]


@pytest.mark.parametrize("planner", PLANNERS)
def test_the_vehicle_holds_then_retraces_flown_cells(flights, planner):
    f = flights(planner)
    sc = f.sc
    truth = GroundTruth(sc.mission)
    poses = [p for p in f.records if p["kind"] == "pose"]
    # never in a building or an r_low zone, braking and retracing included
    for p in poses:
        c = cell_of(sc, p["position"])
        assert all(0 <= c[i] < sc.mission.world.shape[i] for i in range(3)), (p["t"], p["position"])
        assert not truth.forbidden[c], (p["t"], c)
    after = f.poses_after_abort()
    # hold: it stops in the cell where the planner aborted (the first cell after the abort) ...
    assert cell_of(sc, after[0]["position"]) == ABORT_CELL
    assert min(np.linalg.norm(p["velocity"]) for p in after if cell_of(sc, p["position"]) == ABORT_CELL) < 1.0
    # ... then flies back over the cells it came by, in reverse, to the first free column, and
    # straight down there
    flown = f.outbound()[::-1]
    k = next(i for i, c in enumerate(flown) if column_free(sc, c))
    land = flown[k]
    expected = flown[:k + 1] + [(land[0], land[1], z) for z in range(land[2] - 1, -1, -1)]
    assert land == LANDING_CELL and k == ABORT_STEP - LANDING_CELL[0]
    visited = []
    for p in after:
        c = cell_of(sc, p["position"])
        if not visited or visited[-1] != c:
            visited.append(c)
    assert visited == expected
    assert abs(after[-1]["velocity"][2]) < 0.2 and after[-1]["position"][2] < 0.5


@pytest.mark.parametrize("planner", PLANNERS)
def test_log_and_report_say_why(flights, planner):
    f = flights(planner)
    res, recs = f.res, f.records
    ab = f.abort()
    assert ab["step"] == ABORT_STEP and ab["detail"]
    if planner == "sc":
        assert "SC does not replan" in ab["detail"]
    else:
        assert ab["detail"].startswith("infeasible (goal unreachable)") and f"from {ABORT_CELL}" in ab["detail"]
    # the detection that closed the corridor came at the abort step, just before the abort
    sparse = next(r["index"] for r in recs[0]["regions"] if r["cls"] == "sparse")
    mu = [r for r in recs if r["kind"] == "map_update" and sparse in r["known_regions"]]
    assert len(mu) == 1 and mu[0]["step"] == ABORT_STEP and recs.index(mu[0]) < recs.index(ab)
    # run_ended: status and detail, the planner's reason and where it landed
    end = recs[-1]
    assert end["kind"] == "run_ended" and end["status"] == "infeasible"
    assert end["detail"] == res.detail == f"planner aborted at step {ABORT_STEP}: {ab['detail']}; landed at cell " \
                                          f"{LANDING_CELL}"
    assert end["summary"]["detail"] == res.detail
    # the privacy report: the status and why, and when the blocking house was seen
    assert f.report["run"]["status"] == "infeasible" and f.report["run"]["detail"] == res.detail
    reg = next(r for r in f.report["regions"] if r["index"] == sparse)
    assert reg["detected_step"] == ABORT_STEP and reg["accrued_risk"] == 0.0
    assert "infeasible" in f.html and html.escape(res.detail) in f.html


def test_scmp_reconfigured_the_camera_before_the_abort(flights):
    """Phase 2 ran before the abort: the medium house is passed in privacy mode (the retrace
    tests below are about what happens to that protection on the way back)."""
    f = flights("scmp")
    assert f.res.modes[:ABORT_STEP + 1].tolist() == [0, 1, 1, 1, 0]
    assert "phase2" in {p["phase"] for p in f.records if p["kind"] == "plan"}


def test_cli_run_reports_the_abort(tmp_path, capsys):
    """`scmp-sim run WORLD.toml`: exit 1 (not reached), the screen, summary.json and the
    privacy report (JSON and HTML) say infeasible and why."""
    world = tmp_path / "abort-corridor.toml"
    world.write_text(CORRIDOR)
    out = tmp_path / "run"
    rc = main(["run", str(world), "--perception", "oracle", "--out", str(out), "--no-progress", "--no-html",
               "--no-video", "--cache-dir", str(tmp_path / "cache")])
    cap = capsys.readouterr()
    assert rc == 1, cap.err
    assert f"INFEASIBLE (planner aborted at step {ABORT_STEP}: infeasible (goal unreachable)" in cap.out
    assert f"landed at cell {LANDING_CELL})" in cap.out and "crash: no" in cap.out
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "infeasible" and s["detail"].startswith(f"planner aborted at step {ABORT_STEP}")
    rep = json.loads((out / "privacy_report.json").read_text())
    assert rep["run"]["status"] == "infeasible" and rep["run"]["detail"] == s["detail"]
    assert html.escape(s["detail"]) in (out / "privacy_report.html").read_text()
    assert read_log(out / "flight_log.jsonl").records[-1]["detail"] == s["detail"]


# After an abort the loop flies back protectively, counts what it flies, and says 'hold'
# (scmp_sim/mission/loop.py, _Run.safe_land).


def test_the_retrace_keeps_the_camera_protective(flights):
    """Flying back past the medium house (flown out in privacy mode) the camera must protect it
    again: in every cell after the abort where the true nominal risk is > 0 the commanded mode is
    the least risky one."""
    f = flights("scmp")
    truth = GroundTruth(f.sc.mission)
    names = [m.name for m in f.sc.mission.camera.modes]
    risky = 0
    for p in f.poses_after_abort():
        c = cell_of(f.sc, p["position"])
        if truth.fields[0][c] > 0:
            risky += 1
            assert p["camera_mode"] == names[int(np.argmin(truth.fields[:, c[0], c[1], c[2]]))], (p["t"], c)
    assert risky > 0


def test_the_retrace_is_counted_as_flown(flights):
    f = flights("scmp")
    steps = [r for r in f.records if r["kind"] == "step"]
    back = [tuple(r["cell"]) for r in steps if r["t"] > f.abort()["t"]]
    assert back == [(x, 0, 1) for x in range(ABORT_CELL[0] - 1, LANDING_CELL[0] - 1, -1)]
    assert f.res.summary["pr"] == pytest.approx(sum(r["risk_step"] for r in steps))
    assert math.isclose(f.res.summary["pr"], steps[-1]["risk_total"])


def test_pose_samples_after_the_abort_say_hold(flights):
    f = flights("scmp")
    after = f.poses_after_abort()[1:]          # the first may be the sample taken at the abort step
    assert after and {p["phase"] for p in after} == {"hold"}
