"""OSM import on the real Portland files (1N2E34 a-d), PBF, crafted files, and the tag mapping.

The real data lives outside the repository: $SCMP_DATA_DIR/portland, else <repo>/../shared/data/portland.
Tests that need it skip (with the path they looked in) when it is absent.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections import Counter
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import numpy as np
import osmium
import pytest
import tomllib
from shapely.geometry import Polygon

from scmp_sim.world.city import BuildingClass, WorldDataError
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.mapping import (
    TagMapping,
    classify_feature,
    parse_height,
    parse_levels,
)
from scmp_sim.world.osm import load_osm

REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SCMP_DATA_DIR") or REPO.parent / "shared" / "data")
PORTLAND = DATA / "portland"
QUARTERS = [PORTLAND / f"1n2e34{q}.osm" for q in "abcd"]

needs_portland = pytest.mark.skipif(
    not all(p.is_file() for p in QUARTERS),
    reason=f"Portland OSM files 1n2e34{{a,b,c,d}}.osm not found in {PORTLAND} (set SCMP_DATA_DIR)")

# What the default mapping must make of each building value in the Portland files.
EXPECTED_CLASS = {"detached": BuildingClass.SPARSE, "apartments": BuildingClass.DENSE,
                  "yes": BuildingClass.OBSTACLE, "garage": BuildingClass.IGNORED}
R_EARTH = 6371008.8


def _deg7(text: str) -> float:
    """A coordinate rounded as libosmium stores it: 1e-7 degree, halves away from zero."""
    return float(Decimal(text).quantize(Decimal("1e-7"), rounding=ROUND_HALF_UP))


# -- independent reading of the XML -------------------------------------------------------------


def _xml(path: Path) -> dict:
    """Nodes, ways, relations and the tagged buildings of one file, read with ElementTree only."""
    root = ET.parse(path).getroot()
    # osmium keeps coordinates at 1e-7 degree (the files carry 9 decimals): round alike
    nodes = {int(n.get("id")): (_deg7(n.get("lon")), _deg7(n.get("lat"))) for n in root.iter("node")}
    ways, rels, buildings = {}, {}, {}
    for w in root.iter("way"):
        tags = {t.get("k"): t.get("v") for t in w.iter("tag")}
        ways[int(w.get("id"))] = ([int(nd.get("ref")) for nd in w.iter("nd")], tags)
        if "building" in tags:
            buildings[f"way/{w.get('id')}"] = tags
    for r in root.iter("relation"):
        tags = {t.get("k"): t.get("v") for t in r.iter("tag")}
        rels[int(r.get("id"))] = ([(m.get("type"), int(m.get("ref")), m.get("role")) for m in r.iter("member")], tags)
        if "building" in tags:
            buildings[f"relation/{r.get('id')}"] = tags
    return {"nodes": nodes, "ways": ways, "rels": rels, "buildings": buildings}


def _sphere_area(lonlat: list[tuple[float, float]]) -> float:
    """Shoelace area (m2) on a local equirectangular projection of a sphere: independent of pyproj."""
    a = np.array(lonlat)
    lat0 = math.radians(a[:, 1].mean())
    x = np.radians(a[:, 0]) * R_EARTH * math.cos(lat0)
    y = np.radians(a[:, 1]) * R_EARTH
    return abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))) / 2


def _independent_area(x: dict, fid: str) -> float:
    kind, sid = fid.split("/")
    if kind == "way":
        return _sphere_area([x["nodes"][r] for r in x["ways"][int(sid)][0]])
    members = x["rels"][int(sid)][0]
    area = 0.0
    for _, ref, role in members:  # the Portland relations have one closed way per role
        ring = _sphere_area([x["nodes"][r] for r in x["ways"][ref][0]])
        area += ring if role == "outer" else -ring
    return area


@pytest.fixture(scope="module")
def xmls():
    return {p.name: _xml(p) for p in QUARTERS}


@pytest.fixture(scope="module")
def quarters():
    return {p.name: load_osm(p) for p in QUARTERS}


@pytest.fixture(scope="module")
def merged():
    return load_osm(QUARTERS)


def _fid(b) -> str:
    return b.source_id.split(":")[-1]


# -- the real files -----------------------------------------------------------------------------


@needs_portland
@pytest.mark.parametrize("q", "abcd")
def test_every_tagged_building_is_imported(q, xmls, quarters):
    x, city = xmls[f"1n2e34{q}.osm"], quarters[f"1n2e34{q}.osm"]
    assert {b.source_id for b in city.buildings} == set(x["buildings"])
    assert Counter(b.tags["building"] for b in city.buildings) == Counter(t["building"] for t in x["buildings"].values())
    assert not [w for w in city.warnings if "skipped" in w or "repaired" in w], city.warnings


@needs_portland
@pytest.mark.parametrize("q", "abcd")
def test_class_counts_equal_tag_counts(q, xmls, quarters):
    """Per building value: class count + footprints under 30 m2 (ignored) == tag count, and the
    area rule agrees with an independent (spherical) area."""
    x, city = xmls[f"1n2e34{q}.osm"], quarters[f"1n2e34{q}.osm"]
    tag_counts = Counter(t["building"] for t in x["buildings"].values())
    assert set(tag_counts) <= set(EXPECTED_CLASS), f"unexpected building values {set(tag_counts)}"
    small = "footprint < 30 m2"
    for value, n in tag_counts.items():
        bs = [b for b in city.buildings if b.tags["building"] == value]
        by_class = [b for b in bs if b.cls is EXPECTED_CLASS[value]]
        by_area = [b for b in bs if b.ignored_reason == small]
        if EXPECTED_CLASS[value] is BuildingClass.IGNORED:
            assert all(b.ignored_reason == "garage/shed" for b in bs)
            assert len(by_class) == n
        else:
            assert len(by_class) + len(by_area) == n, value
    for b in city.buildings:
        a = _independent_area(x, b.source_id)
        assert b.area == pytest.approx(a, rel=0.01), b.source_id
        if abs(a - 30.0) > 0.5 and b.ignored_reason != "garage/shed":
            assert (b.ignored_reason == small) == (a < 30.0), (b.source_id, a)


@needs_portland
def test_portland_totals(merged, quarters):
    counts = merged.counts()
    assert counts == {"sparse": 1406, "medium": 0, "dense": 114, "obstacle": 302, "ignored": 435}
    assert len(merged.buildings) == sum(len(c.buildings) for c in quarters.values()) == 2257
    assert 2200 <= len(merged.modelled()) + len(merged.of_class(BuildingClass.IGNORED)) <= 2300
    ids = [b.source_id for b in merged.buildings]
    assert len(set(ids)) == len(ids)
    assert all(i.startswith("1n2e34") and ":" in i for i in ids)  # ids collide across the files
    assert merged.name == "1n2e34a+1n2e34b+1n2e34c+1n2e34d"
    assert sum(b.ignored_reason == "footprint < 30 m2" for b in merged.buildings) == 31
    w, s, e, n = merged.bounds()  # about 1.53 km x 1.56 km, centred on the bbox centre
    assert 1450 < e - w < 1700 and 1450 < n - s < 1700
    assert abs(e + w) < 50 and abs(n + s) < 50
    assert merged.frame.alt == 0.0 and all(b.base == 0.0 for b in merged.buildings)


@needs_portland
def test_height_rules(merged):
    rules = Counter(b.height_rule for b in merged.buildings)
    assert set(rules) == {"height", "levels", "class_default"}, rules
    for b in merged.buildings:
        t = b.tags
        if "height" in t:
            assert b.height_rule == "height" and b.height == pytest.approx(float(t["height"]))
        elif "building:levels" in t:
            assert b.height_rule == "levels" and b.height == pytest.approx(3.0 * float(t["building:levels"]))
        else:
            assert b.height_rule == "class_default"
            assert b.height == {BuildingClass.SPARSE: 4.6, BuildingClass.DENSE: 12.0, BuildingClass.OBSTACLE: 6.0,
                                BuildingClass.IGNORED: 3.0, BuildingClass.MEDIUM: 7.0}[b.cls]
    assert max(b.height for b in merged.buildings) == pytest.approx(17.7)
    assert np.median([b.height for b in merged.of_class(BuildingClass.SPARSE)]) == pytest.approx(4.6, abs=0.15)
    n_default = sum(b.height_rule == "class_default" for b in merged.buildings)
    summary = [w for w in merged.warnings if "class default heights used" in w]
    assert sum(int(w.split(": ")[1].split()[0]) for w in summary) == n_default


@needs_portland
def test_multipolygon_keeps_its_hole(xmls, quarters):
    x, city = xmls["1n2e34a.osm"], quarters["1n2e34a.osm"]
    by_id = {b.source_id: b for b in city.buildings}
    members, tags = x["rels"][-2918]
    outer = [ref for _, ref, role in members if role == "outer"]
    inner = [ref for _, ref, role in members if role == "inner"]
    assert outer == [-2919] and inner == [-2936]
    b = by_id["relation/-2918"]
    assert b.footprint.geom_type == "Polygon" and len(b.footprint.interiors) == 1
    assert b.tags["building"] == "yes" and b.height == pytest.approx(4.3) and "type" not in b.tags

    def ring(way):
        ll = np.array([x["nodes"][r] for r in x["ways"][way][0]])
        return Polygon(np.column_stack(city.frame.to_local(ll[:, 0], ll[:, 1])))

    assert b.area == pytest.approx(ring(-2919).area - ring(-2936).area, rel=1e-9)
    assert ring(-2936).area > 1.0
    # the member ways (untagged) are not buildings of their own
    assert "way/-2919" not in by_id and "way/-2936" not in by_id
    rels = [k for k in x["buildings"] if k.startswith("relation/")]
    assert len(rels) == 2 and all(len(by_id[k].footprint.interiors) == 1 for k in rels)


@needs_portland
def test_pbf_round_trip(tmp_path, quarters):
    src = QUARTERS[1]  # 1n2e34b: three multipolygon relations
    pbf = tmp_path / "1n2e34b.osm.pbf"
    writer = osmium.SimpleWriter(str(pbf))  # negative ids survive PBF: no remapping needed

    class Copy(osmium.SimpleHandler):
        def node(self, n):
            writer.add_node(n)

        def way(self, w):
            writer.add_way(w)

        def relation(self, r):
            writer.add_relation(r)

    Copy().apply_file(str(src))
    writer.close()
    city = load_osm(pbf, frame=quarters[src.name].frame)
    ref = quarters[src.name]
    assert city.counts() == ref.counts()
    a = {b.source_id: (b.area, b.height, b.height_rule, b.cls) for b in city.buildings}
    r = {b.source_id: (b.area, b.height, b.height_rule, b.cls) for b in ref.buildings}
    assert a.keys() == r.keys()
    for k in a:  # PBF stores coordinates at 1e-7 degree, like the XML
        assert a[k][0] == pytest.approx(r[k][0], rel=1e-6) and a[k][1:] == r[k][1:]


@needs_portland
def test_geoframe_round_trip(merged):
    f = merged.frame
    rng = np.random.default_rng(3)
    lon = rng.uniform(-122.5577, -122.5381, 1000)
    lat = rng.uniform(45.5193, 45.5333, 1000)
    e, n = f.to_local(lon, lat)
    lon2, lat2 = f.to_lonlat(e, n)
    assert np.max(np.abs(lon2 - lon)) < 1e-7 and np.max(np.abs(lat2 - lat)) < 1e-7
    assert np.max(np.abs(e)) < 1000 and np.max(np.abs(n)) < 1000
    e0, n0 = f.to_local(f.lon, f.lat)
    assert abs(float(e0)) < 1e-6 and abs(float(n0)) < 1e-6


@needs_portland
def test_given_frame_and_use_ele(quarters):
    frame = GeoFrame(lat=45.52, lon=-122.55, alt=80.0)
    city = load_osm(QUARTERS[3], frame=frame, mapping=TagMapping(use_ele=True))
    assert city.frame == frame
    ref = {b.source_id: b for b in quarters["1n2e34d.osm"].buildings}
    for b in city.buildings[:50]:
        assert b.base == pytest.approx(float(b.tags["ele"]) - 80.0)
        assert b.area == pytest.approx(ref[b.source_id].area, rel=1e-4)
    # default frame with use_ele: alt at the lowest ele
    city2 = load_osm(QUARTERS[3], mapping=TagMapping(use_ele=True))
    assert city2.frame.alt == pytest.approx(min(float(b.tags["ele"]) for b in city2.buildings if "ele" in b.tags))
    assert min(b.base for b in city2.buildings) == pytest.approx(0.0)


# -- crafted files ------------------------------------------------------------------------------

LON, LAT = -122.55, 45.526
DX, DY = 0.0001283, 0.00009  # ~10 m


def _osm(tmp_path: Path, body: str, name: str = "t.osm") -> Path:
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0"?>\n<osm version="0.6">\n{body}\n</osm>\n')
    return p


def _square_nodes(first_id: int, i: float, j: float = 0.0, s: float = 1.0) -> tuple[str, list[int]]:
    x0, y0 = LON + i * DX, LAT + j * DY
    pts = [(x0, y0), (x0 + s * DX, y0), (x0 + s * DX, y0 + s * DY), (x0, y0 + s * DY)]
    ids = list(range(first_id, first_id - 4, -1))
    xml = "\n".join(f'<node id="{k}" lat="{y:.7f}" lon="{x:.7f}"/>' for k, (x, y) in zip(ids, pts))
    return xml, ids


def _way(wid: int, refs: list[int], tags: dict) -> str:
    return (f'<way id="{wid}">' + "".join(f'<nd ref="{r}"/>' for r in refs)
            + "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items()) + "</way>")


def test_crafted_class_default_and_classes(tmp_path):
    values = ["house", "detached", "duplex", "semidetached_house", "terrace", "residential", "apartments",
              "dormitory", "yes", "commercial", "school", "church", "spaceport", "garage", "garages", "shed",
              "carport", "hut", "roof"]
    nodes, ways = [], []
    for k, v in enumerate(values):
        xml, ids = _square_nodes(-100 * (k + 1), 2 * k)
        nodes.append(xml)
        ways.append(_way(-(k + 1), ids + ids[:1], {"building": v}))
    city = load_osm(_osm(tmp_path, "\n".join(nodes + ways)))
    by_value = {b.tags["building"]: b for b in city.buildings}
    want = {"house": "sparse", "detached": "sparse", "duplex": "medium", "semidetached_house": "medium",
            "terrace": "medium", "residential": "medium", "apartments": "dense", "dormitory": "dense"}
    for v, b in by_value.items():
        assert b.cls.value == want.get(v, "ignored" if v in ("garage", "garages", "shed", "carport", "hut", "roof")
                                       else "obstacle"), v
        assert b.height_rule == "class_default"
        assert b.height == {"sparse": 4.6, "medium": 7.0, "dense": 12.0, "obstacle": 6.0, "ignored": 3.0}[b.cls.value]
        assert b.ignored_reason == ("garage/shed" if b.cls is BuildingClass.IGNORED else "")
        assert b.area == pytest.approx(100.0, rel=0.02)
    assert f"{len(values)} of {len(values)} buildings have no usable height or levels" in " ".join(city.warnings)


def test_crafted_relation_joins_open_segments_old_style_tags(tmp_path):
    """Outer ring from two open ways, an inner ring, building tag on the outer way (old style)."""
    big, ids = _square_nodes(-1, 0, 0, s=4.0)   # 40 m x 40 m
    hole, hids = _square_nodes(-11, 1, 1, s=1.0)  # 10 m x 10 m inside
    other, oids = _square_nodes(-21, 8, 0)       # a separate house
    a, b, c, d = ids
    body = "\n".join([big, hole, other,
                      _way(-101, [a, b, c], {"building": "apartments", "building:levels": "4"}),
                      _way(-102, [a, d, c], {}),
                      _way(-103, hids + hids[:1], {"building": "yes"}),
                      _way(-104, oids + oids[:1], {"building": "house", "height": "7.5 m"}),
                      '<relation id="-200"><member type="way" ref="-101" role="outer"/>'
                      '<member type="way" ref="-102" role="outer"/><member type="way" ref="-103" role="inner"/>'
                      '<tag k="type" v="multipolygon"/></relation>'])
    city = load_osm(_osm(tmp_path, body))
    by_id = {b.source_id: b for b in city.buildings}
    assert set(by_id) == {"relation/-200", "way/-104"}, city.warnings  # inner way -103 not a building
    r = by_id["relation/-200"]
    assert r.cls is BuildingClass.DENSE and r.height_rule == "levels" and r.height == pytest.approx(12.0)
    assert len(r.footprint.interiors) == 1
    assert r.area == pytest.approx(1600 - 100, rel=0.02)
    h = by_id["way/-104"]
    assert h.height_rule == "height" and h.height == 7.5 and h.cls is BuildingClass.SPARSE
    assert not city.warnings


def test_crafted_island_in_courtyard_and_multi_outer(tmp_path):
    big, ids = _square_nodes(-1, 0, 0, s=5.0)     # 50 x 50
    court, cids = _square_nodes(-11, 1, 1, s=3.0)  # 30 x 30 courtyard
    island, iids = _square_nodes(-21, 2, 2, s=1.0)  # 10 x 10 building inside the courtyard
    body = "\n".join([big, court, island,
                      _way(-101, ids + ids[:1], {}), _way(-102, cids + cids[:1], {}), _way(-103, iids + iids[:1], {}),
                      '<relation id="-200"><member type="way" ref="-101" role="outer"/>'
                      '<member type="way" ref="-102" role="inner"/><member type="way" ref="-103" role="outer"/>'
                      '<tag k="type" v="multipolygon"/><tag k="building" v="yes"/><tag k="height" v="40 ft"/>'
                      '</relation>'])
    city = load_osm(_osm(tmp_path, body))
    (b,) = city.buildings
    assert b.footprint.geom_type == "MultiPolygon"
    assert b.area == pytest.approx(2500 - 900 + 100, rel=0.02)
    assert b.height == pytest.approx(40 * 0.3048)


def test_merge_without_collisions_keeps_plain_ids(tmp_path):
    n1, i1 = _square_nodes(-1, 0)
    n2, i2 = _square_nodes(-11, 3)
    p1 = _osm(tmp_path, n1 + "\n" + _way(-5, i1 + i1[:1], {"building": "house"}), "one.osm")
    p2 = _osm(tmp_path, n2 + "\n" + _way(-6, i2 + i2[:1], {"building": "house"}), "two.osm")
    city = load_osm([p1, p2], name="pair")
    assert [b.source_id for b in city.buildings] == ["way/-5", "way/-6"]
    assert city.name == "pair" and city.source == f"{p1};{p2}"
    p3 = _osm(tmp_path, n2 + "\n" + _way(-5, i2 + i2[:1], {"building": "house"}), "three.osm")
    assert [b.source_id for b in load_osm([p1, p3]).buildings] == ["one:way/-5", "three:way/-5"]
    with pytest.raises(WorldDataError, match="given twice"):
        load_osm([p1, p1])


def test_custom_mapping_from_toml(tmp_path):
    cfg = tomllib.loads("""
        [mapping]
        min_area_m2 = 150
        level_height_m = 2.5
        classes = { garage = "obstacle", shed = "ignored", "yes" = "medium" }
        ignored_reasons = { shed = "tiny" }
        class_heights = { obstacle = 3.5 }
    """)
    m = TagMapping.from_dict(cfg["mapping"])
    assert m.classify({"building": "garage"}, 200.0) == (BuildingClass.OBSTACLE, 3.5, "class_default", "")
    assert m.classify({"building": "yes", "building:levels": "2"}, 200.0) == (BuildingClass.MEDIUM, 5.0, "levels", "")
    assert m.classify({"building": "house"}, 100.0).ignored_reason == "footprint < 150 m2"
    assert m.classify({"building": "shed"}, 500.0).ignored_reason == "tiny"
    assert m.classify({"building": "house"}, 500.0).cls is BuildingClass.SPARSE  # defaults kept
    assert TagMapping.from_dict(m.to_dict()).to_dict() == m.to_dict()
    xml, ids = _square_nodes(-1, 0)  # 100 m2 < 150: ignored by area under this mapping
    city = load_osm(_osm(tmp_path, xml + _way(-1, ids + ids[:1], {"building": "house"})), mapping=m)
    assert city.buildings[0].ignored_reason == "footprint < 150 m2"
    for bad, msg in [({"min_area": 3}, "unknown key 'min_area'"), ({"classes": {"x": "villa"}}, "unknown building class"),
                     ({"level_height_m": -1}, "level_height_m"), ({"use_ele": "yes"}, "use_ele"),
                     ({"class_heights": {"sparse": "tall"}}, "class_heights")]:
        with pytest.raises(WorldDataError, match=msg):
            TagMapping.from_dict(bad)


def test_classify_feature_rules():
    c = classify_feature({"building": "detached", "height": "12 m", "building:levels": "5"}, 80.0)
    assert c == (BuildingClass.SPARSE, 12.0, "height", "")
    cls, h, rule, reason = classify_feature({"building": "Apartments;retail", "height": "??", "building:levels": "3"}, 80)
    assert (cls, h, rule, reason) == (BuildingClass.DENSE, 9.0, "levels", "")
    assert classify_feature({"building": "yes"}, 29.9) == (BuildingClass.IGNORED, 3.0, "class_default", "footprint < 30 m2")
    assert classify_feature({"building": "garage", "height": "2.5"}, 10.0) == (BuildingClass.IGNORED, 2.5, "height",
                                                                               "garage/shed")
    m = TagMapping()
    assert not m.is_building({"building": "no"}) and not m.is_building({"highway": "x"})
    assert m.is_building({"building": "yes"})
    assert m.base({"ele": "90.5"}, 80.0) == 0.0
    assert TagMapping(use_ele=True).base({"ele": "90.5"}, 80.0) == pytest.approx(10.5)
    assert TagMapping(use_ele=True).base({"ele": "high"}, 80.0) == 0.0


@pytest.mark.parametrize("text, metres", [
    ("12", 12.0), ("12 m", 12.0), ("12.5m", 12.5), (" 7.25 ", 7.25), ("12,5", 12.5), ("12 metres", 12.0),
    ("40 ft", 40 * 0.3048), ("40ft", 40 * 0.3048), ("40'", 40 * 0.3048), ("40'6\"", 40.5 * 0.3048),
    ("10 feet", 3.048), (9, 9.0), (4.5, 4.5),
    ("", None), ("tall", None), ("12 furlongs", None), ("-3", None), ("0", None), ("nan", None), ("inf", None),
    ("1e9", None), ("5000", None), (None, None), (True, None), (float("nan"), None), ("12 m 3", None)])
def test_parse_height(text, metres):
    h = parse_height(text)
    assert h == (None if metres is None else pytest.approx(metres))


def test_parse_height_units_and_levels():
    assert parse_height("40", unit="ft") == pytest.approx(12.192)
    assert parse_height("12 m", unit="ft") == 12.0  # an explicit unit wins
    assert parse_levels("2") == 2 and parse_levels("2.5") == 2.5 and parse_levels(3) == 3
    assert parse_levels("0") is None and parse_levels("many") is None and parse_levels("-1") is None
    assert parse_levels("nan") is None and parse_levels(None) is None
