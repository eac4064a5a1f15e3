"""Rendered roofs (scmp_sim.sim.look.roofs): specs, geometry, surface heights, the table file."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import MultiPolygon, Point, Polygon, box
from shared_worlds import data_dir

from scmp_sim.sim.look.roofs import (
    DEFAULT_TABLE,
    SURFACES,
    RenderGeometry,
    RoofSpec,
    load_roof_table,
    render_geometry,
    roof_spec,
    surface_height,
)
from scmp_sim.world.city import Building, BuildingClass, WorldDataError

WALL, ROOF, ROOF_B, DETAIL, TRIM = (SURFACES.index(s) for s in ("wall", "roof", "roof_b", "detail", "trim"))


def bldg(fp, h=6.0, cls=BuildingClass.SPARSE, sid="way/1", base=0.0, **tags) -> Building:
    return Building(footprint=fp, height=h, cls=cls, source_id=sid, base=base, tags=dict(tags))


def with_shape(b: Building, shape: str, seed: int = 0) -> RoofSpec:
    osm = {"gable": "gabled", "hip": "hipped", "flat": "flat", "skillion": "skillion"}[shape]
    return roof_spec(dataclasses.replace(b, tags={**b.tags, "roof:shape": osm}), seed)


def normals(g: RenderGeometry) -> np.ndarray:
    v = g.vertices[g.faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def ray_top(g: RenderGeometry, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Highest z where a vertical ray at each (x, y) hits a triangle of g, NaN for no hit."""
    v = g.vertices[g.faces]                                        # (m, 3, 3)
    a, b, c = v[:, 0], v[:, 1], v[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-9                                        # vertical faces: no area seen from above
    a, b, c, det = a[ok], b[ok], c[ok], det[ok]
    px, py = x[:, None], y[:, None]
    l1 = ((b[:, 1] - c[:, 1]) * (px - c[:, 0]) + (c[:, 0] - b[:, 0]) * (py - c[:, 1])) / det
    l2 = ((c[:, 1] - a[:, 1]) * (px - c[:, 0]) + (a[:, 0] - c[:, 0]) * (py - c[:, 1])) / det
    l3 = 1 - l1 - l2
    inside = (l1 >= -1e-9) & (l2 >= -1e-9) & (l3 >= -1e-9)
    z = l1 * a[:, 2] + l2 * b[:, 2] + l3 * c[:, 2]
    z = np.where(inside, z, -np.inf).max(axis=1)
    return np.where(np.isfinite(z), z, np.nan)


# --- the pitched roofs --------------------------------------------------------------------------

def test_gable_ridge_along_long_side_at_height_and_eaves_at_computed_height():
    b = bldg(box(0, 0, 20, 10), h=6.0)
    s = with_shape(b, "gable")
    assert s.shape == "gable" and not s.party_wall
    assert math.isclose(math.sin(s.ridge_angle_rad), 0.0, abs_tol=1e-9)      # ridge along x, the 20 m side
    t = math.tan(math.radians(s.pitch_deg))
    assert math.isclose(s.eave_height_m, 6.0 - t * 5.0, abs_tol=1e-9)
    assert s.eave_height_m >= 2.2 - 1e-9 and 0.3 <= s.overhang_m <= 0.6
    g = render_geometry(b, s)
    z = g.vertices[:, 2]
    assert math.isclose(z.max(), 6.0, abs_tol=1e-9)
    top = g.vertices[np.isclose(z, 6.0)]
    assert np.allclose(top[:, 1], 5.0) and top[:, 0].min() <= -s.overhang_m + 1e-9 and top[:, 0].max() >= 20.0
    # the wall tops along the long sides sit at the eave; the overhang edge droops below it
    walls = g.vertices[np.unique(g.faces[g.surface == WALL])]
    long_side = walls[np.isclose(walls[:, 1], 0.0) & (walls[:, 2] > 0)]
    assert np.allclose(long_side[:, 2], s.eave_height_m)
    edge = g.vertices[np.isclose(g.vertices[:, 1], -s.overhang_m)]
    assert len(edge) and np.allclose(edge[:, 2], s.eave_height_m - t * s.overhang_m)
    # the gable end wall rises to the ridge
    end = walls[np.isclose(walls[:, 0], 0.0)]
    assert math.isclose(end[:, 2].max(), 6.0, abs_tol=1e-9)


def test_ridge_follows_a_rotated_footprint():
    fp = affinity.rotate(box(0, 0, 20, 10), 30, origin=(0, 0))
    s = with_shape(bldg(fp), "gable")
    assert math.isclose(s.ridge_angle_rad, math.radians(30), abs_tol=1e-6)
    g = render_geometry(bldg(fp), s)
    top = g.vertices[np.isclose(g.vertices[:, 2], 6.0)]
    d = top - top.mean(axis=0)
    assert np.allclose(-d[:, 0] * math.sin(math.radians(30)) + d[:, 1] * math.cos(math.radians(30)), 0, atol=1e-6)


def test_hip_has_four_roof_planes():
    b = bldg(box(0, 0, 20, 10))
    s = with_shape(b, "hip")
    g = render_geometry(b, s)
    n = normals(g)[g.surface == ROOF]
    assert (n[:, 2] > 0).all()
    planes = {tuple(np.round(k, 6)) for k in n}
    assert len(planes) == 4
    assert math.isclose(g.vertices[:, 2].max(), 6.0, abs_tol=1e-9)
    # the ridge runs 20 - 10 = 10 m at the top
    top = g.vertices[np.isclose(g.vertices[:, 2], 6.0)]
    assert math.isclose(np.ptp(top[:, 0]), 10.0, abs_tol=1e-6)


def test_low_building_gets_a_lower_pitch_not_a_low_eave():
    b = bldg(box(0, 0, 30, 14), h=4.0)
    for seed in range(10):
        s = with_shape(b, "gable", seed)
        if s.shape == "gable":
            assert s.eave_height_m >= 2.2 - 1e-9
            assert math.isclose(s.ridge_height_m, 4.0)
            assert s.pitch_deg <= 37.0
    # 30 m wide at 4.0 m high: rise <= 1.8 m over 15 m -> about 6.8 deg, always lowered
    assert math.isclose(with_shape(b, "gable").pitch_deg, math.degrees(math.atan(1.8 / 7.0)), rel_tol=1e-9)


def test_skillion_stays_within_the_box_and_slopes_one_way():
    b = bldg(box(0, 0, 20, 10), h=6.0)
    s = with_shape(b, "skillion")
    g = render_geometry(b, s)
    assert math.isclose(g.vertices[:, 2].max(), 6.0, abs_tol=1e-9)
    n = normals(g)[g.surface == ROOF]
    assert len({tuple(np.round(k, 6)) for k in n}) == 1 and n[0, 2] > 0


# --- specs -------------------------------------------------------------------------------------

def test_roof_shape_tag_wins_and_unknown_values_fall_back():
    b = bldg(box(0, 0, 12, 9), cls=BuildingClass.OBSTACLE)
    for tag, shape in (("gabled", "gable"), ("hipped", "hip"), ("flat", "flat"), ("skillion", "skillion")):
        for seed in range(5):
            assert roof_spec(dataclasses.replace(b, tags={"roof:shape": tag}), seed).shape == shape
    for seed in range(5):
        assert roof_spec(dataclasses.replace(b, tags={"roof:shape": "onion"}), seed) == roof_spec(b, seed)


def test_same_seed_same_spec_different_seeds_differ():
    bs = [bldg(box(0, 0, 12 + i, 9), sid=f"way/{i}") for i in range(10)]
    assert [roof_spec(b, 7) for b in bs] == [roof_spec(b, 7) for b in bs]
    assert sum(roof_spec(b, 7) != roof_spec(b, 8) for b in bs) >= 9
    # and different buildings differ under one seed
    assert len({roof_spec(b, 7).pitch_deg for b in bs}) > 5


def test_tiny_or_thin_footprints_are_flat():
    assert roof_spec(bldg(box(0, 0, 1.9, 1.9), h=3.0)).shape == "flat"       # 3.6 m2
    for seed in range(5):
        assert roof_spec(bldg(box(0, 0, 30, 1.5), h=3.0), seed).shape == "flat"


def test_class_shape_frequencies_follow_the_table():
    tab = load_roof_table()
    n = 400
    for cls in (BuildingClass.SPARSE, BuildingClass.OBSTACLE):
        shapes = [roof_spec(bldg(box(0, 0, 14, 10), cls=cls, sid=f"way/{i}")).shape for i in range(n)]
        for shape, p in tab.of(cls).shapes:
            assert abs(shapes.count(shape) / n - p) < 0.08, (cls, shape)


# --- duplexes, surfaces ---------------------------------------------------------------------------

def test_duplex_party_wall_splits_the_roof_into_roof_and_roof_b():
    b = bldg(box(0, 0, 20, 10), h=7.0, cls=BuildingClass.MEDIUM, sid="way/77")
    s = next(sp for sp in (with_shape(b, "gable", k) for k in range(50)) if sp.party_wall)
    g = render_geometry(b, s)
    cen = g.vertices[g.faces].mean(axis=1)
    assert (g.surface == ROOF_B).sum() > 0 and (g.surface == ROOF).sum() > 0
    assert (cen[g.surface == ROOF, 0] <= 10 + 1e-9).all() and (cen[g.surface == ROOF_B, 0] >= 10 - 1e-9).all()
    trim = g.vertices[np.unique(g.faces[g.surface == TRIM])]
    assert np.allclose(np.abs(trim[:, 0] - 10.0), 0.15)                 # 0.3 m wide, at mid length
    assert math.isclose(g.vertices[:, 2].max(), 7.0, abs_tol=1e-9)       # fire wall top at the height
    assert math.isclose(s.ridge_height_m, 7.0 - 0.4)
    # the fire wall stands 0.4 m over the roof
    zs = surface_height(b, s, np.array([10.0, 10.0, 5.0]), np.array([5.0, 2.0, 5.0]))
    assert np.allclose(zs[:2] - surface_height(b, s, np.array([10.3, 10.3]), np.array([5.0, 2.0])), 0.4)


def test_surface_ids_per_face_and_array_types():
    b = bldg(box(0, 0, 30, 20), h=12.0, cls=BuildingClass.DENSE)
    for shape in ("gable", "hip", "flat", "skillion"):
        g = render_geometry(b, with_shape(b, shape))
        assert g.vertices.dtype == np.float64 and g.vertices.shape[1] == 3
        assert g.faces.dtype == np.int64 and g.faces.shape[1] == 3
        assert g.surface.dtype == np.uint8 and g.surface.shape == (len(g.faces),)
        assert g.surface.max() < len(SURFACES) and g.faces.max() < len(g.vertices)
        assert {WALL, ROOF} <= set(g.surface.tolist())
        # no zero-area triangles (a 20 x 10 hip has two kink lines meeting on the long walls)
        v = g.vertices[g.faces]
        assert (np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1) > 1e-9).all(), shape
    hip = render_geometry(bldg(box(0, 0, 20, 10)), with_shape(bldg(box(0, 0, 20, 10)), "hip"))
    v = hip.vertices[hip.faces]
    assert (np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1) > 1e-9).all()


def test_pitched_max_z_within_the_box_flat_deck_at_height():
    fp = Polygon([(0, 0), (24, 0), (24, 8), (10, 8), (10, 18), (0, 18)], [[(2, 2), (6, 2), (6, 5), (2, 5)]])
    for cls in BuildingClass:
        b = bldg(fp, h=9.0, cls=cls, base=3.5, sid=f"way/{cls.value}")
        for shape in ("gable", "hip", "skillion"):
            for seed in range(6):
                s = with_shape(b, shape, seed)
                g = render_geometry(b, s)
                assert g.vertices[:, 2].max() <= 3.5 + 9.0 + 1e-9
                assert g.vertices[:, 2].min() == pytest.approx(3.5)
        s = with_shape(b, "flat")
        g = render_geometry(b, s)
        deck = g.vertices[np.unique(g.faces[g.surface == ROOF])]
        assert np.allclose(deck[:, 2], 3.5 + 9.0)


def test_flat_roof_parapet_and_details():
    b = bldg(box(0, 0, 40, 30), h=15.0, cls=BuildingClass.DENSE, sid="way/5")
    specs = [with_shape(b, "flat", k) for k in range(20)]
    s = max(specs, key=lambda sp: len(sp.details))
    assert 0.3 <= s.parapet_m <= 1.0 and len(s.details) >= 2
    inner = box(1.3, 1.3, 38.7, 28.7)
    for cx, cy, sx, sy, sz, a in s.details:
        corners = [(cx + math.cos(a) * du - math.sin(a) * dv, cy + math.sin(a) * du + math.cos(a) * dv)
                   for du in (-sx / 2, sx / 2) for dv in (-sy / 2, sy / 2)]
        assert all(inner.contains(Point(c)) for c in corners) and 0.8 <= sz <= 3.0
    g = render_geometry(b, s)
    assert (g.surface == DETAIL).sum() == 10 * len(s.details)             # 4 sides + top, 2 triangles each
    trim_top = g.vertices[np.unique(g.faces[g.surface == TRIM])][:, 2]
    assert np.isclose(trim_top.max(), 15.0 + s.parapet_m)
    # a house-sized flat roof gets no details; a shed no parapet
    assert with_shape(bldg(box(0, 0, 12, 9)), "flat").details == ()
    assert with_shape(bldg(box(0, 0, 3, 3), h=2.5, cls=BuildingClass.IGNORED), "flat").parapet_m == 0.0


def test_surface_height_agrees_with_a_ray_cast():
    rng = np.random.default_rng(1)
    fp = Polygon([(0, 0), (24, 0), (24, 8), (10, 8), (10, 18), (0, 18)], [[(2, 2), (6, 2), (6, 5), (2, 5)]])
    fp = affinity.rotate(fp, 17, origin=(5, 5))
    cases = []
    for shape in ("gable", "hip", "skillion", "flat"):
        cases.append((bldg(fp, h=9.0, base=2.0), shape))
    cases.append((bldg(box(0, 0, 20, 10), h=7.0, cls=BuildingClass.MEDIUM, sid="way/77"), "gable"))
    cases.append((bldg(box(0, 0, 40, 30), h=15.0, cls=BuildingClass.DENSE, sid="way/5"), "flat"))
    for b, shape in cases:
        if b.cls is BuildingClass.MEDIUM:
            s = next(sp for sp in (with_shape(b, shape, k) for k in range(50)) if sp.party_wall)
        elif b.cls is BuildingClass.DENSE:
            s = max((with_shape(b, shape, k) for k in range(20)), key=lambda sp: len(sp.details))
        else:
            s = with_shape(b, shape)
        g = render_geometry(b, s)
        x0, y0, x1, y1 = b.footprint.bounds
        x, y = rng.uniform(x0 - 2, x1 + 2, 3000), rng.uniform(y0 - 2, y1 + 2, 3000)
        zs, zr = surface_height(b, s, x, y), ray_top(g, x, y)
        assert np.isfinite(zs).sum() > 500
        assert (np.isnan(zs) == np.isnan(zr)).mean() > 0.998, shape     # disagreements only on outlines
        both = np.isfinite(zs) & np.isfinite(zr)
        assert np.mean(np.abs(zs[both] - zr[both]) < 1e-6) > 0.995, shape
        # outside the outline: NaN
        assert np.isnan(surface_height(b, s, np.array([x0 - 5.0]), np.array([y0 - 5.0]))).all()


def test_wall_normals_point_away_from_the_footprint():
    fp = Polygon([(0, 0), (24, 0), (24, 8), (10, 8), (10, 18), (0, 18)], [[(2, 2), (6, 2), (6, 5), (2, 5)]])
    for shape in ("gable", "hip", "flat"):
        b = bldg(fp, h=8.0)
        g = render_geometry(b, with_shape(b, shape))
        n = normals(g)[g.surface == WALL]
        c = g.vertices[g.faces[g.surface == WALL]].mean(axis=1)
        assert np.allclose(n[:, 2], 0, atol=1e-9)
        out = [fp.contains(Point(p)) for p in c[:, :2] + 1e-3 * n[:, :2]]
        inn = [fp.contains(Point(p)) for p in c[:, :2] - 1e-3 * n[:, :2]]
        assert not any(out) and all(inn), shape
        # roofs face up
        assert (normals(g)[g.surface == ROOF][:, 2] > 0).all()


def test_multipolygon_renders_every_part():
    fp = MultiPolygon([box(0, 0, 10, 8), box(20, 0, 30, 8)])
    b = bldg(fp, h=6.0)
    for shape in ("gable", "hip", "flat"):
        s = with_shape(b, shape)
        g = render_geometry(b, s)
        xs = g.vertices[np.unique(g.faces[g.surface == WALL])][:, 0]
        assert (xs < 11).any() and (xs > 19).any()
        assert np.isnan(surface_height(b, s, np.array([15.0]), np.array([4.0])))[0]
        assert g.vertices[:, 2].max() <= 6.0 + 1e-9 or shape == "flat"


# --- the table file ------------------------------------------------------------------------------

@pytest.mark.parametrize("edit, key", [
    (("pitch_deg = [18.0, 37.0]", "pitch_degs = [18.0, 37.0]"), "pitch_degs"),
    (("shapes = { gable = 0.55, hip = 0.40, flat = 0.05 }", "shapes = { gable = 0.55, hip = 0.50, flat = 0.05 }"),
     "classes.sparse.shapes"),
    (("shapes = { gable = 0.55, hip = 0.40, flat = 0.05 }", "shapes = { gable = 0.55, dome = 0.40, flat = 0.05 }"),
     "dome"),
    (("eave_min_m = 2.2", "eave_min_m = \"tall\""), "eave_min_m"),
    (("[classes.ignored]", "[classes.ignoredx]"), "ignoredx"),
    (("party_wall = 0.6", "party_wall = 1.6"), "classes.medium.party_wall"),
    (("hvac_max = 6", "hvac_max = = 6"), "not valid TOML"),
])
def test_bad_table_is_one_line_error_naming_the_key(tmp_path, edit, key):
    text = DEFAULT_TABLE.read_text()
    assert edit[0] in text
    p = tmp_path / "roofs.toml"
    p.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(WorldDataError) as e:
        load_roof_table(p)
    msg = str(e.value)
    assert "\n" not in msg and key in msg and str(p) in msg


def test_shipped_table_loads_and_missing_file_is_an_error(tmp_path):
    t = load_roof_table()
    assert set(t.classes) == {c.value for c in BuildingClass}
    assert t.of(BuildingClass.MEDIUM).party_wall > 0
    with pytest.raises(WorldDataError, match="cannot read"):
        load_roof_table(tmp_path / "none.toml")


# --- the real city ------------------------------------------------------------------------------

_PORTLAND = all((data_dir() / "portland" / f"1n2e34{s}.osm").is_file() for s in "abcd")


@pytest.mark.skipif(not _PORTLAND, reason=f"Portland OSM files not under {data_dir()} (set SCMP_DATA_DIR)")
def test_every_portland_building_renders(monkeypatch):
    from scmp_sim.world.scenario import load_scenario
    monkeypatch.setenv("SCMP_DATA_DIR", str(data_dir()))
    city = load_scenario("portland-gateway-100").city
    t0 = time.perf_counter()
    n_faces, built = [], []
    for b in city.buildings:
        s = roof_spec(b, seed=0)
        g = render_geometry(b, s)
        built.append((b, s, g))
        n_faces.append(len(g.faces))
    dt = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    for k, (b, s, g) in enumerate(built):
        assert len(g.faces) and g.faces.max() < len(g.vertices) and np.isfinite(g.vertices).all()
        if s.shape != "flat":
            assert g.vertices[:, 2].max() <= b.base + b.height + 1e-9, b.source_id
        if k % 10 == 0:                    # the height function against the triangles, a sample
            x0, y0, x1, y1 = b.footprint.bounds
            x, y = rng.uniform(x0 - 1, x1 + 1, 100), rng.uniform(y0 - 1, y1 + 1, 100)
            zs, zr = surface_height(b, s, x, y), ray_top(g, x, y)
            assert (np.isnan(zs) == np.isnan(zr)).sum() >= 98, b.source_id
            both = np.isfinite(zs) & np.isfinite(zr)
            assert (np.abs(zs[both] - zr[both]) < 1e-6).sum() >= both.sum() - 2, b.source_id
    print(f"portland-gateway-100: {len(city.buildings)} buildings in {dt:.2f} s "
          f"({dt / len(city.buildings) * 1e3:.2f} ms each), {sum(n_faces)} triangles, "
          f"median {np.median(n_faces):.0f}")
    assert len(city.buildings) > 2000
    assert dt < 30.0                       # target 10 s; headroom for a loaded CI machine
