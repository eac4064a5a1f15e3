"""Measured privacy exposure through a run's outputs: a real SIL run (PyBullet M100, the oracle,
SC-MP, assembled by scmp_sim.assembly) measures every rendered frame with the exposure meter
(scmp_sim.sensing.exposure_meter) and publishes FrameExposed; the flight log holds each one, the
privacy report's per-region max px/m and seconds at each DORI level are recomputed here from the
log, the HTML report shows them and the video HUD the frame's level. Also the flown-mode
tie-break of the mission loop (nominal and reduced share a gimbal pitch).

Worlds: field-10m (the paper's 10 m outdoor test: 4 houses, 1 m cells, flown 1.5 m up, so the
nadir camera sees their yards at the highest level; sphere model): about 2 s of flying; and the
embedded default city of ``scmp-sim run`` with the camera model and only the nadir modes
(SC-MP flies some cells in the reduced mode, whose gimbal pitch is nominal's): about 15 s, and
15 s more the first time on a machine, to compute and cache its stencils."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scmp_sim.assembly import RunSpec, assemble_run, make_exposure_meter
from scmp_sim.mission.events import FrameExposed
from scmp_sim.mission.loop import flown_mode
from scmp_sim.outputs.flightlog import FlightLog, read_log
from scmp_sim.outputs.report import ReportCollector, privacy_report, render_html, write_privacy_report
from scmp_sim.outputs.video import DORI_COLOURS, VideoRecorder
from scmp_sim.vehicle.camera_modes import mode_pitches_rad
from scmp_sim.vehicle.camera_modes import load_camera_modes
from scmp_sim.world.defaults import flight_default_data
from scmp_sim.world.scenario import load_scenario, scenario_from_dict


class Events:
    """Keeps every live event (with the frames' pixels), for the video check."""

    def __init__(self) -> None:
        self.events: list = []

    def on_event(self, ev) -> None:
        self.events.append(ev)


def _fly(sc, d):
    spec = RunSpec(planner="scmp", perception="oracle", cache_dir=str(d / "cache"))
    live, col = Events(), ReportCollector()
    with assemble_run(sc, spec, subscribers=(FlightLog(d / "flight_log.jsonl"), col, live)) as r:
        assert r.meter is not None
        res = r.fly()
    log = read_log(d / "flight_log.jsonl")
    assert log.bad_lines == 0
    pj, ph = write_privacy_report(d, log.records)
    return sc, res, live.events, col.records, log, json.loads(pj.read_text()), ph.read_text()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _fly(load_scenario("field-10m"), tmp_path_factory.mktemp("exposure"))


def nadir_only_city():
    """The embedded default city of ``scmp-sim run`` planned with the camera model and only the
    two nadir modes, nominal and reduced (same gimbal pitch, 3840 vs 416 px recorded): SC-MP
    must reconfigure to reduced where it cannot detour."""
    modes = load_camera_modes()
    doc = flight_default_data(0)
    doc["camera"] = {"modes": [{"name": n, "ws": modes[n].ws} for n in ("nominal", "reduced")], "nominal": "nominal"}
    doc["risk"] = {"model": "camera"}
    return scenario_from_dict(doc, "nadir-only", "<tests/test_exposure_outputs.py>", None)


@pytest.fixture(scope="module")
def city_run(tmp_path_factory):
    return _fly(nadir_only_city(), tmp_path_factory.mktemp("city"))


def test_every_rendered_frame_is_measured_in_the_mode_flown(run):
    sc, res, events, _, log, _, _ = run
    assert res.status == "goal", res.detail
    frames = [e for e in events if e.kind == "frame"]
    exposed = [e for e in events if isinstance(e, FrameExposed)]
    assert len(frames) == res.summary["frames"] == res.summary["frames_measured"] == len(exposed) > 5
    # each FrameExposed follows its FrameCaptured, same step and time
    for i, e in enumerate(events):
        if isinstance(e, FrameExposed):
            assert events[i - 1].kind == "frame" and events[i - 1].step == e.step and events[i - 1].t == e.t
    assert 0 < res.summary["measure_time_mean_s"] < 1.0      # timed (the meter tests its own speed)
    # the mode measured is the mode flown into the cell the frame was taken in (nominal at the start)
    flown = {0: "nominal"} | {s["step"]: s["camera_mode"] for s in log.of_kind("step")}
    assert [e.exposure.mode for e in exposed] == [flown[e.step] for e in exposed]
    # the yards below are seen, most at the highest level (1.5 m up, nadir)
    assert any(e.exposure.top_level == "identify" for e in exposed)
    assert all(set(e.exposure.regions.tolist()) <= set(range(sc.mission.world.n_regions)) for e in exposed)


def test_the_flight_log_holds_each_exposure_compactly(run):
    _, _, events, _, log, _, _ = run
    exposed = [e for e in events if isinstance(e, FrameExposed)]
    recs = log.of_kind("exposure")
    assert len(recs) == len(exposed)
    for e, r in zip(exposed, recs):
        x = e.exposure
        assert set(r) == {"kind", "t", "step", "mode", "levels", "regions", "max_px_per_m", "level"}
        assert r["t"] == pytest.approx(e.t) and r["step"] == e.step and r["mode"] == x.mode
        assert r["levels"] == list(x.levels) == ["detect", "observe", "recognise", "identify"]
        assert r["regions"] == x.regions.tolist()
        assert r["level"] == x.level_index.tolist()
        np.testing.assert_allclose(r["max_px_per_m"], x.max_px_per_m, atol=0.006)
    assert log.records[0]["risk_model"] == "sphere"


def _recompute(recs: list[dict], t_end: float, step_s: float, n: int, levels: list[str]):
    """Seconds at each level per region and for the run, and max px/m, straight from the log."""
    secs = {r: dict.fromkeys(levels, 0.0) for r in range(n)}
    any_s = dict.fromkeys(levels, 0.0)
    max_px: dict[int, float] = {}
    for i, fr in enumerate(recs):
        dt = (recs[i + 1]["t"] - fr["t"]) if i + 1 < len(recs) else min(t_end - fr["t"], step_s)
        for rid, px, lv in zip(fr["regions"], fr["max_px_per_m"], fr["level"]):
            max_px[rid] = max(max_px.get(rid, -1.0), px)
            for name in levels[:lv + 1]:
                secs[rid][name] += dt
        top = max(fr["level"], default=-1)
        for name in levels[:top + 1]:
            any_s[name] += dt
    return secs, any_s, max_px


def test_privacy_report_exposure_matches_the_log(run):
    sc, res, _, live_records, log, rep, _ = run
    assert json.loads(json.dumps(privacy_report(live_records))) == rep      # live == from the log
    recs = log.of_kind("exposure")
    levels = recs[0]["levels"]
    rs = log.records[0]
    end = log.of_kind("run_ended")[0]
    secs, any_s, max_px = _recompute(recs, end["t"], rs["step_seconds"], len(rep["regions"]), levels)
    assert rep["exposure"]["measured"] and rep["exposure"]["levels"] == levels
    tot = rep["totals"]
    assert tot["risk_model"] == sc.risk_model == "sphere"
    assert tot["exposure_frames"] == len(recs)
    assert tot["regions_seen"] == len(max_px) >= 2
    for name in levels:
        assert tot["seconds_any_region_at_level"][name] == pytest.approx(any_s[name], abs=1e-3)
    assert tot["seconds_any_region_at_level"]["detect"] > 5.0
    for r in rep["regions"]:
        i = r["index"]
        if i in max_px:
            assert r["max_px_per_m"] == pytest.approx(max_px[i], abs=0.01)
            assert r["frames_seen"] == sum(i in fr["regions"] for fr in recs)
            assert r["top_level"] == levels[max(lv for fr in recs for rid, lv in zip(fr["regions"], fr["level"])
                                                if rid == i)]
        else:
            assert r["max_px_per_m"] is None and r["frames_seen"] == 0 and r["top_level"] is None
        for name in levels:
            assert r["seconds_at_level"][name] == pytest.approx(secs[i][name], abs=1e-3)
        # cumulative: at or above a level never lasts longer than at or above a lower one
        v = [r["seconds_at_level"][name] for name in levels]
        assert all(a >= b for a, b in zip(v, v[1:]))
    # the per-frame intervals cover the measured flight once: a region's time is at most the run's
    assert max(r["seconds_at_level"]["detect"] for r in rep["regions"]) <= tot["seconds_any_region_at_level"]["detect"]


def test_the_html_report_shows_the_top_regions_and_totals(run):
    _, _, _, _, _, rep, page = run
    assert "Measured exposure" in page and "risk model the planner used" in page
    seen = sorted((r for r in rep["regions"] if r["frames_seen"]), key=lambda r: -r["max_px_per_m"])
    for r in seen:
        assert f"{r['max_px_per_m']:.1f}" in page
    t = rep["totals"]["seconds_any_region_at_level"]["identify"]
    assert f"time with some region at identify or higher</th><td class='n'>{t:.1f} s" in page
    assert "<script" not in page


def test_a_run_without_measured_frames_says_so(run):
    _, _, _, _, log, _, _ = run
    recs = [r for r in log.records if r.get("kind") != "exposure"]
    rep = privacy_report(recs)
    assert not rep["exposure"]["measured"] and rep["totals"]["exposure_frames"] == 0
    assert all(r["max_px_per_m"] is None and r["seconds_at_level"] == {} for r in rep["regions"])
    assert "No frame was measured" in render_html(rep, recs)


def test_grid_worlds_have_no_meter():
    assert make_exposure_meter(load_scenario("grid_detour")) is None


def test_the_video_hud_shows_the_frames_dori_level(run, tmp_path):
    _, _, events, _, _, _, _ = run
    rec = VideoRecorder(tmp_path / "v.mp4", size=(640, 360))
    shown = []
    last_pose = None
    for ev in events:
        rec.on_event(ev)
        if ev.kind == "pose":
            last_pose = ev
        if isinstance(ev, FrameExposed):
            assert rec.dori == (ev.exposure.top_level or "none")
            shown.append(rec.dori)
    rec.close()
    assert "identify" in shown and rec.frames_written > 10
    # the level is drawn top right, in its colour; without a measured frame nothing is drawn there
    rec.dori = "identify"
    with_level = rec.compose(last_pose)
    rec.dori = None
    without = rec.compose(last_pose)
    box = (slice(24, 44), slice(640 - 160, 640))
    diff = np.any(with_level[box] != without[box], axis=2)
    assert diff.sum() > 30
    col = np.array(DORI_COLOURS["identify"])
    near = np.abs(with_level[box].astype(int) - col).sum(axis=2) < 40
    assert (near & diff).sum() > 5


def test_the_city_measures_the_reduced_mode_it_flies(city_run):
    """Nominal and reduced share the nadir pitch: the mode flown (and measured) must be the one
    commanded, not the first of the two (the tie-break); the reduced mode's 416 px recording
    resolves 416 / 3840 of nominal's density."""
    sc, res, events, live_records, log, rep, page = city_run
    assert res.status == "goal", res.detail
    assert sc.risk_model == "camera" and rep["totals"]["risk_model"] == "camera"
    commanded = {e.mode for e in events if e.kind == "camera_mode"}
    assert "reduced" in commanded
    flown = {0: "nominal"} | {s["step"]: s["camera_mode"] for s in log.of_kind("step")}
    exposed = [e for e in events if isinstance(e, FrameExposed)]
    assert len(exposed) == res.summary["frames"] > 50
    assert [e.exposure.mode for e in exposed] == [flown[e.step] for e in exposed]
    assert "reduced" in {e.exposure.mode for e in exposed}
    meter = make_exposure_meter(sc)
    frames = {id(e.exposure): events[i - 1].frame for i, e in enumerate(events) if isinstance(e, FrameExposed)}
    for e in exposed:
        if e.exposure.mode == "reduced" and len(e.exposure.regions):
            again = meter.measure(frames[id(e.exposure)], "nominal")
            np.testing.assert_allclose(e.exposure.max_px_per_m * 3840 / 416, again.max_px_per_m, rtol=1e-9)
    # the report is the log's, and names the camera model's measured exposure beside the sphere split
    assert json.loads(json.dumps(privacy_report(live_records))) == rep
    assert rep["totals"]["regions_seen"] > 0 and "camera model" in rep["method"]
    assert "planned with the <b>camera</b> model" in page


def test_flown_mode_prefers_the_commanded_then_the_last_mode_among_tied_pitches():
    names = ("nominal", "reduced", "privacy")
    pitch = np.array(mode_pitches_rad(names))
    assert pitch[0] == pitch[1] and pitch[2] > pitch[0]       # nominal and reduced are both nadir
    nadir = -math.pi / 2 + 0.01
    assert flown_mode(nadir, pitch, commanded=1, last=0) == 1   # reduced commanded: reduced
    assert flown_mode(nadir, pitch, commanded=0, last=1) == 0   # nominal commanded: nominal
    # privacy commanded, gimbal still near nadir (turning): the last flown nadir mode
    assert flown_mode(nadir, pitch, commanded=2, last=1) == 1
    assert flown_mode(nadir, pitch, commanded=2, last=0) == 0
    assert flown_mode(nadir, pitch, commanded=2, last=2) == 0   # neither tied: the first
    # no tie: the nearest pitch, whatever was commanded
    assert flown_mode(math.radians(29.0), pitch, commanded=1, last=1) == 2
    assert flown_mode(math.radians(-80.0), pitch, commanded=2, last=2) == 0


def test_the_video_hud_shows_the_noise_at_the_nearest_yard(run, tmp_path):
    """The HUD's noise line: the level at the nearest yard (the noise model's, computed from the
    pose), red above the rated limit; absent without a noise function."""
    import functools

    from scmp_sim.world.defaults import load_world
    from scmp_sim.world.noise import level_at_nearest_yard

    _, _, events, _, _, _, _ = run
    pose = next(ev for ev in events if ev.kind == "pose")
    yards = load_world(None, risk_model="camera").private_areas()
    at = functools.partial(level_at_nearest_yard, areas=yards)
    level, _ = at(np.asarray(pose.position, dtype=float))
    box = (slice(44, 64), slice(640 - 260, 640))
    plain = VideoRecorder(tmp_path / "a.mp4", size=(640, 360)).compose(pose)
    quiet = VideoRecorder(tmp_path / "b.mp4", size=(640, 360), noise_at=at, noise_limit_dba=level + 10).compose(pose)
    loud = VideoRecorder(tmp_path / "c.mp4", size=(640, 360), noise_at=at, noise_limit_dba=level - 10).compose(pose)
    assert np.any(quiet[box] != plain[box], axis=2).sum() > 30          # the line is drawn
    red = np.array((255, 80, 60))
    def reddish(img):
        return int((np.abs(img[box].astype(int) - red).sum(axis=2) < 60).sum())
    assert reddish(loud) > 5 * max(1, reddish(quiet))                    # red only above the limit
