"""Strict TOML: every file the project reads is checked against its schema (scmp_sim/schema.py).

The checker itself on small documents; then every shipped world file, mutated three ways (a key
misspelt, a table misspelt, a value of the wrong type), through the real command line: exit 2,
one line ``scmp-sim: error: <file>: ...`` naming the nearest known name; then params.toml
mutated through load_airframe / load_camera_modes.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from scmp_sim.errors import UserError
from scmp_sim.schema import (ANY_NUMBER, INTEGER, NUMBER, STRING, SchemaError, Table, TableArray, array_of, check,
                             nearest, variants)
from scmp_sim.world.city import WorldDataError

ROOT = Path(__file__).resolve().parents[1]
WORLDS = sorted((ROOT / "worlds").glob("*.toml"))
PARAMS = ROOT / "assets" / "m100" / "params.toml"

DOC = Table({"name": STRING,
             "grid": Table({"shape": array_of(INTEGER), "cell_size": NUMBER}),
             "boxes": TableArray(Table({"height": NUMBER})),
             "classes": Table(values=Table({"h": NUMBER}))})


def _err(doc, schema=DOC, **kw) -> str:
    with pytest.raises(SchemaError) as ei:
        check(doc, schema, **kw)
    msg = str(ei.value)
    assert "\n" not in msg and ei.value.__cause__ is None
    return msg


def test_unknown_key_names_table_known_keys_and_the_nearest():
    assert _err({"grid": {"shpe": [1, 2, 3]}}) == \
        "grid: unknown key 'shpe' (known: cell_size, shape); did you mean shape?"
    assert _err({"nme": "x"}) == "unknown key 'nme' (known: boxes, classes, grid, name); did you mean name?"
    assert _err({"grid": {"colour": 1}}) == "grid: unknown key 'colour' (known: cell_size, shape)"  # nothing near
    assert _err({"boxes": [{"hieght": 3}]}) == \
        "boxes[0]: unknown key 'hieght' (known: height); did you mean height?"
    assert _err({"classes": {"sparse": {"H": 1}}}) == \
        "classes.sparse: unknown key 'H' (known: h); did you mean h?"


def test_unknown_table_is_named_as_a_table():
    assert _err({"gird": {"shape": [1]}}) == \
        "unknown table [gird] (known: boxes, classes, grid, name); did you mean [grid]?"
    assert _err({"grid": {"sub": {"a": 1}}}) == "unknown table [grid.sub] (known in [grid]: cell_size, shape)"
    assert _err({"boxs": [{"height": 1}]}).startswith("unknown table [boxs] ")


def test_wrong_type_names_the_expected_type():
    assert _err({"grid": {"shape": "big"}}) == "grid.shape must be an array of integers, got 'big'"
    assert _err({"grid": {"shape": [1, 2.5]}}) == "grid.shape must be an array of integers, got [1, 2.5]"
    assert _err({"grid": {"cell_size": True}}) == "grid.cell_size must be a finite number, got True"
    assert _err({"grid": {"cell_size": float("nan")}}) == "grid.cell_size must be a finite number, got nan"
    assert _err({"grid": 5}) == "grid must be a table, got 5"
    assert _err({"boxes": {"height": 1}}) == "boxes must be an array of tables ([[boxes]]), got a table"
    assert _err({"classes": {"sparse": 8}}) == "classes.sparse must be a table, got 8"
    assert _err({"name": "x" * 100}, Table({"name": INTEGER})).endswith("...")
    assert array_of(NUMBER, length=3).name == "an array of 3 finite numbers"
    check({"x": float("nan")}, Table({"x": ANY_NUMBER}))   # the reader names the range itself


def test_free_form_tables_take_any_name_but_check_values():
    free = Table({"values": Table(values=STRING)})
    check({"values": {"R5": "sparse", "R2.5": "medium"}}, free)
    assert _err({"values": {"R2": {"5": "medium"}}}, free) == \
        'values.R2 must be a string, got a table (a key with a dot in it must be quoted: "R2.5" = ...)'


def test_required_file_prefix_and_error_class():
    t = Table({"pitch_deg": NUMBER, "hfov_deg": NUMBER}, required=("pitch_deg", "hfov_deg"))
    assert _err({"pitch_deg": 1}, t, where="modes.a") == "modes.a: missing key 'hfov_deg' (required: pitch_deg, hfov_deg)"
    with pytest.raises(WorldDataError, match=r"^w\.toml: grid: unknown key 'x'"):
        check({"grid": {"x": 1}}, DOC, file="w.toml", error=WorldDataError)
    assert issubclass(SchemaError, UserError)
    assert nearest("OBSTACLE_DENSTY", ["obstacle_density", "seed"]) == "obstacle_density"
    assert nearest("zzz", ["obstacle_density"]) is None


def test_variants_name_the_variant_a_key_belongs_to():
    v = variants({"a": Table({"kind": STRING, "x": NUMBER}), "b": Table({"kind": STRING, "y": NUMBER}),
                  "c": Table({"kind": STRING, "y": NUMBER})}, "kind")
    assert _err({"kind": "a", "y": 1}, v["a"], where="source") == \
        "source: unknown key 'y' for kind 'a' (known: kind, x); y is for kind b, c"
    assert _err({"kind": "b", "yy": 1}, v["b"], where="source") == \
        "source: unknown key 'yy' for kind 'b' (known: kind, y); did you mean y?"
    msg = _err({"kind": "b", "z": 1}, v["b"], where="source")
    assert msg == "source: unknown key 'z' for kind 'b' (known: kind, y)"


def test_schemas_cover_every_dataclass_field():
    from scmp_sim.sim.airframe import _TABLES, PARAMS_SCHEMA
    from scmp_sim.world.mapping import FIELD_MAPPING, TAG_MAPPING, FieldMapping, TagMapping

    assert set(TAG_MAPPING.keys) == {f.name for f in dataclasses.fields(TagMapping)}
    assert set(FIELD_MAPPING.keys) == {f.name for f in dataclasses.fields(FieldMapping)}
    for name, cls in _TABLES:
        assert set(PARAMS_SCHEMA.keys[name].keys) == {f.name for f in dataclasses.fields(cls)}
    assert set(PARAMS_SCHEMA.keys) == set(tomllib.loads(PARAMS.read_text()))


def test_world_schema_knows_every_key_the_embedded_defaults_and_shipped_worlds_use():
    from scmp_sim.world.defaults import flight_default_data, grid_default_data
    from scmp_sim.world.scenario import world_schema

    for doc in (grid_default_data(3), flight_default_data(0)):
        check(doc, world_schema("synthetic"))
    for p in WORLDS:
        doc = tomllib.loads(p.read_text())
        check(doc, world_schema(doc.get("source", {}).get("kind", "grid")))


def test_kind_dependent_keys_name_the_kind():
    from scmp_sim.world.scenario import scenario_from_dict

    base = {"grid": {"shape": [5, 5, 2]}}
    for src, needle in [
        ({"kind": "random", "obstacle_densty": 0.9},
         "<t>: source: unknown key 'obstacle_densty' for kind 'random' (known: kind, obstacle_density, "
         "private_density, seed); did you mean obstacle_density?"),
        ({"kind": "synthetic", "obstacle_density": 0.9},
         "source: unknown key 'obstacle_density' for kind 'synthetic' (known: kind, seed, size_m); "
         "obstacle_density is for kind random"),
        ({"kind": "osm", "files": ["a.osm"], "fields": {"class_field": "x"}},
         "unknown table [source.fields] for kind 'osm' (known in [source]: files, kind, mapping); "
         "[source.fields] is for kind geojson"),
        ({"kind": "random", "seed": 1.5}, "source.seed must be an integer, got 1.5"),
    ]:
        with pytest.raises(WorldDataError) as ei:
            scenario_from_dict({**base, "source": src}, "t", "<t>", None)
        assert needle in str(ei.value), str(ei.value)
    with pytest.raises(WorldDataError, match=r"unknown table \[mission\] for kind 'grid' .*; \[mission\] is for kind "
                                             r"random, synthetic, osm, geojson, boxes"):
        scenario_from_dict({**base, "mission": {"t_b": 9}}, "t", "<t>", None)
    with pytest.raises(WorldDataError, match=r"grid: unknown key 'cell_size' for kind 'grid' \(known: goal, "
                                             r"obstacle_boxes, obstacles, shape, start\); cell_size is for kind"):
        scenario_from_dict({"grid": {"shape": [5, 5, 2], "cell_size": 10.0}}, "t", "<t>", None)


def test_grid_file_camera_and_risk_class_tables_are_checked():
    from scmp_sim.world.gridfile import GridFileError, camera_from_table, parse_grid_mission, risk_classes_from_doc

    with pytest.raises(GridFileError, match=r"^g: grid: unknown key 'obstacle' \(known: goal, obstacle_boxes, "
                                            r"obstacles, shape, start\); did you mean obstacles\?$"):
        parse_grid_mission({"grid": {"shape": [3, 3, 3], "obstacle": [[1, 1, 1]]}}, "g")
    with pytest.raises(GridFileError, match=r"^g: unknown table \[sensng\] .*did you mean \[sensing\]\?"):
        parse_grid_mission({"grid": {"shape": [3, 3, 3]}, "sensng": {"view_radius": 2}}, "g")
    with pytest.raises(GridFileError, match=r"regions\[0\]\.known must be true or false, got 'yes'"):
        parse_grid_mission({"grid": {"shape": [3, 3, 3]}, "regions": [{"centre": [1, 1, 1], "known": "yes"}]}, "g")
    with pytest.raises(GridFileError, match=r"camera: unknown key 'nominl' .*did you mean nominal\?"):
        camera_from_table({"modes": [{"name": "a", "ws": 0.5}], "nominl": "a"})
    with pytest.raises(GridFileError, match=r"camera\.modes\[0\]: unknown key 'weight' \(known: name, ws\)"):
        camera_from_table({"modes": [{"name": "a", "weight": 0.5}]})
    with pytest.raises(GridFileError, match=r"risk_classes\.sparse: unknown key 'r_hi' .*did you mean r_high\?"):
        risk_classes_from_doc({"risk_classes": {"sparse": {"r_hi": 3}}})


# -- every shipped world, mutated ----------------------------------------------------------------

_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\"-]+)\s*\]\]?\s*(#.*)?$")
_ENTRY = re.compile(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*)(\s*=\s*)(.+?)\s*$")


def _entries(text: str):
    """(line index, table path, is an array of tables, key, value) of every one-line ``key = value``."""
    path, array = "", False
    counts: dict[str, int] = {}
    for i, line in enumerate(text.splitlines()):
        m = _HEADER.match(line)
        if m:
            array, path = m.group(1) == "[[", m.group(2)
            if array:
                counts[path] = counts.get(path, -1) + 1
                path = f"{path}[{counts[path]}]"
            continue
        m = _ENTRY.match(line)
        if not m:
            continue
        value = m.group(4)
        try:
            v = tomllib.loads(f"x = {value}")["x"]
        except tomllib.TOMLDecodeError:
            continue
        yield i, path, array, m.group(2), v


def _typo(name: str) -> str:
    """The name with its middle character dropped ('obstacle_density' -> 'obstacledensity')."""
    k = len(name) // 2
    return name[:k] + name[k + 1:]


def _mutations(path: Path) -> list[tuple[str, str, str]]:
    """(what, mutated text, regex the error line must match) for a world file."""
    text = path.read_text()
    lines = text.splitlines()
    entries = [e for e in _entries(text) if e[1] and not e[1].endswith(".values")]
    out = []
    # a key misspelt: the first key of a table, 4 characters or more, but the source kind
    i, tbl, _, key, _ = next(e for e in entries if len(e[3]) >= 4 and e[3] != "kind")
    bad = lines.copy()
    bad[i] = bad[i].replace(key, _typo(key), 1)
    out.append((f"key {tbl}.{key}", "\n".join(bad),
                rf"{re.escape(tbl)}: unknown key '{re.escape(_typo(key))}' .*\(known: [^)]*\b{key}\b[^)]*\); "
                rf"did you mean {key}\?$"))
    # a table misspelt: the last [table] header
    j, hdr = [(j, m.group(2)) for j, m in ((j, _HEADER.match(x)) for j, x in enumerate(lines))
              if m and m.group(1) == "["][-1]
    head, _, last = hdr.rpartition(".")
    wrong = (head + "." if head else "") + _typo(last)
    bad = lines.copy()
    bad[j] = bad[j].replace(f"[{hdr}]", f"[{wrong}]", 1)
    out.append((f"table [{hdr}]", "\n".join(bad),
                rf"unknown table \[{re.escape(wrong)}\] .*did you mean \[{re.escape(hdr)}\]\?$"))
    # a wrong type: the last number or array value becomes a string
    i, tbl, _, key, _ = [e for e in entries if isinstance(e[4], (int, float, list)) and not isinstance(e[4], bool)][-1]
    bad = lines.copy()
    m = _ENTRY.match(bad[i])
    bad[i] = f'{m.group(1)}{key}{m.group(3)}"oops"'
    out.append((f"type {tbl}.{key}", "\n".join(bad),
                rf"{re.escape(tbl)}\.{key} must be (a|an) [\w ,\[\]]+, got 'oops'$"))
    return out


def test_every_shipped_world_has_three_mutations():
    assert len(WORLDS) >= 9
    for p in WORLDS:
        kinds = [m[0].split()[0] for m in _mutations(p)]
        assert kinds == ["key", "table", "type"], p


@pytest.mark.parametrize("world", WORLDS, ids=lambda p: p.stem)
def test_mutated_world_file_is_one_line_error(world, tmp_path, capsys):
    from scmp_sim.cli import main

    for k, (what, text, pattern) in enumerate(_mutations(world)):
        p = tmp_path / f"{k}-{world.name}"
        p.write_text(text)
        rc = main(["world", "info", str(p), "--data-dir", str(tmp_path / "no-data")])
        cap = capsys.readouterr()
        lines = cap.err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, (what, cap.out[:300], cap.err)
        line = lines[0]
        assert line.startswith(f"scmp-sim: error: {p}: "), (what, line)
        assert re.search(pattern, line), (what, pattern, line)
        assert "Traceback" not in cap.err and cap.out == ""


def test_mutated_world_file_in_a_real_process(tmp_path):
    world = ROOT / "worlds" / "random-10.toml"
    p = tmp_path / "typo.toml"
    p.write_text(world.read_text().replace("obstacle_density", "obstacle_densty"))
    for cmd in (["world", "info"], ["plan"]):
        r = subprocess.run([sys.executable, "-m", "scmp_sim", *cmd, str(p)], capture_output=True, text=True,
                           cwd=ROOT, timeout=300)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert r.stderr.splitlines() == [
            f"scmp-sim: error: {p}: source: unknown key 'obstacle_densty' for kind 'random' (known: kind, "
            "obstacle_density, private_density, seed); did you mean obstacle_density?"]


# -- params.toml ---------------------------------------------------------------------------------


def _params(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = PARAMS.read_text()
    assert text.count(old) >= 1, old
    p = tmp_path / f"{name}.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def _one_line_error(call, error: type[Exception], prefix: str, pattern: str) -> None:
    """``call()`` raises ``error`` with a one-line message that starts with ``prefix`` (the file)
    and matches ``pattern``."""
    with pytest.raises(error) as ei:
        call()
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(prefix), msg
    assert re.search(pattern, msg), msg


@pytest.mark.parametrize("name, old, new, pattern", [
    ("key", "mass_kg = 2.355", "mas_kg = 2.355",
     r"body: unknown key 'mas_kg' \(known: arm_length_m, .*\); did you mean mass_kg\?"),
    ("table", "[rotor]", "[rotr]", r"unknown table \[rotr\] \(known: aero, body, camera, camera_modes, controller, "
                                   r"gimbal, noise, privacy, rotor, sensing\); did you mean \[rotor\]\?"),
    ("type", "mass_kg = 2.355", 'mass_kg = "2.355"', r"body\.mass_kg must be a finite number, got '2\.355'"),
    ("int", "physics_hz = 240", "physics_hz = 240.5", r"controller\.physics_hz must be an integer, got 240\.5"),
    ("tuple", "mount_offset_m = [0.10, 0.0, -0.10]", "mount_offset_m = [0.10, 0.0]",
     r"gimbal\.mount_offset_m must be an array of 3 finite numbers, got \[0\.1, 0\.0\]"),
    ("modes-table", "[camera_modes.privacy]", "[camera_mode.privacy]",
     r"unknown table \[camera_mode\].*did you mean \[camera_modes\]\?"),
    ("modes-key", "pitch_deg = 30.0", "pitch_dg = 30.0",
     r"camera_modes\.privacy: unknown key 'pitch_dg' \(known: focal_length_mm, pitch_deg, resolution, ws, yaw_deg\); did you mean pitch_deg\?"),
])
def test_params_toml_mutations_through_load_airframe(tmp_path, name, old, new, pattern):
    from scmp_sim.sim.airframe import load_airframe

    p = _params(tmp_path, name, old, new)
    _one_line_error(lambda: load_airframe(p), WorldDataError, f"{p}: ", pattern)


@pytest.mark.parametrize("name, old, new, pattern", [
    ("m-key", "pitch_deg = 30.0", "pitch_dg = 30.0",
     r"camera_modes\.privacy: unknown key 'pitch_dg' \(known: focal_length_mm, pitch_deg, resolution, ws, yaw_deg\); did you mean pitch_deg\?"),
    ("m-type", "pitch_deg = 30.0", 'pitch_deg = "up"', r"camera_modes\.privacy\.pitch_deg must be a finite number, got 'up'"),
    ("m-missing", "resolution = [3840, 2160]\nws = 0.5", "ws = 0.5",
     r"camera_modes\.nominal: missing key 'resolution' \(required: pitch_deg, focal_length_mm, resolution\)"),
    ("m-focal", "focal_length_mm = 3.9", "focal_length_mm = -3.9",
     r"camera_modes\.nominal\.focal_length_mm must be > 0 mm, got -3\.9"),
    ("m-res", "resolution = [416, 234]", "resolution = [416, 0]",
     r"camera_modes\.reduced\.resolution must be \[width, height\] pixels > 0, got \[416, 0\]"),
    ("m-table", "[camera_modes.privacy]", "[camera_mode.privacy]",
     r"unknown table \[camera_mode\].*did you mean \[camera_modes\]\?"),
    ("m-beyond-gimbal", "pitch_deg = -90.0", "pitch_deg = -100.0",
     r"\[camera_modes\.nominal\] pitch_deg = -100 breaks the rule: the gimbal pitches within \[gimbal\] -90\.\.30 deg"),
])
def test_params_toml_mutations_through_load_camera_modes(tmp_path, name, old, new, pattern):
    from scmp_sim.vehicle.camera_modes import CameraModeError, load_camera_modes

    p = _params(tmp_path, name, old, new)
    _one_line_error(lambda: load_camera_modes(p), CameraModeError, f"{p.resolve()}: ", pattern)


@pytest.mark.parametrize("name, old, new, pattern", [
    ("mass", "mass_kg = 2.355", "mass_kg = 0.0", r"\[body\] mass_kg = 0 breaks the rule: must be > 0 kg"),
    ("mtow", "max_takeoff_mass_kg = 3.6", "max_takeoff_mass_kg = 2.0",
     r"\[body\] max_takeoff_mass_kg = 2 breaks the rule: must be >= \[body\] mass_kg \(2\.355 kg\)"),
    ("inertia", "ixx_kg_m2 = 0.155", "ixx_kg_m2 = -0.155",
     r"\[body\] ixx_kg_m2 = -0\.155 breaks the rule: must be > 0"),
    ("box", "centre_size_m = [0.28, 0.28, 0.09]", "centre_size_m = [0.28, 0.0, 0.09]",
     r"\[body\] centre_size_m = \[0\.28, 0\.0, 0\.09\] breaks the rule: every side must be > 0 m"),
    ("arm", "arm_length_m = 0.325", "arm_length_m = 0.5",
     r"\[body\] arm_length_m = 0\.5 breaks the rule: an X quad's arm is half its diagonal wheelbase "
     r"\(\[body\] wheelbase_m / 2 = 0\.325 m\)"),
    ("count", "count = 4", "count = 6", r"\[rotor\] count = 6 breaks the rule: the flight controller mixes an X quad"),
    ("props", "propeller_diameter_m = 0.3302", "propeller_diameter_m = 0.5",
     r"\[rotor\] propeller_diameter_m = 0\.5 breaks the rule: neighbouring propellers must not overlap: less than "
     r"the rotor spacing arm_length_m x sqrt\(2\) = 0\.460 m"),
    ("kf", "thrust_coefficient = 1.84858e-5", "thrust_coefficient = 0.0",
     r"\[rotor\] thrust_coefficient = 0 breaks the rule: must be > 0 N/\(rad/s\)\^2"),
    ("idle", "min_speed_rad_s = 0.0", "min_speed_rad_s = 900.0",
     r"\[rotor\] min_speed_rad_s = 900 breaks the rule: must be >= 0 and below max_speed_rad_s \(838 rad/s\)"),
    ("hover", "thrust_coefficient = 1.84858e-5", "thrust_coefficient = 5e-6",
     r"the airframe cannot hover: the maximum thrust count x thrust_coefficient x max_speed_rad_s\^2 = 4 x 5e-06 x "
     r"838\^2 = 14\.0 N must exceed the weight \[body\] mass_kg x g = 2\.355 x 9\.81 = 23\.1 N"),
    ("lag", "time_constant_up_s = 0.0125", "time_constant_up_s = 0.0", r"\[rotor\] time_constant_up_s = 0 breaks"),
    ("drag", "linear_drag_n_per_m_s = [0.95, 0.95, 1.4]", "linear_drag_n_per_m_s = [0.95, -0.95, 1.4]",
     r"\[aero\] linear_drag_n_per_m_s = .* breaks the rule: drag must be >= 0"),
    ("tilt", "max_tilt_deg = 35.0", "max_tilt_deg = 90.0", r"\[controller\] max_tilt_deg = 90 breaks the rule: must be "
                                                           r"in \(0, 90\) deg"),
    ("hz", "physics_hz = 240", "physics_hz = 0", r"\[controller\] physics_hz = 0 breaks the rule: must be > 0 Hz"),
    ("pitch", "pitch_max_deg = 30.0", "pitch_max_deg = -95.0",
     r"\[gimbal\] pitch_min_deg = -90 breaks the rule: must be below pitch_max_deg \(-95 deg\)"),
    ("zoom", "focal_tele_mm = 13.6", "focal_tele_mm = 2.0",
     r"\[camera\] focal_tele_mm = 2 breaks the rule: must be >= focal_wide_mm \(3\.9 mm\)"),
    ("clip", "far_m = 500.0", "far_m = 0.05",
     r"\[camera\] far_m = 0\.05 breaks the rule: must exceed near_m \(0\.1 m\)"),
    ("sim-res", "sim_resolution = [416, 416]", "sim_resolution = [416, 0]",
     r"\[camera\] sim_resolution = \[416, 0\] breaks the rule: every \[width, height\] must be >= 1 px"),
    ("mode-pitch", "pitch_deg = 30.0", "pitch_deg = 31.0",
     r"\[camera_modes\.privacy\] pitch_deg = 31 breaks the rule: the gimbal pitches within \[gimbal\] -90\.\.30 deg"),
    ("mode-focal", "focal_length_mm = 3.9\nresolution = [416, 234]", "focal_length_mm = 20.0\nresolution = [416, 234]",
     r"\[camera_modes\.reduced\] focal_length_mm = 20 breaks the rule: the lens zooms within \[camera\] 3\.9\.\.13\.6 mm"),
])
def test_params_toml_physical_rules(tmp_path, name, old, new, pattern):
    """A physically impossible params.toml is one line naming the file, the value and the rule
    (issue 24; before, a negative mass was "the airframe cannot hover" and a mode beyond the
    gimbal's stops was accepted)."""
    from scmp_sim.sim.airframe import load_airframe

    p = _params(tmp_path, name, old, new)
    _one_line_error(lambda: load_airframe(p), WorldDataError, f"{p}: ", pattern)


def test_shipped_params_load():
    from scmp_sim.sim.airframe import load_airframe
    from scmp_sim.vehicle.camera_modes import load_camera_modes

    assert load_airframe().body.mass_kg == 2.355
    modes = load_camera_modes()
    assert list(modes) == ["nominal", "reduced", "privacy"]
    # the Z3 at 3.9 mm on a 6.17 mm wide sensor: 76.7 deg horizontal; 4K UHD: 2427 px focal length,
    # so observe (62.5 px/m) reaches 38.8 m (the "about 40 m on its wide end")
    assert abs(modes["nominal"].hfov_deg - 76.70) < 0.05
    assert abs(modes["nominal"].focal_px / 62.5 - 38.8) < 0.1
    assert modes["privacy"].pitch_deg - modes["privacy"].vfov_deg / 2 > 0   # no ground in view


@pytest.mark.parametrize("name, old, new, pattern", [
    ("order", "dori_px_per_m = [25.0, 62.5, 125.0, 250.0]", "dori_px_per_m = [25.0, 125.0, 62.5, 250.0]",
     r"\[privacy\]: dori_px_per_m must increase from detect to identify, got \[25\.0, 125\.0, 62\.5, 250\.0\]"),
    ("length", "dori_weights = [0.1, 0.2, 0.3, 0.4]", "dori_weights = [0.1, 0.2, 0.3]",
     r"dori_levels, dori_px_per_m and dori_weights must have the same length \(> 0\), got 4, 4, 3"),
    ("negative", "dori_weights = [0.1, 0.2, 0.3, 0.4]", "dori_weights = [0.1, -0.2, 0.3, 0.4]",
     r"dori_weights must be >= 0"),
    ("key", "yard_m = 10.0", "yard = 10.0", r"privacy: unknown key 'yard' .*did you mean yard_m\?"),
])
def test_params_toml_privacy_table_errors(tmp_path, name, old, new, pattern):
    """The camera risk model's constants: thresholds out of order, lengths that differ, negative
    weights, misspelt keys: one line naming the file and what is wrong."""
    from scmp_sim.vehicle.camera_modes import CameraModeError, load_privacy

    p = _params(tmp_path, name, old, new)
    _one_line_error(lambda: load_privacy(p), CameraModeError, f"{p.resolve()}", pattern)


def test_world_risk_table_errors(tmp_path):
    """A world's [risk] table: an unknown model, a misspelt key and thresholds out of order are
    one-line errors through the CLI (exit 2, no traceback)."""
    import subprocess
    import sys

    base = (Path(__file__).resolve().parents[1] / "worlds" / "synthetic-50.toml").read_text()
    cases = [('[risk]\nmodel = "camra"\n', "risk.model 'camra' is not one of sphere, camera"),
             ('[risk]\nmodel = "camera"\nyard = 5\n', "did you mean yard_m?"),
             ('[risk]\nmodel = "camera"\ndori_px_per_m = [1.0, 3.0, 2.0, 4.0]\n', "dori_px_per_m must increase")]
    for i, (table, want) in enumerate(cases):
        w = tmp_path / f"w{i}.toml"
        w.write_text(base + "\n" + table)
        r = subprocess.run([sys.executable, "-m", "scmp_sim", "world", "info", str(w)], capture_output=True, text=True)
        assert r.returncode == 2, (r.returncode, r.stderr)
        err = r.stderr.strip()
        assert "Traceback" not in err and len(err.splitlines()) == 1 and want in err, err
