"""The private areas (yards) wherever the city is drawn: the map (`scmp-sim world map`, real PNG /
SVG files), `world info`'s line, the 3D views (one flat translucent mesh per class, in the static
HTML's scene data and on a real meshcat server bound to 127.0.0.1).

World: the embedded synthetic city with houses (``load_world(None, flight=False)``, 50 x 50 x 10
cells, 364 regions, yards with holes), flown at grid level by the real SC-MP planner
(scmp_sim.mission.replay): no simulator."""

from __future__ import annotations

import base64
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import umsgpack
from shapely.geometry import MultiPolygon, Point, Polygon

from scmp_sim.outputs.viewer import areas as pa
from scmp_sim.world.defaults import load_world

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sc():
    return load_world(None, flight=False)


@pytest.fixture(scope="module")
def groups(sc):
    g = pa.scenario_areas(sc)
    assert g and sum(len(v) for v in g.values()) > 100
    return g


# --- triangulation -------------------------------------------------------------------------------

def _covered(v: np.ndarray, f: np.ndarray, x: float, y: float) -> bool:
    """Is (x, y) inside any triangle (vertices v (n, 2), faces f)?"""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]

    def side(p, q):
        return (q[:, 0] - p[:, 0]) * (y - p[:, 1]) - (q[:, 1] - p[:, 1]) * (x - p[:, 0])

    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    return bool(np.any((s1 >= 0) & (s2 >= 0) & (s3 >= 0)))


def test_triangulation_keeps_holes_open_and_covers_the_area():
    outer = [(0, 0), (30, 0), (30, 12), (12, 12), (12, 30), (0, 30)]          # an L (concave)
    hole = [(3, 3), (9, 3), (9, 9), (3, 9)]
    with_hole = Polygon(outer, [hole])
    multi = MultiPolygon([Polygon([(40, 0), (50, 0), (45, 8)]), Polygon([(60, 0), (70, 0), (70, 10), (60, 10)],
                                                                        [[(62, 2), (68, 2), (68, 8), (62, 8)]])])
    v, f = pa.triangulate([with_hole])
    assert abs(pa.triangles_area(v, f) - with_hole.area) <= 0.01 * with_hole.area
    assert not _covered(v, f, 6.0, 6.0), "the hole is filled"
    assert not _covered(v, f, 20.0, 20.0), "the L's notch is filled"
    assert _covered(v, f, 1.5, 1.5) and _covered(v, f, 25.0, 5.0)
    # counter-clockwise from above (normals +z)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    assert np.all((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) > 0)
    v2, f2 = pa.triangulate([multi, Polygon()])
    assert abs(pa.triangles_area(v2, f2) - multi.area) <= 0.01 * multi.area
    assert not _covered(v2, f2, 65.0, 5.0)
    m = pa.ground_mesh([with_hole], 0.05)
    assert m is not None and np.allclose(m[0][:, 2], 0.05)
    assert pa.ground_mesh([Polygon()]) is None


def test_triangulation_of_every_yard_within_one_percent(groups):
    polys = [p for v in groups.values() for p in v]
    holed = [p for p in polys if len(p.interiors)]
    assert holed, "the synthetic city has no yard with a hole (a neighbour inside it)"
    for p in polys:
        v, f = pa.triangulate([p])
        assert abs(pa.triangles_area(v, f) - p.area) <= 0.01 * p.area, (p.area, pa.triangles_area(v, f))
    for p in holed[:10]:
        hole = Polygon(p.interiors[0])
        q = hole.representative_point()
        v, f = pa.triangulate([p])
        assert not _covered(v, f, q.x, q.y)


# --- the map ---------------------------------------------------------------------------------------

def _probe_points(sc, groups, n: int = 40):
    """ENU points inside yards on empty grid columns (no building cell drawn over them), and
    points in empty columns far from every yard; as (inside, outside) lists."""
    from scmp_sim.cli.world import top_down_image

    img = top_down_image(sc)
    empty = np.all(img >= 1.0, axis=2)             # (Y, X)
    spec = sc.grid.spec
    e0, n0 = spec.origin
    cs = spec.cell_size
    union = shapely.union_all([p for v in groups.values() for p in v])
    inside, outside = [], []
    w = sc.mission.world
    ends = np.array([w.start[:2], w.goal[:2]], dtype=float)
    for j in range(1, empty.shape[0] - 1):          # off the axes' frame
        for i in range(1, empty.shape[1] - 1):
            if not empty[j, i] or np.min(np.abs(ends - (i, j)).max(axis=1)) < 3:   # nor under start / goal
                continue
            c = Point(e0 + (i + 0.5) * cs, n0 + (j + 0.5) * cs)
            cell = shapely.box(c.x - cs / 2, c.y - cs / 2, c.x + cs / 2, c.y + cs / 2)
            if union.contains(cell.buffer(-0.5)):
                inside.append((c.x, c.y))
            elif union.distance(c) > cs:
                outside.append((c.x, c.y))
    return inside[:: max(1, len(inside) // n)], outside[:: max(1, len(outside) // n)]


def _pixels(fig, ax, sc, path: Path, pts) -> np.ndarray:
    import cv2

    fig.savefig(path, dpi=fig.dpi)             # transData maps to pixels at the figure's dpi
    img = cv2.imread(str(path))[:, :, ::-1].astype(int)
    e0, n0 = sc.grid.spec.origin
    cs = sc.grid.spec.cell_size
    xy = np.array([((e - e0) / cs - 0.5, (n - n0) / cs - 0.5) for e, n in pts])
    disp = ax.transData.transform(xy)
    h = img.shape[0]
    cols = np.round(disp[:, 0]).astype(int)
    rows = np.round(h - disp[:, 1]).astype(int)
    # a 3x3 window's mean (the hatching makes single pixels vary)
    return np.array([img[r - 1:r + 2, c - 1:c + 2].reshape(-1, 3).mean(axis=0) for r, c in zip(rows, cols)])


def test_map_fills_the_yards_under_the_buildings(sc, groups, tmp_path):
    import matplotlib.pyplot as plt

    from scmp_sim.cli.world import draw_map

    inside, outside = _probe_points(sc, groups)
    assert len(inside) >= 10 and len(outside) >= 5
    fig = draw_map(sc)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(pa.AREA_LABEL in s for s in labels), labels
    with_in = _pixels(fig, ax, sc, tmp_path / "with.png", inside)
    with_out = _pixels(fig, ax, sc, tmp_path / "with.png", outside)
    fig.savefig(tmp_path / "with.svg")
    plt.close(fig)
    fig = draw_map(sc, private_areas=False)
    ax = fig.axes[0]
    assert not any(pa.AREA_LABEL in t.get_text() for t in ax.get_legend().get_texts())
    without_in = _pixels(fig, ax, sc, tmp_path / "without.png", inside)
    plt.close(fig)
    # yards: tinted (red shades: green and blue darker than red) with the layer, white without it
    assert np.all(without_in.min(axis=1) > 245), "the probe points are not on empty columns"
    assert np.median(with_in[:, 1]) < 235 and np.median(with_in[:, 0] - with_in[:, 1]) > 10
    assert np.all(with_out.min(axis=1) > 245), "the layer covers ground outside every yard"
    svg = (tmp_path / "with.svg").read_text()
    for cls in groups:
        assert f'id="private-areas-{cls}"' in svg


def test_world_map_and_info_cli(tmp_path):
    def run(*a):
        return subprocess.run([sys.executable, "-m", "scmp_sim", *a], capture_output=True, text=True, cwd=ROOT,
                              timeout=300, check=False)

    r = run("world", "info", "random-10")
    assert r.returncode == 0, r.stderr
    line = next(s for s in r.stdout.splitlines() if "private areas" in s)
    assert "risk model sphere" in line and "yard_m 10" in line
    m = re.search(r"private areas: (\d+) \((\d+) non-empty\), total (\d+) m2, median (\d+) m2", line)
    assert m and int(m[1]) > 0 and 0 < int(m[2]) <= int(m[1]) and int(m[3]) >= int(m[4]) > 0, line
    out = tmp_path / "m.svg"
    r = run("world", "map", "random-10", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert 'id="private-areas-sparse"' in out.read_text()
    # the flag, in-process (a subprocess costs ~5 s of imports)
    from scmp_sim.cli import main

    assert main(["world", "map", "random-10", "-o", str(tmp_path / "n.svg"), "--no-private-areas"]) == 0
    assert 'id="private-areas-' not in (tmp_path / "n.svg").read_text()


# --- the 3D views ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def events(sc):
    from scmp_sim.mission.replay import grid_events

    return list(grid_events(sc, "SC-MP", pose_hz=1.0))


def _commands(page: str) -> list[dict]:
    return [umsgpack.unpackb(base64.b64decode(b))
            for b in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)]


def _array(x, dtype) -> np.ndarray:
    """A meshcat packed array (ExtType of raw bytes) or a plain list, as numpy."""
    data = getattr(x, "data", x)
    return np.frombuffer(data, dtype=dtype) if isinstance(data, (bytes, bytearray)) else np.asarray(data, dtype)


def test_static_view_holds_one_translucent_mesh_per_class(sc, groups, events, tmp_path):
    from scmp_sim.outputs.viewer.html import HtmlRecorder

    rec = HtmlRecorder(tmp_path / "run.html", private_areas=sc.private_areas())
    for ev in events:
        rec.on_event(ev)
    rec.close()
    page = (tmp_path / "run.html").read_text()
    cmds = [c for c in _commands(page) if c["type"] == "set_object"]
    meshes = {c["path"]: c for c in cmds if c["path"].startswith("/meshcat/world/private_areas/")}
    assert set(meshes) == {f"/meshcat/world/private_areas/{c}" for c in groups}    # one object per class
    for cls, polys in groups.items():
        obj = meshes[f"/meshcat/world/private_areas/{cls}"]["object"]
        geom = obj["geometries"][0]["data"]["attributes"]
        v = _array(geom["position"]["array"], np.float32).reshape(-1, 3)
        f = _array(obj["geometries"][0]["data"]["index"]["array"], np.uint32).reshape(-1, 3)
        assert np.allclose(v[:, 2], pa.AREA_Z_M)
        want = sum(p.area for p in polys)
        assert abs(pa.triangles_area(v, f) - want) <= 0.01 * want
        mat = obj["materials"][0]
        assert mat["transparent"] and 0 < mat["opacity"] < 1
    assert f"{pa.AREA_LABEL}: sparse" in page                 # the legend names the layer
    # without areas: no such objects
    rec = HtmlRecorder(tmp_path / "plain.html")
    for ev in events:
        rec.on_event(ev)
    rec.close()
    assert not any(c["path"].startswith("/meshcat/world/private_areas")
                   for c in _commands((tmp_path / "plain.html").read_text()) if c["type"] == "set_object")


def test_live_view_draws_the_areas(sc, groups, events):
    from scmp_sim.outputs.viewer.meshcat_view import MeshcatView

    with MeshcatView(private_areas=sc.private_areas()) as view:
        assert view.url.startswith("http://127.0.0.1:")
        for ev in events[:5]:
            view.on_event(ev)
        drawn = dict(view.drawing.area_classes)
        # a second run on the same view draws them again (run_started clears the world)
        view.on_event(events[0])
        assert view.drawing.area_classes == drawn
    assert set(drawn) == set(groups) and all(n > 0 for n in drawn.values())
