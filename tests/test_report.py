"""The privacy report, checked against the flight log it is built from."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from planner.model import RiskClass
from planner.risk import pr
from scmp_sim.mission.events import EventBus
from scmp_sim.outputs.flightlog import FlightLog, read_log
from scmp_sim.mission.loop import run_mission
from scmp_sim.sensing.oracle import OraclePerception
from scmp_sim.outputs.report import (
    ReportCollector,
    privacy_report,
    render_html,
    write_privacy_report,
    write_summary,
)
from scmp_sim.sim.vehicle import sim_vehicle_for
from scmp_sim.world.scenario import load_scenario


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    sc = load_scenario("random-10")
    bus = EventBus()
    bus.subscribe(FlightLog(d / "flight_log.jsonl"))
    col = ReportCollector()
    bus.subscribe(col)
    v = sim_vehicle_for(sc, cache_dir=d / "cache", control_hz=60)
    try:
        res = run_mission(sc, v, OraclePerception(sc), "scmp", bus, perception_name="oracle")
    finally:
        bus.close()
        v.close()
    write_summary(d, res.summary)
    pj, ph = write_privacy_report(d, col.records)
    return sc, res, read_log(d / "flight_log.jsonl").records, json.loads(pj.read_text()), ph.read_text()


def test_report_from_the_log_equals_the_live_one(run):
    _, _, records, rep, _ = run
    assert json.loads(json.dumps(privacy_report(records))) == rep


def test_per_region_risk_recomputed_from_the_log(run):
    sc, res, records, rep, _ = run
    w = sc.mission.world
    ws = sc.mission.camera.ws
    steps = [r for r in records if r["kind"] == "step"]
    total = 0.0
    for reg in rep["regions"]:
        rc = w.risk_classes[int(w.region_classes[reg["index"]])]
        c = np.array(reg["cell"], dtype=float)
        mine = sum(pr(float(np.linalg.norm(np.array(s["cell"]) - c)), RiskClass(rc.name, rc.h, rc.r_low, rc.r_high),
                      float(ws[s["mode_index"]])) for s in steps)
        assert reg["accrued_risk"] == pytest.approx(mine, abs=1e-9)
        total += mine
    assert rep["totals"]["accrued_risk"] == pytest.approx(res.summary["pr"])
    assert total == pytest.approx(res.summary["pr"])
    assert rep["run"]["status"] == "goal" and rep["run"]["planner"] == "SC-MP"


def test_distances_times_modes_and_detection_from_the_log(run):
    sc, res, records, rep, _ = run
    poses = [r for r in records if r["kind"] == "pose"]
    steps = [r for r in records if r["kind"] == "step"]
    P = np.array([p["position"] for p in poses] + [s["position"] for s in steps])
    dt = 1.0 / 5.0
    ups = [r for r in records if r["kind"] == "map_update"]
    entered = 0
    for reg in rep["regions"]:
        c = np.array(reg["centre_m"])
        d = np.linalg.norm(P - c, axis=1)
        assert reg["min_distance_m"] == pytest.approx(d.min(), abs=0.01)
        dp = np.linalg.norm(np.array([p["position"] for p in poses]) - c, axis=1)
        ins = dp <= reg["r_high_m"]
        assert reg["time_inside_r_high_s"] == pytest.approx(ins.sum() * dt)
        modes = {}
        for p, i in zip(poses, ins):
            if i:
                modes[p["camera_mode"]] = modes.get(p["camera_mode"], 0.0) + dt
        assert reg["camera_inside_s"] == pytest.approx(modes)
        entered += ins.any()
        if reg["known_before_flight"]:
            assert reg["detected"] == "before flight"
            assert bool(sc.prior[reg["index"]])
        else:
            first = next((u for u in ups if reg["index"] in u["known_regions"]), None)
            if first is None:
                assert reg["detected"] == "never"
            else:
                assert reg["detected_t_s"] == first["t"] and reg["detected_step"] == first["step"]
    assert entered > 0          # random-10 is dense: SC-MP flies inside some r_high spheres
    # the camera was reconfigured inside some region (SC-MP's phase 2)
    assert any("privacy" in reg["camera_inside_s"] for reg in rep["regions"])
    assert rep["totals"]["regions_detected_in_flight"] == res.summary["regions_detected_in_flight"]


def test_html_is_self_contained_and_lists_the_regions(run):
    _, _, records, rep, page = run
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)   # nothing fetched from outside
    assert "<script" not in page
    assert "<svg" in page
    risky = [r for r in rep["regions"] if (r["accrued_risk"] or 0) > 0]
    assert risky
    for r in risky:
        assert f"<td class='n'>{r['index']}</td>" in page
    assert render_html(rep, records) == page


def test_a_sphere_run_keeps_the_r_high_layout(run):
    """The paper's model (r_high spheres, by the registry's capabilities): the page leads with PR
    and the time inside the spheres, draws one r_high circle per region, no yards."""
    _, _, records, rep, page = run
    assert rep["totals"]["risk_model"] == "sphere"
    summary = page.split("<h2>Summary</h2>", 1)[1].split("</table>", 1)[0]
    heads = re.findall(r"<th style='text-align:left'>(.*?)</th>", summary)
    assert heads[0] == "accrued privacy risk (PR, eq 2)" and "time inside some r_high sphere" in heads
    t = rep["totals"]["time_inside_any_r_high_s"]
    assert f"time inside some r_high sphere</th><td class='n'>{t:.1f} s" in page
    s = 520 / (max(records[0]["grid_shape"][:2]) * records[0]["cell_size_m"])
    radii = [float(x) for x in re.findall(r'<circle [^>]*r="([\d.]+)" fill="#[0-9a-f]+" fill-opacity="0.25"', page)]
    assert radii == [pytest.approx(max(1.5, r["r_high_m"] * s), abs=0.06) for r in rep["regions"]]
    assert 'class="yard"' not in page and "Houses by exposure" not in page
    assert "noise" not in page.lower() and "dBA" not in page


def test_noise_columns_appear_in_the_sphere_page_only_with_the_keys(run):
    _, _, records, rep, page = run
    nrep = json.loads(json.dumps(rep))
    for r in nrep["regions"]:
        r["noise_max_dba"] = 50.0 + r["index"] * 1.5
        r["noise_seconds_above_limit"] = 2.0 * r["index"]
    nrep["totals"]["noise"] = {"model": "spherical-spreading", "limit_dba": 50.0, "source_lwa_db": 92.2,
                               "time_of_day": "night", "seconds_nearest_yard_above_limit": 7.25}
    noisy = render_html(nrep, records)
    assert "time the nearest yard was above the noise limit (50 dBA, night)</th><td class='n'>7.2 s" in noisy
    loudest = max(r["noise_max_dba"] for r in nrep["regions"])
    assert f"loudest drone noise at any yard</th><td class='n'>{loudest:.1f} dBA" in noisy
    assert "<th>accrued risk</th><th>max noise (dBA)</th><th>s above 50 dBA, night</th><th>detected</th>" in noisy
    table = noisy.split("<h2>Regions approached", 1)[1]
    for r in (x for x in nrep["regions"] if (x["accrued_risk"] or 0) > 0):
        row = re.search(rf"<tr><td class='n'>{r['index']}</td>(.*?)</tr>", table).group(1)
        assert f"<td class='n'>{r['noise_max_dba']:.1f}</td><td class='n'>{r['noise_seconds_above_limit']:.1f}</td>" \
            in row
    # the rest of the page is today's: remove the noise rows and cells and it is the page without the keys
    bare = re.sub(r"<tr><th style='text-align:left'>(time the nearest yard|loudest drone|noise model)[^\n]*\n",
                  "", noisy)
    bare = re.sub(r"<th>max noise \(dBA\)</th><th>s above [^<]*</th>", "", bare)
    bare = re.sub(r"(<td class='n'>[^<]*</td>)<td class='n'>[\d.–]+</td><td class='n'>[\d.–]+</td>"
                  r"(<td>(before|never|t =))", r"\1\2", bare)
    assert bare == page
