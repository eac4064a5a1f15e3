"""The ground cover (scmp_sim.sim.look.ground_cover): lawn yards, parking lots with stalls, driveways
to the street, synthetic streets with sidewalks and markings, trees clear of footprints, the
tree meshes, the cache, and the shares of each material on portland-gateway-100."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
import shapely
from shapely.geometry import box
from shared_worlds import data_dir

from scmp_sim.sim.look.ground_cover import (
    MATERIALS,
    GroundCover,
    cached_ground_cover,
    ground_cover,
    ground_key,
    tree_tiles,
)
from scmp_sim.world.city import Building, BuildingClass, City
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.synthetic import Street, synthetic_city, synthetic_layout

M = {m: i for i, m in enumerate(MATERIALS)}
B = BuildingClass

HOUSE_A = box(10, 15, 22, 25)
HOUSE_B = box(30, 15, 42, 25)
GARAGE_A = box(14, 32, 19, 37)
SHOP = box(60, 15, 90, 40)
FLATS = box(120, 15, 150, 35)
STREET = (Street("y", 0.0, 16.0, False),)       # runs east-west at y = 0, 16 m wide


def _b(fp, cls, i):
    return Building(footprint=fp, height=5.0, cls=cls, source_id=f"t/{i}")


def _city() -> City:
    bs = [(HOUSE_A, B.SPARSE), (HOUSE_B, B.SPARSE), (GARAGE_A, B.IGNORED), (SHOP, B.OBSTACLE), (FLATS, B.DENSE)]
    return City(name="hand-made", frame=GeoFrame(45.5, -122.5),
                buildings=tuple(_b(fp, c, i) for i, (fp, c) in enumerate(bs)))


@pytest.fixture(scope="module")
def hand():
    return ground_cover(_city(), streets=STREET, seed=1)


@pytest.fixture(scope="module")
def hand_osm():
    return ground_cover(_city(), seed=1)


def _cells_near(gc: GroundCover, geom, lo: float, hi: float) -> np.ndarray:
    """Material ids of the cells whose centre lies between lo and hi metres of geom."""
    x0, y0, _, _ = gc.extent
    xs = x0 + (np.arange(gc.materials.shape[1]) + 0.5) * gc.cell_m
    ys = y0 + (np.arange(gc.materials.shape[0]) + 0.5) * gc.cell_m
    gx0, gy0, gx1, gy1 = geom.bounds
    cs = np.flatnonzero((xs > gx0 - hi) & (xs < gx1 + hi))
    rs = np.flatnonzero((ys > gy0 - hi) & (ys < gy1 + hi))
    X, Y = np.meshgrid(xs[cs], ys[rs])
    d = shapely.distance(geom, shapely.points(X.ravel(), Y.ravel())).reshape(X.shape)
    sel = (d >= lo) & (d <= hi)
    return gc.materials[np.ix_(rs, cs)][sel]


def test_lawn_around_a_house(hand, hand_osm):
    for gc in (hand, hand_osm):
        ring = _cells_near(gc, HOUSE_A, 1.0, 6.0)
        green = np.isin(ring, [M["lawn"], M["soil"]]).mean()
        assert green > 0.6, green
        assert not np.isin(ring, [M["parking"], M["street"]]).any()
        # the footprint itself is 'building'
        assert (gc.material_at(16.0, 20.0) == M["building"]).all()


def test_commercial_has_parking_with_markings_and_no_lawn(hand, hand_osm):
    for gc in (hand, hand_osm):
        ring = _cells_near(gc, SHOP, 1.0, 8.0)
        assert not (ring == M["lawn"]).any()
        share = np.bincount(ring, minlength=len(MATERIALS)) / len(ring)
        assert share[M["parking"]] > 0.5, share
        assert 0.02 < share[M["marking"]] < 0.35, share


def _driveway_reaches_street(gc: GroundCover, foot) -> bool:
    mat = gc.materials
    drive = (mat == M["driveway"]).astype(np.uint8)
    n, lab = cv2.connectedComponents(drive, connectivity=4)
    touch = np.isin(_labels_near(gc, lab, foot, 1.0), np.arange(1, n))
    comps = np.unique(_labels_near(gc, lab, foot, 1.0)[touch])
    road = np.isin(mat, [M["street"], M["sidewalk"]]).astype(np.uint8)
    road_near = cv2.dilate(road, np.ones((3, 3), np.uint8)) > 0
    return any((road_near & (lab == c)).any() for c in comps)


def _labels_near(gc, lab, geom, hi):
    fake = GroundCover(gc.origin, gc.cell_m, lab, gc.trees)
    return _cells_near(fake, geom, 0.0, hi)


def test_driveway_connects_house_to_street(hand, hand_osm):
    for gc in (hand, hand_osm):
        assert _driveway_reaches_street(gc, HOUSE_B)
        # house A's driveway starts at its garage (it lies in A's back yard): the pad is concrete
        assert _driveway_reaches_street(gc, GARAGE_A)
        assert (gc.material_at(16.5, 34.5) == M["driveway"]).all()
    # with the synthetic street, the strip stops at the sidewalk: the sidewalk runs on
    assert (hand.material_at(np.arange(0, 50, 0.5), 7.0) == M["sidewalk"]).all()


def test_synthetic_streets_sidewalks_and_markings():
    size = (400.0, 400.0)
    city = synthetic_city(5, size)
    lay = synthetic_layout(5, size)
    gc = ground_cover(city, streets=lay.streets, seed=0)
    t = np.arange(5.0, 395.0, 0.5)
    for s in lay.streets:
        others = [o for o in lay.streets if o.axis != s.axis]
        free = np.ones(len(t), bool)
        for o in others:                       # leave out the crossings
            free &= np.abs(t - o.centre) > o.width / 2 + 1.0
        tt = t[free]

        def pt(off, s=s, tt=tt):
            line = np.full(len(tt), s.centre + off)
            return (line, tt) if s.axis == "x" else (tt, line)
        centre = gc.material_at(*pt(0.0))
        assert np.isin(centre, [M["street"], M["marking"]]).all()
        for sgn in (-1, 1):
            edge = gc.material_at(*pt(sgn * (s.width / 2 - 1.0)))
            assert (edge == M["sidewalk"]).all()
        if s.arterial:   # dashed centre line: markings on about 3/12 of it
            share = (centre == M["marking"]).mean()
            assert 0.15 < share < 0.35, share
        else:
            assert not (centre == M["marking"]).any()


def _assert_trees_ok(gc: GroundCover, city: City):
    t = gc.trees
    assert len(t) > 0
    feet = [b.footprint for b in city.buildings]
    d = np.array([min(shapely.distance(f, shapely.Point(x, y)) for f in feet) for x, y in zip(t.x, t.y)])
    assert (d >= 0.6 * t.crown_radius_m - 1e-9).all()
    assert ((t.crown_radius_m >= 2) & (t.crown_radius_m <= 6)).all()
    assert ((t.top_m >= 6) & (t.top_m <= 20)).all()
    ratio = t.crown_base_m / t.top_m
    assert ((ratio >= 0.3) & (ratio <= 0.5)).all()
    assert set(np.unique(t.kind)) <= {0, 1}
    on = gc.material_at(t.x, t.y)
    assert not np.isin(on, [M["street"], M["parking"], M["driveway"], M["marking"], M["building"]]).any()


def test_trees_never_centred_in_footprints(hand):
    _assert_trees_ok(hand, _city())
    city = synthetic_city(2, (300.0, 300.0))
    gc = ground_cover(city, streets=synthetic_layout(2, (300.0, 300.0)).streets, seed=3)
    _assert_trees_ok(gc, city)
    assert np.isin(gc.material_at(gc.trees.x, gc.trees.y), [M["lawn"], M["soil"], M["path"]]).any()


def test_deterministic_and_seeded():
    city = _city()
    a = ground_cover(city, streets=STREET, seed=4)
    b = ground_cover(city, streets=STREET, seed=4)
    c = ground_cover(city, streets=STREET, seed=5)
    assert a.key == b.key != c.key
    assert np.array_equal(a.materials, b.materials)
    for f in ("x", "y", "crown_radius_m", "crown_base_m", "top_m", "kind"):
        assert np.array_equal(getattr(a.trees, f), getattr(b.trees, f))
    assert not (len(a.trees) == len(c.trees) and np.array_equal(a.trees.x, c.trees.x))
    assert ground_key(city, seed=4) != ground_key(city, seed=4, yard_m=8.0)


def test_material_at_outside_and_inside(hand):
    x0, y0, x1, y1 = hand.extent
    out = hand.material_at([x0 - 1, x1 + 5, 0.5 * (x0 + x1), np.nan], [y0, y0, y1 + 0.1, 3.0])
    assert (out == M["grass"]).all() and out.dtype == np.uint8
    r, c = 123, 456
    x = x0 + (c + 0.5) * hand.cell_m
    y = y0 + (r + 0.5) * hand.cell_m
    assert hand.material_at(x, y) == hand.materials[r, c]
    assert hand.material_at(np.zeros((2, 3)) + x, y).shape == (2, 3)


def test_bad_input_is_one_line():
    for kw in ({"cell_m": 0.0}, {"yard_m": -1.0}, {"seed": 1.5}, {"streets": (Street("z", 0, 10, False),)}):
        with pytest.raises(ValueError, match="ground_cover") as e:
            ground_cover(_city(), **kw)
        assert "\n" not in str(e.value)


def test_tree_tiles_outward_and_indexed(hand):
    t = hand.trees
    tiles = tree_tiles(t, tile_m=50.0, seed=2)
    seen = np.zeros(len(t), int)
    for v, f, idx in tiles:
        assert v.shape[1] == 3 and f.shape[1] == 3 and f.dtype == np.int64 and len(idx) == len(f)
        assert f.min() >= 0 and f.max() < len(v)
        tri = v[f]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        mid = np.where(t.kind[idx] == 1, t.crown_base_m[idx] + 0.25 * (t.top_m[idx] - t.crown_base_m[idx]),
                       0.5 * (t.crown_base_m[idx] + t.top_m[idx]))
        inside = np.stack([t.x[idx], t.y[idx], mid], 1)
        assert (np.einsum("ij,ij->i", n, tri.mean(axis=1) - inside) > 0).all()
        # one tile: all its trees in one 50 m square
        assert len(np.unique(np.floor(t.x[idx] / 50.0))) == 1 and len(np.unique(np.floor(t.y[idx] / 50.0))) == 1
        ids, counts = np.unique(idx, return_counts=True)
        assert (counts >= 16).all() and (counts <= 40).all()
        seen[ids] += 1
        # crowns stay within their radius (plus jitter) and between base and top
        d = np.hypot(tri[..., 0] - t.x[idx, None], tri[..., 1] - t.y[idx, None])
        assert (d <= 1.13 * t.crown_radius_m[idx, None]).all()
        assert (tri[..., 2] >= t.crown_base_m[idx, None] - 0.8).all() and (tri[..., 2] <= t.top_m[idx, None] + 0.8).all()
    assert (seen == 1).all()
    a = tree_tiles(t, tile_m=50.0, seed=2)
    assert all(np.array_equal(p[0], q[0]) for p, q in zip(a, tiles))


def test_cache_rebuilds_corrupt_and_foreign_files(tmp_path):
    city = _city()
    a = cached_ground_cover(city, tmp_path, streets=STREET, seed=1)
    files = list((tmp_path / "ground").glob("*.npz"))
    assert [f.name for f in files] == [f"{a.key[:24]}.npz"]
    b = cached_ground_cover(city, tmp_path, streets=STREET, seed=1)
    assert np.array_equal(a.materials, b.materials) and np.array_equal(a.trees.x, b.trees.x)
    files[0].write_bytes(b"not a zip file")
    c = cached_ground_cover(city, tmp_path, streets=STREET, seed=1)
    assert np.array_equal(a.materials, c.materials)
    with np.load(files[0]) as z:
        assert str(z["key"]) == a.key
    # a foreign entry under this name (another city's) is not taken
    other = cached_ground_cover(City("o", city.frame, city.buildings[:2]), tmp_path / "x", seed=1)
    (tmp_path / "x" / "ground" / f"{other.key[:24]}.npz").replace(files[0])
    d = cached_ground_cover(city, tmp_path, streets=STREET, seed=1)
    assert d.materials.shape == a.materials.shape and np.array_equal(a.materials, d.materials)
    assert not list((tmp_path / "ground").glob("*.tmp"))


def test_portland_shares():
    if not all((data_dir() / "portland" / f"1n2e34{s}.osm").is_file() for s in "abcd"):
        pytest.skip(f"Portland OSM files not under {data_dir()}")
    import os

    from scmp_sim.world.scenario import load_scenario

    os.environ.setdefault("SCMP_DATA_DIR", str(data_dir()))
    city = load_scenario("portland-gateway-100").city
    t0 = time.perf_counter()
    gc = ground_cover(city)
    dt = time.perf_counter() - t0
    sh = gc.shares()
    print(f"portland-gateway-100: {dt:.1f} s, {gc.materials.shape}, {len(gc.trees)} trees, "
          + ", ".join(f"{k} {100 * v:.1f}%" for k, v in sh.items()))
    assert dt < 30.0                      # < 15 s on an idle core (measured ~5 s)
    assert 0.20 < sh["lawn"] < 0.60
    assert 0.05 < sh["street"] < 0.40 and 0.01 < sh["sidewalk"] < 0.10
    assert 0.05 < sh["building"] < 0.30
    assert 0.005 < sh["driveway"] < 0.05 and 0.01 < sh["parking"] < 0.20 and sh["marking"] > 0.001
    assert 0.002 < sh["soil"] < 0.03 and sh["grass"] > 0.05
    assert 2000 < len(gc.trees) < 15000
