"""GeoJSON import: crafted FeatureCollections with Portland-style and zoning-style attribute fields."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from collections import Counter
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import pytest
import tomllib

from scmp_sim.world.city import BuildingClass, WorldDataError
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.geojson import load_geojson
from scmp_sim.world.mapping import FieldMapping, TagMapping

REPO = Path(__file__).resolve().parents[1]
PORTLAND = Path(os.environ.get("SCMP_DATA_DIR") or REPO.parent / "shared" / "data") / "portland"
QUARTERS = [PORTLAND / f"1n2e34{q}.osm" for q in "abcd"]
needs_portland = pytest.mark.skipif(
    not all(p.is_file() for p in QUARTERS),
    reason=f"Portland OSM files 1n2e34{{a,b,c,d}}.osm not found in {PORTLAND} (set SCMP_DATA_DIR)")

LON, LAT = -122.55, 45.526
DX, DY = 0.0001283, 0.00009  # ~10 m x 10 m at this latitude
FT = 0.3048


def _deg7(text: str) -> float:
    """A coordinate rounded as libosmium stores it: 1e-7 degree, halves away from zero."""
    return float(Decimal(text).quantize(Decimal("1e-7"), rounding=ROUND_HALF_UP))


def ring(i: float, j: float = 0.0, s: float = 1.0) -> list[list[float]]:
    x0, y0 = LON + i * DX, LAT + j * DY
    r = [[x0, y0], [x0 + s * DX, y0], [x0 + s * DX, y0 + s * DY], [x0, y0 + s * DY]]
    return r + [r[0]]


def feature(props: dict, i: float, s: float = 1.0, fid=None, holes=()) -> dict:
    f = {"type": "Feature", "properties": props,
         "geometry": {"type": "Polygon", "coordinates": [ring(2 * i, 0, s), *holes]}}
    if fid is not None:
        f["id"] = fid
    return f


def write(tmp_path: Path, features: list, name: str = "b.geojson", **extra) -> Path:
    p = tmp_path / name
    p.write_text(json.dumps({"type": "FeatureCollection", **extra, "features": features}))
    return p


PORTLAND_FIELDS = FieldMapping(
    class_field="BLDG_TYPE", id_field="BLDG_ID",
    values={"House": "house", "Duplex": "duplex", "Apartment Complex": "apartments", "Multiplex": "apartments",
            "Condominiums": "apartments", "Garage": "garage", "Commercial General": "commercial",
            "Shed": "ignored"},
    height_fields=("AVG_HEIGHT",), height_unit="ft", levels_fields=("NUM_STORY",), ele_fields=("SURF_ELEV",),
    ele_unit="ft")


def test_portland_style_fields(tmp_path):
    rows = [  # BLDG_TYPE, AVG_HEIGHT (ft), NUM_STORY
        ("House", 15.0, 1), ("house", None, 2), ("Duplex", 0, 2), ("Apartment Complex", 40.0, 3),
        ("Multiplex", None, None), ("Garage", 9.0, 1), ("Commercial General", 20.0, 1), ("Shed", 8.0, 1),
        ("Houseboat", 30.0, 1)]
    feats = [feature({"BLDG_ID": 1000 + k, "BLDG_TYPE": t, "AVG_HEIGHT": h, "NUM_STORY": n, "SURF_ELEV": 300.0}, k)
             for k, (t, h, n) in enumerate(rows)]
    city = load_geojson(write(tmp_path, feats), fields=PORTLAND_FIELDS)
    got = [(b.source_id, b.cls.value, round(b.height, 3), b.height_rule, b.ignored_reason) for b in city.buildings]
    assert got == [
        ("feature/1000", "sparse", round(15 * FT, 3), "height", ""),
        ("feature/1001", "sparse", 6.0, "levels", ""),
        ("feature/1002", "medium", 6.0, "levels", ""),           # AVG_HEIGHT 0: not a height
        ("feature/1003", "dense", round(40 * FT, 3), "height", ""),
        ("feature/1004", "dense", 12.0, "class_default", ""),
        ("feature/1005", "ignored", round(9 * FT, 3), "height", "garage/shed"),
        ("feature/1006", "obstacle", round(20 * FT, 3), "height", ""),
        ("feature/1007", "ignored", round(8 * FT, 3), "height", "BLDG_TYPE=Shed"),
        ("feature/1008", "obstacle", round(30 * FT, 3), "height", ""),
    ]
    assert all(b.area == pytest.approx(100.0, rel=0.02) for b in city.buildings)
    assert all(b.base == 0.0 for b in city.buildings)
    assert city.buildings[0].tags["BLDG_TYPE"] == "House"  # original properties kept
    w = " | ".join(city.warnings)
    assert "1 features with class values not in the mapping, made obstacle: 'Houseboat' (1)" in w
    assert "1 of 9 buildings have no usable height or levels" in w
    # elevation in feet, relative to the frame origin, when asked for
    frame = GeoFrame(lat=LAT, lon=LON, alt=90.0)
    c2 = load_geojson(write(tmp_path, feats), frame=frame, mapping=TagMapping(use_ele=True), fields=PORTLAND_FIELDS)
    assert c2.buildings[0].base == pytest.approx(300 * FT - 90.0, abs=1e-3)
    e, n = c2.buildings[0].footprint.exterior.coords[0]
    assert abs(e) < 0.01 and abs(n) < 0.01  # the first corner is the frame origin


def test_zoning_code_and_roof_height_from_toml(tmp_path):
    cfg = tomllib.loads("""
        [mapping]
        min_area_m2 = 50
        class_heights = { sparse = 5.5 }

        [fields]
        class_field = ["ZONE", "ZONE_ALT"]
        height_fields = ["ROOF_HT"]
        height_unit = "m"
        levels_fields = []
        id_field = "TAXLOT"

        [fields.values]
        R5 = "sparse"
        R7 = "sparse"
        "R2.5" = "medium"
        R1 = "dense"
        RH = "dense"
        CG = "obstacle"
        EX = "obstacle"
        ACC = "ignored"
    """)
    mapping = TagMapping.from_dict(cfg["mapping"])
    fields = FieldMapping.from_dict(cfg["fields"])
    rows = [("R5", 6.1), ("r7", None), ("R2.5", "8.5 m"), ("RH", "60 ft"), ("CG", 9), ("EX", "n/a"),
            ("ACC", 3.0), (None, 4.0)]
    feats = [feature({"ZONE": z, "ROOF_HT": h, "TAXLOT": f"1N2E34-{k}", "building:levels": 9}, k)
             for k, (z, h) in enumerate(rows)]
    feats[-1]["properties"]["ZONE_ALT"] = "R1"
    feats.append(feature({"ZONE": "R5", "ROOF_HT": 5}, 20, s=0.6, fid="tiny"))  # 36 m2 < 50 m2
    city = load_geojson(write(tmp_path, feats, name="zoning.json"), mapping=mapping, fields=fields)
    got = [(b.source_id, b.cls.value, round(b.height, 3), b.height_rule, b.ignored_reason) for b in city.buildings]
    assert got == [
        ("feature/1N2E34-0", "sparse", 6.1, "height", ""),
        ("feature/1N2E34-1", "sparse", 5.5, "class_default", ""),  # levels_fields = []: building:levels unused
        ("feature/1N2E34-2", "medium", 8.5, "height", ""),
        ("feature/1N2E34-3", "dense", round(60 * FT, 3), "height", ""),
        ("feature/1N2E34-4", "obstacle", 9.0, "height", ""),
        ("feature/1N2E34-5", "obstacle", 6.0, "class_default", ""),
        ("feature/1N2E34-6", "ignored", 3.0, "height", "ZONE=ACC"),
        ("feature/1N2E34-7", "dense", 4.0, "height", ""),          # ZONE null: ZONE_ALT used
        ("feature/tiny", "ignored", 5.0, "height", "footprint < 50 m2"),
    ]
    assert any("1 unusable height/levels values ignored (first: feature/1N2E34-5 height='n/a')" in w
               for w in city.warnings)
    with pytest.raises(WorldDataError, match="fields: unknown key 'height_field'"):
        FieldMapping.from_dict({"height_field": "X"})
    with pytest.raises(WorldDataError, match="height_unit"):
        FieldMapping.from_dict({"height_unit": "yards"})


def test_osm_style_properties_and_multipolygon(tmp_path):
    hole = ring(1, 1, 1.0)[::-1]
    f1 = {"type": "Feature", "id": "bldg-1", "properties": {"building": "apartments", "height": "21 m"},
          "geometry": {"type": "MultiPolygon", "coordinates": [[ring(0, 0, 4.0), hole], [ring(10, 0, 2.0)]]}}
    f2 = {"type": "Feature", "properties": {"building": "house", "building:levels": "2"},
          "geometry": {"type": "Polygon", "coordinates": [ring(20, 0, 1.0)]}}
    f3 = {"type": "Feature", "properties": None, "geometry": {"type": "Polygon", "coordinates": [ring(30)]}}
    crs = {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}}
    city = load_geojson(write(tmp_path, [f1, f2, f3], crs=crs))
    a, b, c = city.buildings
    assert (a.source_id, a.cls, a.height, a.height_rule) == ("feature/bldg-1", BuildingClass.DENSE, 21.0, "height")
    assert a.footprint.geom_type == "MultiPolygon"
    assert a.area == pytest.approx(1600 - 100 + 400, rel=0.02)
    assert (b.source_id, b.cls, b.height, b.height_rule) == ("feature/#1", BuildingClass.SPARSE, 6.0, "levels")
    assert (c.source_id, c.cls, c.height_rule) == ("feature/#2", BuildingClass.OBSTACLE, "class_default")
    assert not [w for w in city.warnings if "not in the mapping" in w]


def test_merge_geojson_files(tmp_path):
    p1 = write(tmp_path, [feature({"building": "house"}, 0, fid=1)], name="east.geojson")
    p2 = write(tmp_path, [feature({"building": "house"}, 3, fid=1)], name="west.geojson")
    city = load_geojson([p1, p2])
    assert [b.source_id for b in city.buildings] == ["east:feature/1", "west:feature/1"]
    assert city.name == "east+west"
    p3 = write(tmp_path, [feature({"building": "house"}, k, fid=7) for k in range(3)], name="dup.geojson")
    city = load_geojson(p3)
    assert [b.source_id for b in city.buildings] == ["feature/7", "feature/7~2", "feature/7~3"]
    assert city.warnings[:2] == ("dup.geojson feature/7: id repeated in the file, imported as feature/7~2",
                                 "dup.geojson feature/7: id repeated in the file, imported as feature/7~3")


@needs_portland
def test_same_counts_as_osm(tmp_path):
    """1n2e34b written as GeoJSON (ways and multipolygons, with the OSM tags as properties)
    imports with the same classes, heights and areas as the OSM file itself."""
    from scmp_sim.world.osm import load_osm

    src = QUARTERS[1]
    root = ET.parse(src).getroot()
    # osmium keeps 1e-7 degree (the file has 9 decimals): round alike for an exact comparison
    nodes = {n.get("id"): [_deg7(n.get("lon")), _deg7(n.get("lat"))] for n in root.iter("node")}
    ways = {w.get("id"): ([nodes[nd.get("ref")] for nd in w.iter("nd")], {t.get("k"): t.get("v") for t in w.iter("tag")})
            for w in root.iter("way")}
    feats, used = [], set()
    for r in root.iter("relation"):
        members = [(m.get("ref"), m.get("role")) for m in r.iter("member")]
        used.update(ref for ref, _ in members)
        props = {t.get("k"): t.get("v") for t in r.iter("tag") if t.get("k") != "type"}
        rings = [ways[ref][0] for ref, role in members if role == "outer"]
        rings += [ways[ref][0] for ref, role in members if role == "inner"]
        feats.append({"type": "Feature", "id": f"relation/{r.get('id')}", "properties": props,
                      "geometry": {"type": "Polygon", "coordinates": rings}})
    for wid, (coords, tags) in ways.items():
        if "building" in tags and wid not in used:
            feats.append({"type": "Feature", "id": f"way/{wid}", "properties": tags,
                          "geometry": {"type": "Polygon", "coordinates": [coords]}})
    osm = load_osm(src)
    gj = load_geojson(write(tmp_path, feats), frame=osm.frame)
    assert gj.counts() == osm.counts()
    ref = {b.source_id: b for b in osm.buildings}
    assert Counter(b.height_rule for b in gj.buildings) == Counter(b.height_rule for b in osm.buildings)
    for b in gj.buildings:
        r = ref[b.source_id.removeprefix("feature/")]
        assert b.area == pytest.approx(r.area, rel=1e-6) and b.height == r.height and b.cls is r.cls
