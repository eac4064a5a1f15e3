"""Building meshes (scmp_sim.world.mesh): closed extrusions of the right volume, colours by class
and height, merged per-class meshes, the content-addressed cache, and grid worlds as cities."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import trimesh
from shapely.geometry import MultiPolygon, Point, Polygon, box

from planner.generate import random_world
from scmp_sim.world import mesh
from scmp_sim.world.city import Building, BuildingClass, City, WorldDataError
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.mesh import (
    MESHED_CLASSES,
    build_meshes,
    building_colour,
    building_mesh,
    city_key,
    class_meshes,
    default_cache_dir,
    grid_city,
)
from scmp_sim.world.synthetic import synthetic_city

FRAME = GeoFrame(45.5263, -122.5480)
C = BuildingClass


def bld(fp, height=10.0, cls=C.SPARSE, base=0.0, sid="t/1") -> Building:
    return Building(footprint=fp, height=height, cls=cls, source_id=sid, base=base)


def luminance(rgba) -> float:
    r, g, b = (float(x) for x in rgba[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


HOLE = Polygon([(0, 0), (30, 0), (30, 20), (0, 20)], [[(5, 5), (5, 15), (25, 15), (25, 5)]])
L_SHAPE = Polygon([(0, 0), (12, 0), (12, 6), (5, 6), (5, 10), (0, 10)])
MULTI = MultiPolygon([box(0, 0, 10, 10),
                      Polygon([(20, 0), (40, 0), (40, 20), (20, 20)], [[(25, 5), (25, 15), (35, 15), (35, 5)]])])
CLOCKWISE = Polygon([(0, 0), (0, 8), (9, 8), (9, 0)])


@pytest.mark.parametrize("fp", [box(100, 200, 112, 210), HOLE, L_SHAPE, MULTI, CLOCKWISE],
                         ids=["box", "hole", "L", "multipolygon", "clockwise"])
@pytest.mark.parametrize("base", [0.0, 7.5])
def test_building_mesh_is_closed_with_volume_area_times_height(fp, base):
    m = building_mesh(bld(fp, height=6.3, base=base))
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0  # outward normals
    assert m.volume == pytest.approx(fp.area * 6.3, rel=0.01)
    assert m.bounds[0, 2] == pytest.approx(base) and m.bounds[1, 2] == pytest.approx(base + 6.3)
    assert np.allclose(m.bounds[:, :2], np.reshape(fp.bounds, (2, 2)))


def test_hole_is_open_and_multipolygon_has_two_bodies():
    m = building_mesh(bld(HOLE, height=5.0))
    # the roof covers the ring and nothing of the courtyard
    up = m.face_normals[:, 2] > 0.999
    assert np.isclose(m.area_faces[up].sum(), HOLE.area)
    centres = m.triangles_center[up]
    assert all(HOLE.covers(Point(x, y)) for x, y, _ in centres)
    # walls around the courtyard face into it (outward from the solid)
    inner = (np.abs(m.triangles_center[:, 0] - 5.0) < 1e-9) & (np.abs(m.face_normals[:, 2]) < 1e-9)
    assert inner.any() and (m.face_normals[inner, 0] > 0.999).all()
    mm = building_mesh(bld(MULTI, height=5.0))
    assert len(mm.split(only_watertight=True)) == 2


def test_invalid_footprint_is_repaired_and_bad_buildings_are_refused():
    bowtie = Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])  # self-intersecting
    m = building_mesh(bld(bowtie, height=4.0))
    assert m.is_watertight and m.volume == pytest.approx(50.0 * 4.0, rel=0.01)
    with pytest.raises(ValueError, match="ignored"):
        building_mesh(bld(box(0, 0, 3, 3), cls=C.IGNORED))
    with pytest.raises(WorldDataError, match="t/1"):
        building_mesh(bld(box(0, 0, 10, 10), height=0.0))
    with pytest.raises(WorldDataError, match="empty"):
        building_mesh(bld(Polygon(), height=3.0))


def test_colours_by_class_and_darker_with_height():
    heights = [2.0, 4.6, 8.0, 12.0, 18.0, 30.0, 60.0]
    for cls in MESHED_CLASSES:
        cols = [building_colour(cls, h) for h in heights]
        lum = [luminance(c) for c in cols]
        assert all(a > b for a, b in zip(lum, lum[1:])), (cls, lum)
        for c in cols:
            r, g, b = (int(x) for x in c[:3])
            if cls.residential:
                assert r > g and r > b, (cls, c)       # reds
            else:
                assert b > r and b > g, (cls, c)       # blues
    at = {cls: tuple(building_colour(cls, 6.0)) for cls in MESHED_CLASSES}
    assert len(set(at.values())) == 4                  # sparse / medium / dense / obstacle distinct
    with pytest.raises(ValueError):
        building_colour(C.IGNORED, 3.0)
    # the mesh carries its building's colour on every vertex and face
    m = building_mesh(bld(L_SHAPE, height=18.0, cls=C.DENSE))
    want = building_colour(C.DENSE, 18.0)
    assert (m.visual.vertex_colors == want).all() and (m.visual.face_colors == want).all()


@pytest.fixture(scope="module")
def small_city() -> City:
    return synthetic_city(3, (400, 400))


def test_class_meshes_merge_every_modelled_building(small_city):
    merged = class_meshes(small_city)
    assert C.IGNORED not in merged
    assert small_city.of_class(C.IGNORED), "the fixture should contain ignored sheds"
    for cls in MESHED_CLASSES:
        bs = small_city.of_class(cls)
        if not bs:
            assert cls not in merged
            continue
        parts = [building_mesh(b) for b in bs]
        m = merged[cls]
        assert len(m.faces) == sum(len(p.faces) for p in parts)
        assert len(m.vertices) == sum(len(p.vertices) for p in parts)
        assert m.is_watertight
        assert m.volume == pytest.approx(sum(b.area * b.height for b in bs), rel=0.01)


def test_build_meshes_exports_and_cuts_buildings(small_city, tmp_path):
    ms = build_meshes(small_city, tmp_path)
    assert not ms.from_cache
    assert ms.paths.directory.parent == tmp_path and ms.paths.directory.name == city_key(small_city)[:24]
    assert len(ms) == len(small_city.modelled())
    assert [p.name for p in tmp_path.iterdir()] == [ms.paths.directory.name]  # no temp folder left
    man = json.loads(ms.paths.manifest.read_text())
    assert man["key"] == ms.key and len(man["buildings"]) == len(ms)
    # per building: the cut from the merged mesh equals the building's own mesh
    for k in (0, len(small_city.buildings) // 2, len(small_city.buildings) - 1):
        b = small_city.buildings[k]
        if b.cls is C.IGNORED:
            with pytest.raises(KeyError):
                ms.building(k)
            continue
        cut, own = ms.building(k), building_mesh(b)
        assert np.allclose(cut.vertices, own.vertices) and (cut.faces == own.faces).all()
        assert (cut.visual.vertex_colors == own.visual.vertex_colors).all()
        assert ms.record(b.source_id).index == k
    # face ranges tile each merged mesh
    for cls, m in ms.meshes.items():
        rs = [r for r in ms.records if r.cls is cls]
        assert rs[0].face_start == 0 and rs[-1].face_stop == len(m.faces)
        assert all(a.face_stop == b.face_start for a, b in zip(rs, rs[1:]))
    # the OBJ files read back with their colours; the GLB has one node per building
    for cls, path in ms.paths.obj.items():
        back = trimesh.load(path, process=False, maintain_order=True)
        assert np.allclose(back.vertices, ms.meshes[cls].vertices, atol=1e-6)
        assert (back.faces == ms.meshes[cls].faces).all()
        assert (np.abs(back.visual.vertex_colors.astype(int) - ms.meshes[cls].visual.vertex_colors) <= 1).all()
    scene = trimesh.load(ms.paths.glb)
    assert len(scene.geometry) == len(ms)
    rec = ms.records[0]
    assert rec.source_id in scene.graph.nodes


def test_cache_hit_is_fast_and_rewrites_nothing(small_city, tmp_path):
    t0 = time.perf_counter()
    cold = build_meshes(small_city, tmp_path)
    t_cold = time.perf_counter() - t0
    files = sorted(p for p in cold.paths.directory.iterdir())
    stamps = {p: p.stat().st_mtime_ns for p in files}
    time.sleep(0.02)
    t0 = time.perf_counter()
    warm = build_meshes(small_city, tmp_path)
    t_warm = time.perf_counter() - t0
    assert warm.from_cache and warm.key == cold.key
    assert t_warm < 0.5 * t_cold, (t_warm, t_cold)
    assert sorted(warm.paths.directory.iterdir()) == files
    assert {p: p.stat().st_mtime_ns for p in files} == stamps
    for cls in cold.meshes:
        assert np.array_equal(warm.meshes[cls].vertices, cold.meshes[cls].vertices)
        assert np.array_equal(warm.meshes[cls].faces, cold.meshes[cls].faces)
        assert np.array_equal(warm.meshes[cls].visual.vertex_colors, cold.meshes[cls].visual.vertex_colors)
    assert warm.records == cold.records


def test_cache_key_follows_content_and_damaged_entries_are_rebuilt(small_city, tmp_path):
    k = city_key(small_city)
    assert city_key(City("other name", GeoFrame(0, 0), small_city.buildings)) == k
    b0 = small_city.buildings[0]
    taller = Building(b0.footprint, b0.height + 1.0, b0.cls, b0.source_id, b0.base, b0.height_rule)
    changed = City(small_city.name, small_city.frame, (taller,) + small_city.buildings[1:])
    assert city_key(changed) != k
    ms = build_meshes(small_city, tmp_path)
    ms.paths.arrays.unlink()                      # damage the entry
    again = build_meshes(small_city, tmp_path)
    assert not again.from_cache and again.paths.arrays.is_file()
    assert build_meshes(small_city, tmp_path).from_cache


def test_interrupted_build_leaves_no_entry(small_city, tmp_path, monkeypatch):
    def boom(tmp, *a, **k):
        (tmp / "manifest.json").write_text("{half")
        raise KeyboardInterrupt
    monkeypatch.setattr(mesh, "_write_entry", boom)
    with pytest.raises(KeyboardInterrupt):
        build_meshes(small_city, tmp_path)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    assert not build_meshes(small_city, tmp_path).from_cache


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("SCMP_CACHE_DIR", str(tmp_path))
    assert default_cache_dir() == tmp_path / "meshes"
    monkeypatch.delenv("SCMP_CACHE_DIR")
    assert default_cache_dir() == mesh.Path.home() / ".cache" / "scmp-sim" / "meshes"


def test_grid_city_one_box_per_obstacle_voxel(tmp_path):
    world = random_world(np.random.default_rng(11), (10, 10, 10), 0.3, 0.1).world
    cs = 10.0
    city = grid_city(world, cs)
    n = int(world.obstacles.sum())
    assert len(city.buildings) == n and city.frame == GeoFrame(45.5263, -122.5480)
    region = {tuple(int(v) for v in c): world.risk_classes[k].name
              for c, k in zip(world.region_centres, world.region_classes)}
    assert region and all(world.obstacles[c] for c in region)
    for b in city.buildings:
        x, y, z = (int(v) for v in b.source_id.removeprefix("cell/").split(","))
        assert world.obstacles[x, y, z]
        assert b.footprint.equals(box(x * cs, y * cs, (x + 1) * cs, (y + 1) * cs))
        assert b.base == z * cs and b.height == cs
        assert b.cls is (C(region[(x, y, z)]) if (x, y, z) in region else C.OBSTACLE)
    assert sum(1 for b in city.buildings if b.cls.residential) == len(region)
    merged = build_meshes(city, tmp_path).meshes
    assert sum(m.volume for m in merged.values()) == pytest.approx(n * cs ** 3, rel=0.01)
    for cls in (C.SPARSE, C.MEDIUM, C.DENSE):
        nc = sum(1 for v in region.values() if v == cls.value)
        if nc:
            assert merged[cls].volume == pytest.approx(nc * cs ** 3, rel=0.01)


def test_grid_city_region_on_free_cell_is_warned():
    world = random_world(np.random.default_rng(2), (4, 4, 3), 0.2, 0.1).world
    free = tuple(int(v) for v in np.argwhere(~world.obstacles)[1])
    w2 = type(world)(world.obstacles, np.vstack([world.region_centres, [free]]),
                     np.r_[world.region_classes, 0], world.start, world.goal, world.risk_classes)
    city = grid_city(w2, 5.0, frame=FRAME)
    assert len(city.buildings) == int(world.obstacles.sum())
    assert any(str(free) in w for w in city.warnings)
    with pytest.raises(ValueError):
        grid_city(world, 0.0)
