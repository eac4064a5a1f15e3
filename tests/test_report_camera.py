"""The privacy report speaks the model the run used (issue 25, point 2): a real ``scmp-sim run``
of the embedded default world (the camera risk model, oracle perception, no video or 3-D view:
about 12 s warm, 40 s more the first time on a machine to build and cache the camera stencils)
writes an HTML report that leads with the seconds some yard was in view at each DORI level and
the highest px/m, draws one polygon per yard coloured by its worst level (no r_high circles) and
lists the houses by exposure. The noise model's figures (columns, headline rows) appear only when
the report data holds them: here put into this real run's report, the renderer's real input."""

from __future__ import annotations

import copy
import html
import json
import re

import pytest

from scmp_sim.cli import main
from scmp_sim.cli.worlds import load_world
from scmp_sim.outputs.flightlog import read_log
from scmp_sim.outputs.report import DORI_HEX, NoiseContext, add_noise, privacy_report, render_html
from scmp_sim.outputs.viewer.browser import colour_fraction, find_chromium, page_requests, screenshot


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("camera-report") / "run"
    # without the noise model in the plan: a low flight, whose yards reach every DORI level (the
    # page's colours all drawn); the report measures what the yards heard all the same
    rc = main(["run", "--perception", "oracle", "--noise-model", "none", "--no-video", "--no-html", "--no-progress",
               "--out", str(out)])
    assert rc == 0
    rep = json.loads((out / "privacy_report.json").read_text())
    page = (out / "privacy_report.html").read_text()
    records = read_log(out / "flight_log.jsonl").records
    sc = load_world(None, risk_model="camera")
    assert sc.name == rep["run"]["world"]
    return out, rep, page, records, sc


def _summary_rows(page: str) -> list[tuple[str, str]]:
    table = page.split("<h2>Summary</h2>", 1)[1].split("</table>", 1)[0]
    return re.findall(r"<tr><th style='text-align:left'>(.*?)</th><td class='n'>(.*?)</td></tr>", table)


def _exposure_order(regions: list[dict], levels: list[str]) -> list[int]:
    """Most exposed first, written out again here: seconds at the finest level, then coarser,
    then px/m, then (noise model) the seconds above the limit."""
    seen = [r for r in regions if r["frames_seen"]]
    return [r["index"] for r in sorted(seen, key=lambda r: (*(-r["seconds_at_level"][lv] for lv in reversed(levels)),
                                                            -(r["max_px_per_m"] or 0.0),
                                                            -r.get("noise_seconds_above_limit", 0.0), r["index"]))]


def test_a_camera_run_leads_with_dori_seconds_and_px_per_m(run):
    _, rep, page, _, _ = run
    tot = rep["totals"]
    levels = rep["exposure"]["levels"]
    assert tot["risk_model"] == "camera" and rep["exposure"]["measured"]
    assert levels == ["detect", "observe", "recognise", "identify"]
    rows = _summary_rows(page)
    assert [k for k, _ in rows[:4]] == [f"time some yard was in view at {lv} or higher" for lv in levels]
    assert [v for _, v in rows[:4]] == [f"{tot['seconds_any_region_at_level'][lv]:.1f} s" for lv in levels]
    assert tot["seconds_any_region_at_level"]["detect"] > 0          # the default flight sees yards
    best = max((r for r in rep["regions"] if r["max_px_per_m"] is not None), key=lambda r: r["max_px_per_m"])
    assert rows[4] == ("highest pixel density any frame saw a yard at",
                       f"{best['max_px_per_m']:.1f} px/m (region {best['index']})")
    # nothing of the sphere model on the page: no r_high, no circles but the reconfigured cells' dots
    assert "r_high" not in page and "sphere" not in page
    radii = re.findall(r'<circle [^>]*r="([\d.]+)"', page)
    assert radii and set(radii) == {"2.5"}
    assert "planned with the <b>camera</b> model" in page
    # the run measured what the yards heard (the default noise model under the camera model):
    # its headline rows follow the DORI ones and give the report's own figures
    nz = tot["noise"]
    assert nz["model"] == "none" and nz["time_of_day"] == "day" and nz["limit_dba"] == 55.0
    noise_rows = dict(_summary_rows(page))
    assert noise_rows["time the nearest yard was above the noise limit (55 dBA, day)"] == \
        f"{nz['seconds_nearest_yard_above_limit']:.1f} s"
    heard = [r["noise_max_dba"] for r in rep["regions"] if r.get("noise_max_dba") is not None]
    assert heard and noise_rows["loudest drone noise at any yard"] == f"{max(heard):.1f} dBA"
    assert page.startswith("<!DOCTYPE html>") and "<script" not in page
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)


def test_one_polygon_per_yard_coloured_by_its_worst_level(run):
    _, rep, page, _, sc = run
    areas = sc.private_areas()
    yards = {i for i, g in enumerate(areas.polygons) if not g.is_empty and g.area > 0}
    assert 0 < len(yards) < len(rep["regions"])          # the upper cells of a column have no yard
    paths = re.findall(r'<path class="yard" data-region="(\d+)" d="([^"]+)" fill="(#[0-9a-f]{6})"', page)
    ids = [int(i) for i, _, _ in paths]
    assert len(ids) == len(set(ids)) and set(ids) == yards
    by = {r["index"]: r for r in rep["regions"]}
    top = {r["top_level"] for r in rep["regions"] if r["top_level"]}
    assert {"identify", "recognise"} <= top
    for i, d, fill in paths:
        r = by[int(i)]
        want = DORI_HEX[r["top_level"]] if r["top_level"] else DORI_HEX["seen" if r["frames_seen"] else "unseen"]
        assert fill == want, (i, r["top_level"], fill)
        assert d.startswith("M") and d.endswith("Z")
    # a yard at identify is drawn red, one never seen grey
    assert any(by[i]["top_level"] == "identify" and f == "#ff3232" for i, f in ((int(i), f) for i, _, f in paths))
    assert any(f == DORI_HEX["unseen"] for _, _, f in paths)
    # the most exposed are drawn last (on top)
    assert ids[-1] == _exposure_order(rep["regions"], rep["exposure"]["levels"])[0]


def test_houses_are_sorted_by_exposure(run):
    _, rep, page, _, _ = run
    levels = rep["exposure"]["levels"]
    table = page.split("<h2 id='exposure'>", 1)[1]
    order = [int(i) for i in re.findall(r"<tr data-region='(\d+)'>", table)]
    want = _exposure_order(rep["regions"], levels)
    # then the houses no frame saw whose yard was above the noise limit (the run measured it)
    loud_unseen = sorted((r["index"] for r in rep["regions"]
                          if not r["frames_seen"] and (r.get("noise_seconds_above_limit") or 0) > 0),
                         key=lambda i: (-next(r for r in rep["regions"] if r["index"] == i)["noise_seconds_above_limit"], i))
    assert order == want + loud_unseen and len(want) == rep["totals"]["regions_seen"] > 3
    by = {r["index"]: r for r in rep["regions"]}
    assert by[order[0]]["top_level"] == "identify"
    # not the sphere page's order (accrued risk, then distance), which would differ here
    by_risk = sorted(order, key=lambda i: (-(by[i]["accrued_risk"] or 0.0), by[i]["min_distance_m"]))
    assert by_risk != order
    # each row gives the seconds at each level, cumulative, and the max px/m
    for i in order[:5]:
        row = re.search(rf"<tr data-region='{i}'>(.*?)</tr>", table).group(1)
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
        assert cells[3] == by[i]["top_level"]
        assert cells[4:8] == [f"{by[i]['seconds_at_level'][lv]:.1f}" for lv in levels]
        assert cells[8] == f"{by[i]['max_px_per_m']:.1f}"


def test_a_report_rebuilt_from_the_log_alone_marks_the_yards_centres(run):
    _, rep, page, records, sc = run
    rebuilt = add_noise(privacy_report(records), records, NoiseContext(sc.private_areas(), "day", "none"))
    assert json.loads(json.dumps(rebuilt)) == rep
    bare = render_html(rep, records)
    assert 'class="yard"' not in bare
    assert len(re.findall(r'<rect class="yard-centre"', bare)) == rep["totals"]["regions_seen"]
    assert "private areas were not given" in bare
    # the summary and the table do not depend on the areas
    assert _summary_rows(bare) == _summary_rows(page)


NOISE = {"model": "spherical-spreading", "limit_dba": 55.0, "source_lwa_db": 92.2, "time_of_day": "day",
         "seconds_nearest_yard_above_limit": 12.3}


def with_noise(rep: dict) -> dict:
    """The report with the noise model's keys: a level per house, some above the limit, and None
    (the noise model's 'no yard or never near') for every 11th."""
    rep = copy.deepcopy(rep)
    for r in rep["regions"]:
        r["noise_max_dba"] = 40.0 + (r["index"] % 23) + 0.25
        r["noise_seconds_above_limit"] = float(r["index"] % 7) if r["noise_max_dba"] > 55 else 0.0
        if r["index"] % 11 == 0:
            r["noise_max_dba"], r["noise_seconds_above_limit"] = None, 0.0
    rep["totals"]["noise"] = dict(NOISE)
    return rep


def test_noise_columns_and_headline_appear_with_the_keys(run):
    _, rep, _, records, sc = run
    nrep = with_noise(rep)
    page = render_html(nrep, records, sc.private_areas())
    rows = dict(_summary_rows(page))
    assert rows["time the nearest yard was above the noise limit (55 dBA, day)"] == "12.3 s"
    loudest = max(r["noise_max_dba"] for r in nrep["regions"] if r["noise_max_dba"] is not None)
    assert rows["loudest drone noise at any yard"] == f"{loudest:.1f} dBA"
    assert rows["noise model (source sound power L_WA)"] == "spherical-spreading (92.2 dB)"
    assert "<th>max noise (dBA)</th><th>s above 55 dBA, day</th>" in page
    by = {r["index"]: r for r in nrep["regions"]}
    table = page.split("<h2 id='exposure'>", 1)[1]
    order = [int(i) for i in re.findall(r"<tr data-region='(\d+)'>", table)]
    seen = _exposure_order(nrep["regions"], nrep["exposure"]["levels"])
    loud_unseen = sorted((r["index"] for r in nrep["regions"]
                          if not r["frames_seen"] and r["noise_seconds_above_limit"] > 0),
                         key=lambda i: (-by[i]["noise_seconds_above_limit"], i))
    assert loud_unseen and order == seen + loud_unseen      # houses above the limit, unseen, come after
    for i in (next(i for i in seen if by[i]["noise_max_dba"] is not None), loud_unseen[0]):
        cells = re.findall(r"<td[^>]*>(.*?)</td>", re.search(rf"<tr data-region='{i}'>(.*?)</tr>", table).group(1))
        assert cells[10:12] == [f"{by[i]['noise_max_dba']:.1f}", f"{by[i]['noise_seconds_above_limit']:.1f}"]
    quiet = next(i for i in seen if by[i]["noise_max_dba"] is None)
    cells = re.findall(r"<td[^>]*>(.*?)</td>", re.search(rf"<tr data-region='{quiet}'>(.*?)</tr>", table).group(1))
    assert cells[10:12] == ["–", "0.0"]
    # the DORI headline still leads
    assert _summary_rows(page)[0][0] == "time some yard was in view at detect or higher"
    # per-house keys alone (no totals): the columns and the loudest level, no limit headline
    part = copy.deepcopy(nrep)
    del part["totals"]["noise"]
    p2 = render_html(part, records)
    assert "<th>max noise (dBA)</th>" in p2 and "time the nearest yard was above" not in p2
    # and the page without the keys is the run's own, byte for byte
    assert render_html(rep, records, sc.private_areas()) == run[2]


needs_chromium = pytest.mark.skipif(find_chromium() is None, reason="chromium is not installed: the browser "
                                                                    "rendering test is skipped")


@needs_chromium
def test_the_yards_render_in_chromium_offline(run):
    out, rep, _, _, _ = run
    shot = screenshot(f"file://{out / 'privacy_report.html'}", size=(1100, 1500), virtual_time_ms=2000)
    assert shot.image is not None, shot.stderr
    img = shot.image
    def rgb(h: str) -> tuple[float, ...]:      # the fill, 75 % opaque over the map's #fafafa
        return tuple(0.75 * int(h[k:k + 2], 16) + 0.25 * 250 for k in (1, 3, 5))

    assert colour_fraction(img, (255, 255, 255), 8) < 0.95, "blank screenshot"
    # the unseen yards cover much of the map, the identify ones a little
    for level, least in (("unseen", 1e-2), ("identify", 1e-4)):
        assert colour_fraction(img, rgb(DORI_HEX[level]), 12) > least, level
    assert page_requests(shot) == [], page_requests(shot)
    assert html.escape("Houses by exposure") in (out / "privacy_report.html").read_text()
