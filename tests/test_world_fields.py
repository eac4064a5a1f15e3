"""GeoJSON worlds with their own property schema: ``[source.fields]`` of a world file carries a
FieldMapping to the importer (worlds/assessor-example.toml over an assessor-style export).

The export is written here (:func:`write_assessor_data`; run this file as a script, ``python
tests/test_world_fields.py DATA_DIR``, to try the example world by hand): zoning codes instead of
OSM building tags, ``number_of_stories``, ``average_roof_height`` in feet, MultiPolygon footprints
(a main building and an accessory part), one feature with a zoning code the world does not map,
one without a zoning code, a 20 m2 shed, and one non-building "Region" feature (the district's
outline polygon, ``feature_type = "Region"``, named in the world's ``[source.fields.skip]``) that must be skipped with a
warning. Every expected class and height is stated per feature in :data:`ROWS`.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT / "worlds" / "assessor-example.toml"
DATA_FILE = "assessor/gateway-assessor.geojson"
LAT, LON = 45.529, -122.553   # the world file's [frame]
FT = 0.3048
LEVEL_M = 3.2                 # the world file's source.mapping.level_height_m
DEFAULT_H = {"sparse": 4.6, "medium": 7.0, "dense": 12.0, "obstacle": 6.0, "ignored": 3.0}

# property_id, zoning, number_of_stories, average_roof_height (ft), east, north (m, centre of the
# main part), expected class; heights follow from the rules: roof height (ft) -> stories x 3.2 m
# -> class default.
ROWS = [
    ("R1001", "R5", 1, 14.5, -80, -80, "sparse"),
    ("R1002", "R5", 2, None, -40, -80, "sparse"),
    ("R1003", "R7", None, None, 0, -80, "sparse"),
    ("R1004", "r7", "2", 21.0, 40, -80, "sparse"),       # lower-case code, storeys as text
    ("R1005", "R2.5", 2, 24.0, 80, -80, "medium"),
    ("R1006", "R2.5", None, None, -80, -40, "medium"),
    ("R1007", "R2.5", 3, None, -40, -40, "medium"),
    ("R1008", "R1", 4, 44.0, 0, -40, "dense"),
    ("R1009", "R1", 3, None, 40, -40, "dense"),
    ("R1010", "RH", 8, 92.5, 80, -40, "dense"),
    ("R1011", "RH", None, None, -80, 0, "dense"),
    ("R1012", "CS", 2, 26.0, -40, 0, "obstacle"),
    ("R1013", "CS", 1, None, 0, 0, "obstacle"),
    ("R1014", "CX", 5, 61.0, 40, 0, "obstacle"),
    ("R1015", "CX", None, None, 80, 0, "obstacle"),
    ("R1016", "OS", 1, 12.0, -80, 40, "ignored"),        # open space: a park shelter
    ("R1017", "IG1", 2, 30.0, -40, 40, "obstacle"),      # not in the world's table: obstacle, warned
    ("R1018", None, 1, None, 0, 40, "obstacle"),         # no zoning code: default building value
    ("R1019", "R5", 2, 18.0, 40, 40, "sparse"),
    ("R1020", "RH", 12, None, 80, 40, "dense"),
]
#: A 4 m x 5 m shed: under the 30 m2 rule whatever its zoning.
SHED = ("R1021", "R5", 1, 9.0, -80, 80, "ignored")
REGION_ID = "region-gateway"


def _expected(row) -> tuple[str, str, float, str, str]:
    """(source id, class, height m, height rule, ignored reason) the import must give a row."""
    pid, _, stories, roof, _, _, cls = row
    if roof is not None:
        h, rule = round(roof * FT, 3), "height"
    elif stories is not None:
        h, rule = float(stories) * LEVEL_M, "levels"
    else:
        h, rule = DEFAULT_H[cls], "class_default"
    reason = {"R1016": "zoning=OS", SHED[0]: "footprint < 30 m2"}.get(pid, "")
    return f"feature/{pid}", cls, h, rule, reason


def _ring(frame, e0, n0, w, d) -> list[list[float]]:
    es = [e0, e0 + w, e0 + w, e0, e0]
    ns = [n0, n0, n0 + d, n0 + d, n0]
    lon, lat = frame.to_lonlat(es, ns)
    return [[round(float(x), 8), round(float(y), 8)] for x, y in zip(lon, lat)]


def assessor_features() -> list[dict]:
    """The export's features: every row of :data:`ROWS` as a MultiPolygon (a 16 m x 12 m main part
    over four cell centres and a 4 m x 5 m accessory part 3 m east of it), the shed, and the
    Region feature."""
    from scmp_sim.world.geo import GeoFrame

    frame = GeoFrame(LAT, LON)
    feats = []
    for pid, zone, stories, roof, e, n, _ in ROWS:
        parts = [[_ring(frame, e - 8, n - 6, 16, 12)], [_ring(frame, e + 11, n - 6, 4, 5)]]
        feats.append({"type": "Feature",
                      "properties": {"property_id": pid, "zoning": zone, "number_of_stories": stories,
                                     "average_roof_height": roof, "year_built": 1950 + len(feats),
                                     "land_use": "assessed"},
                      "geometry": {"type": "MultiPolygon", "coordinates": parts}})
    pid, zone, stories, roof, e, n, _ = SHED
    feats.append({"type": "Feature",
                  "properties": {"property_id": pid, "zoning": zone, "number_of_stories": stories,
                                 "average_roof_height": roof},
                  "geometry": {"type": "MultiPolygon", "coordinates": [[_ring(frame, e, n, 4, 5)]]}})
    outline = _ring(frame, -110, -110, 220, 220)
    label = [round(float(v), 8) for v in frame.to_lonlat(0.0, 0.0)]
    feats.append({"type": "Feature", "id": REGION_ID,
                  "properties": {"feature_type": "Region", "name": "Gateway", "zoning": None,
                                 "label_point": label},
                  "geometry": {"type": "Polygon", "coordinates": [outline]}})
    return feats


def write_assessor_data(data_dir: Path) -> Path:
    """Write the export to ``data_dir/assessor/gateway-assessor.geojson`` (what the world names)."""
    p = Path(data_dir) / DATA_FILE
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps({"type": "FeatureCollection", "name": "gateway_assessor",
                             "features": assessor_features()}, indent=1))
    return p


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("assessor-data")
    write_assessor_data(d)
    return d


def test_classes_and_heights_come_out_as_mapped(data):
    from scmp_sim.world.scenario import load_scenario

    sc = load_scenario("assessor-example", data)
    got = [(b.source_id, b.cls.value, round(b.height, 3), b.height_rule, b.ignored_reason) for b in sc.city.buildings]
    want = [_expected(r) for r in ROWS + [SHED]]
    assert got == [(s, c, round(h, 3), rule, why) for s, c, h, rule, why in want]
    # footprints are the MultiPolygons' two parts: 192 + 20 m2
    areas = {b.source_id: b.area for b in sc.city.buildings}
    assert areas["feature/R1001"] == pytest.approx(212.0, rel=0.01) and areas["feature/R1021"] == pytest.approx(20.0, rel=0.02)
    assert sc.city.buildings[0].footprint.geom_type == "MultiPolygon"
    # the Region feature is skipped, with one warning line naming it; the unmapped code is counted
    region = [w for w in sc.warnings if REGION_ID in w]
    assert region == [f"gateway-assessor.geojson feature/{REGION_ID}: feature_type = 'Region': not a building "
                      "(fields.skip) (skipped)"]
    assert any("1 features with class values not in the mapping, made obstacle: 'IG1' (1)" in w for w in sc.warnings)
    # residential cells become private regions of their class
    st = sc.grid.stats()["cells_per_class"]
    assert st["sparse"] > 0 and st["medium"] > 0 and st["dense"] > 0 and st["obstacle"] > 0
    assert sc.mission.world.n_regions == st["sparse"] + st["medium"] + st["dense"]
    assert sc.grid.stats()["buildings_in_grid"] == len(sc.city.modelled())


def _info_table(stdout: str) -> dict[str, tuple[int, float, float]]:
    """class -> (buildings, median h, max h) from `world info`'s class table."""
    out = {}
    for line in stdout.splitlines():
        m = re.match(r"^  (sparse|medium|dense|obstacle|ignored)\s+(\d+)(?:\s+([\d.]+)\s+([\d.]+)\s+\d+)?$", line)
        if m:
            out[m.group(1)] = (int(m.group(2)), float(m.group(3) or 0), float(m.group(4) or 0))
    return out


def test_world_info_cli_reports_the_mapped_classes_and_heights(data):
    import numpy as np

    r = subprocess.run([sys.executable, "-m", "scmp_sim", "world", "info", "assessor-example", "--data-dir",
                        str(data)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    table = _info_table(r.stdout)
    want = [_expected(x) for x in ROWS + [SHED]]
    for cls in DEFAULT_H:
        hs = [h for _, c, h, _, _ in want if c == cls]
        assert table[cls] == (len(hs), round(float(np.median(hs)), 1), round(max(hs), 1)), (cls, r.stdout)
    rules = {}
    for _, c, _, rule, _ in want:
        if c != "ignored":
            rules[rule] = rules.get(rule, 0) + 1
    assert "  heights from: " + ", ".join(f"{k} {v}" for k, v in sorted(rules.items())) in r.stdout
    assert "  ignored: footprint < 30 m2 1, zoning=OS 1" in r.stdout
    assert f"feature/{REGION_ID}" in r.stdout and "22 buildings" not in r.stdout and "21 buildings" in r.stdout


def _world_copy(tmp_path: Path, old: str, new: str) -> Path:
    text = WORLD.read_text()
    assert old in text
    p = tmp_path / "w.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old, new, needle", [
    ('height_unit = "ft"', 'height_units = "ft"',
     "source.fields: unknown key 'height_units' (known: class_field, default_value, ele_fields, ele_unit, "
     "height_fields, height_unit, id_field, levels_fields, skip, values); did you mean height_unit?"),
    ('levels_fields = ["number_of_stories"]', 'levels_fields = "number_of_stories"\nstories = 3',
     "source.fields: unknown key 'stories'"),
    ('height_unit = "ft"', 'height_unit = 3', "source.fields.height_unit must be a string, got 3"),
    ('height_unit = "ft"', 'height_unit = "yards"', "source.fields.height_unit: expected 'm' or 'ft', got 'yards'"),
    ('"R2.5" = "medium"', 'R2.5 = "medium"',
     'source.fields.values.R2 must be a string, got a table (a key with a dot in it must be quoted: "R2.5" = ...)'),
    ('\n[source.fields.values]', '\n[source.fields.value]',
     "unknown table [source.fields.value] (known in [source.fields]: class_field, default_value, "),
    ('\n[source.fields]\n', '\n[source.field]\n', "unknown table [source.field] for kind 'geojson' (known in "
                                                 "[source]: fields, files, kind, mapping); did you mean [source.fields]?"),
    ('kind = "geojson"', 'kind = "osm"', "unknown table [source.fields] for kind 'osm' (known in [source]: files, "
                                         "kind, mapping); [source.fields] is for kind geojson"),
    ('level_height_m = 3.2', 'level_heigth_m = 3.2', "source.mapping: unknown key 'level_heigth_m'"),
    ('level_height_m = 3.2', 'level_height_m = -3.2', "source.mapping.level_height_m: expected a number > 0"),
])
def test_bad_fields_table_is_one_line(tmp_path, data, capsys, old, new, needle):
    from scmp_sim.cli import main

    p = _world_copy(tmp_path, old, new)
    assert main(["world", "info", str(p), "--data-dir", str(data)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"scmp-sim: error: {p}: "), err
    assert needle in err[0], err[0]


def test_fields_table_reaches_the_importer(tmp_path, data):
    """Without [source.fields] the same export imports with the default field names: no class
    field, so every building is an obstacle of default height (what a world file gave before)."""
    from scmp_sim.world.scenario import load_scenario

    text = WORLD.read_text()
    head, _, rest = text.partition("\n[source.fields]\n")
    p = tmp_path / "plain.toml"
    p.write_text(head + "\n" + rest[rest.index("[source.mapping]"):])
    sc = load_scenario(p, data)
    assert {b.cls.value for b in sc.city.buildings} == {"obstacle", "ignored"}
    assert {b.height_rule for b in sc.city.modelled()} == {"class_default"}


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/test_world_fields.py DATA_DIR   (writes DATA_DIR/" + DATA_FILE + ")")
    print(write_assessor_data(Path(sys.argv[1])))


def test_skip_names_the_features_that_are_not_buildings(data):
    # the same export through load_geojson with and without the world's skip table: without it the
    # district outline is imported as one huge building; with it, it is skipped and named
    from scmp_sim.world.geojson import load_geojson
    from scmp_sim.world.mapping import FieldMapping

    path = data / DATA_FILE
    base = dict(class_field="zoning", id_field="property_id")
    kept = load_geojson([path], fields=FieldMapping(**base))
    skipped = load_geojson([path], fields=FieldMapping(**base, skip={"feature_type": ["region", "parcel"]}))
    assert len(kept.buildings) == len(skipped.buildings) + 1
    assert any(b.source_id == f"feature/{REGION_ID}" for b in kept.buildings)
    assert not any(b.source_id == f"feature/{REGION_ID}" for b in skipped.buildings)
    assert any(f"feature/{REGION_ID}: feature_type = 'Region': not a building" in w for w in skipped.warnings)
