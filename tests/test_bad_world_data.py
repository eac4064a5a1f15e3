"""Bad world data (tests/data/bad, written by its generate.py): one-line errors naming the file,
one-line warnings naming file and feature, and partly broken files still import their good buildings."""

from __future__ import annotations

import re
from pathlib import Path

import osmium
import pytest

from scmp_sim.world.city import BuildingClass, WorldDataError
from scmp_sim.world.geojson import load_geojson
from scmp_sim.world.osm import load_osm

BAD = Path(__file__).parent / "data" / "bad"
_FEATURE_LINE = re.compile(r"^ (way|relation|feature)/\S+: ")


def _load(path: Path):
    return load_geojson(path) if path.suffix in (".geojson", ".json") else load_osm(path)


# file -> what the one-line WorldDataError must say
ERRORS = {
    "truncated.osm": r"not valid OSM XML \(truncated\?\): XML parsing error at line \d+",
    "empty.osm": "empty file",
    "garbage.osm": "not valid OSM XML",
    "garbage.pbf": "not valid OSM PBF",
    "not_osm.osm": "not an OSM file: Unknown top-level element: kml",
    "json_named.osm": "not valid OSM XML",
    "nan_coord.osm": r"bad coordinate in node -99 \(line \d+\): wrong format for coordinate: 'nan'",
    "no_buildings.osm": r"no buildings \(6 nodes, 2 ways, 0 relations, none tagged building=\*\)",
    "all_bad.osm": r"no buildings \(2 building features, all skipped; first: way/-1: unclosed ring",
    "empty.geojson": "empty file",
    "not_json.geojson": r"not JSON \(Expecting value at line 1 column 1\)",
    "truncated.geojson": "not JSON",
    "array.geojson": r"not a GeoJSON FeatureCollection \(top level is a JSON array\)",
    "single_feature.geojson": r"not a GeoJSON FeatureCollection \(type 'Feature'\)",
    "features_not_list.geojson": "'features' is object, not a list",
    "projected_crs.geojson": "EPSG::2913.* is not WGS84 lon/lat; reproject",
    "empty_collection.geojson": r"no buildings \(empty FeatureCollection\)",
}

# file -> (buildings imported, warning fragments: each must be in its own warning line)
PARTIAL = {
    "unclosed_ring.osm": (2, ["way/-77: unclosed ring (4 nodes, first -9, last -12) (skipped)"]),
    "self_intersection.osm": (2, ["way/-20: outer ring: invalid ring repaired with make_valid (Self-intersection)"]),
    "missing_nodes.osm": (1, ["way/-30: missing node -5000 (skipped)"]),
    "degenerate.osm": (1, ["way/-40: degenerate ring (3 nodes) (skipped)", "way/-41: outer ring: degenerate ring (zero area) (skipped)"]),
    "huge_coords.osm": (1, ["way/-50: node -900 has an invalid location (lon -122.55, lat 95) and 1 more (skipped)"]),
    "bad_relations.osm": (1, ["relation/-60: missing member way/-61 and 1 more (skipped)",
                              "relation/-70: unclosed ring (open ends at nodes -5 and -7) (skipped)"]),
    "garbage_heights.osm": (3, ["3 unusable height/levels values ignored (first: way/-10 height='tall')",
                                "2 of 3 buildings have no usable height or levels; class default heights used"]),
    "missing_heights.osm": (3, ["3 of 3 buildings have no usable height or levels; class default heights used"]),
    "wrong_types.geojson": (2, ["feature/#1: not a JSON object (string) (skipped)",
                                "feature/3: properties is a JSON array, not an object (skipped)",
                                "feature/4: geometry is not an object (str) (skipped)",
                                "feature/5: polygon outer ring: malformed position",
                                "feature/6: polygon: expected a non-empty list of rings (skipped)",
                                "1 unusable height/levels values ignored (first: feature/7 height='[1, 2]')",
                                "1 of 2 buildings have no usable height or levels"]),
    "non_polygon.geojson": (1, ["feature/pt: geometry type 'Point' is not Polygon or MultiPolygon (skipped)",
                                "feature/line: geometry type 'LineString'",
                                "feature/gc: geometry type 'GeometryCollection'"]),
    "missing_geometry.geojson": (1, ["feature/2: no geometry (skipped)", "feature/3: no geometry (skipped)"]),
    "nan_coords.geojson": (1, ["feature/nan-one: polygon outer ring: non-finite coordinate (skipped)"]),
    "huge_coords.geojson": (1, ["feature/2: polygon outer ring: coordinate (1e+10, 45) outside lon/lat range",
                                "feature/3: polygon outer ring: coordinate (-122.5, 1e+300) outside lon/lat range"]),
    "unclosed.geojson": (1, ["feature/2: polygon outer ring: unclosed ring (first and last positions differ)",
                             "feature/3: polygon outer ring: degenerate ring (3 positions, need 4)"]),
    "self_intersection.geojson": (2, ["feature/bowtie: outer ring: invalid ring repaired with make_valid"]),
    "missing_heights.geojson": (3, ["1 unusable height/levels values ignored (first: feature/3 building:levels='0')",
                                    "3 of 3 buildings have no usable height or levels; class default heights used"]),
}


def test_every_file_is_covered():
    # *.toml are world files (start/goal inside a building), tested in tests/test_world_cli.py
    files = {p.name for p in BAD.iterdir() if p.suffix not in (".py", ".toml") and p.name != "README.md"}
    assert files == set(ERRORS) | set(PARTIAL)
    assert len(files) >= 15


@pytest.mark.parametrize("name", sorted(ERRORS))
def test_unreadable_file_gives_one_line_error(name):
    with pytest.raises(WorldDataError) as ei:
        _load(BAD / name)
    msg = str(ei.value)
    assert "\n" not in msg and name in msg, msg
    assert msg.startswith(str(BAD / name) + ": "), msg
    assert re.search(ERRORS[name], msg), msg
    # raised 'from None' (or fresh): nothing of the parser's own traceback is attached
    assert ei.value.__cause__ is None and (ei.value.__suppress_context__ or ei.value.__context__ is None)
    assert "Traceback" not in msg and "osmium" not in msg.lower()


@pytest.mark.parametrize("name", sorted(PARTIAL))
def test_partly_broken_file_imports_its_good_buildings(name):
    n, fragments = PARTIAL[name]
    city = _load(BAD / name)
    assert len(city.buildings) == n, city.warnings
    assert len(city.warnings) == len(fragments), city.warnings
    for w in city.warnings:  # '<file> <kind>/<id>: ...' for a feature, '<file>: ...' for a summary
        assert "\n" not in w and (w.startswith(name + ": ") or _FEATURE_LINE.match(w[len(name):])), w
    for frag in fragments:
        assert sum(frag in w for w in city.warnings) == 1, (frag, city.warnings)
        if _FEATURE_LINE.match(" " + frag):
            assert any(w.startswith(f"{name} {frag}") for w in city.warnings), (frag, city.warnings)


def test_repaired_bowtie_keeps_both_triangles():
    city = load_osm(BAD / "self_intersection.osm")
    b = {x.source_id: x for x in city.buildings}["way/-20"]
    assert b.footprint.geom_type == "MultiPolygon" and b.footprint.is_valid
    assert b.area == pytest.approx(50.0, rel=0.02)
    assert b.cls is BuildingClass.SPARSE  # 50 m2 in total: above the 30 m2 rule


@pytest.mark.parametrize("name", ["missing_heights.osm", "missing_heights.geojson"])
def test_missing_heights_everywhere_use_class_defaults(name):
    city = _load(BAD / name)
    assert {b.height_rule for b in city.buildings} == {"class_default"}
    assert sorted((b.cls.value, b.height) for b in city.buildings) == [
        ("dense", 12.0), ("obstacle", 6.0), ("sparse", 4.6)]


def test_garbage_heights_fall_through_to_the_next_rule():
    city = load_osm(BAD / "garbage_heights.osm")
    got = {b.source_id: (b.height_rule, b.height) for b in city.buildings}
    assert got == {"way/-10": ("levels", 6.0), "way/-11": ("class_default", 4.6), "way/-12": ("class_default", 4.6)}


def test_more_unreadable_inputs(tmp_path):
    def err(path, match):
        with pytest.raises(WorldDataError, match=match) as ei:
            _load(path) if not isinstance(path, list) else load_osm(path)
        assert "\n" not in str(ei.value)
        return str(ei.value)

    err(tmp_path / "nowhere.osm", "nowhere.osm: no such file")
    err(tmp_path / "nowhere.geojson", "nowhere.geojson: no such file")
    (tmp_path / "dir.osm").mkdir()
    err(tmp_path / "dir.osm", "dir.osm: is a directory")
    # a truncated PBF written from a good file
    pbf = tmp_path / "cut.osm.pbf"
    writer = osmium.SimpleWriter(str(pbf))

    class Copy(osmium.SimpleHandler):
        def node(self, n):
            writer.add_node(n)

        def way(self, w):
            writer.add_way(w)

    Copy().apply_file(str(BAD / "missing_heights.osm"))
    writer.close()
    assert len(load_osm(pbf).buildings) == 3
    data = pbf.read_bytes()
    pbf.write_bytes(data[: len(data) - 20])
    err(pbf, "cut.osm.pbf: not valid OSM PBF")
    # latin-1 bytes in a GeoJSON file
    lat1 = tmp_path / "latin1.geojson"
    lat1.write_bytes('{"type": "FeatureCollection", "features": [], "name": "Café"}'.encode("latin-1"))
    err(lat1, r"latin1.geojson: not JSON \(not UTF-8")
    # one empty file among good ones: the whole call fails on it, naming it
    err([BAD / "missing_heights.osm", BAD / "empty.osm"], "empty.osm: empty file")


def test_merge_with_an_empty_file_warns_and_keeps_the_rest():
    city = load_osm([BAD / "missing_heights.osm", BAD / "no_buildings.osm"])
    assert len(city.buildings) == 3
    assert any(w.startswith("no_buildings.osm: no buildings") for w in city.warnings)
    with pytest.raises(WorldDataError, match="no buildings in any file"):
        load_osm([BAD / "no_buildings.osm", BAD / "all_bad.osm"])
