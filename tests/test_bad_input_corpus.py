"""A bad-input corpus (issue 24): malformed worlds, maps (OSM / GeoJSON), grids, parameter files
(params.toml), evaluation profiles, detector weights and command lines, each run through the
command line as a user runs it.

Every case must end with exit code 2 and exactly one line on stderr, ``... error: ...``, holding
the case's distinctive substrings (what is wrong and, where the program can know it, what to do),
with no traceback, and must leave nothing behind: the listing of the working directory, the data
directory and the cache directory is the same after the command as before (no ``--out`` folder,
no output file, no cache entry). Cases run in-process through :func:`scmp_sim.cli.main` (what
``python -m scmp_sim`` calls) with the file descriptors captured, so what native code prints
(OpenCV's log, ...) counts too; ``assets/m100/build_m100.py``, a script with its own command line,
runs as a subprocess. The only line left out of the count is PyBullet's import banner (``pybullet
build time: ...``, printed by its C extension when the simulator's modules load, not by us).

Kept fast: every case fails before heavy work (no flight, no training, no camera-model stencils);
the slowest wait one second for a MAVLink heartbeat that never comes. Beside it:
tests/test_bad_input.py (the planner's inputs), test_bad_world_data.py (the importers, in the
library), test_schema.py (every schema), test_cli.py and test_run_cli.py (their own CLI cases).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from scmp_sim.cli import main

ROOT = Path(__file__).resolve().parents[1]
BAD = ROOT / "tests" / "data" / "bad"
PARAMS = ROOT / "assets" / "m100" / "params.toml"
PORTLAND = Path(os.environ.get("SCMP_DATA_DIR", ROOT.parent / "shared" / "data"))
HAS_PORTLAND = (PORTLAND / "portland" / "1n2e34c.osm").is_file()
BANNER = "pybullet build time"

#: A boxes world with one house, flyable as it is (the cases below break one thing each).
BOX = """name = "box"
[source]
kind = "boxes"
[[source.boxes]]
min = [20.0, 20.0]
max = [30.0, 30.0]
height = 9.0
class = "sparse"
[grid]
cell_size = 10.0
shape = [5, 5, 2]
origin = [0.0, 0.0]
start = [0, 0, 1]
goal = [4, 4, 1]
"""
#: The start cell (0, 0, 0) partly covered by an obstacle: 45 m2 of its 100 m2, not its centre.
PARTLY = BOX.replace("start = [0, 0, 1]", "start = [0, 0, 0]") + """[[source.boxes]]
min = [0.0, 0.0]
max = [4.5, 10.0]
height = 9.0
class = "obstacle"
"""
#: A GeoJSON world over the file data/houses.geojson (written by the case that uses it).
GEOJSON = """name = "houses"
[source]
kind = "geojson"
files = ["houses.geojson"]
[grid]
cell_size = 10.0
shape = [6, 6, 2]
start = [0, 0, 1]
goal = [5, 5, 1]
"""
#: A grid world (cell by cell).
GRID = """[grid]
shape = [3, 3, 3]
start = [0, 0, 0]
goal = [2, 2, 2]
"""


def _square(lon: float, lat: float, d: float = 1.5e-4) -> list:
    """A closed lon/lat ring, about 12 m x 17 m at Portland's latitude."""
    return [[[lon, lat], [lon + d, lat], [lon + d, lat + d], [lon, lat + d], [lon, lat]]]


def houses(*extra: dict) -> str:
    """A GeoJSON FeatureCollection of two houses (and ``extra`` features)."""
    feats = [{"type": "Feature", "id": f"h{k}", "properties": {"building": "house", "height": 5},
              "geometry": {"type": "Polygon", "coordinates": _square(-122.55 + 3e-4 * k, 45.526)}} for k in (0, 1)]
    return json.dumps({"type": "FeatureCollection", "features": feats + list(extra)})


POINT = {"type": "Feature", "id": "label", "properties": {"name": "a label"},
         "geometry": {"type": "Point", "coordinates": [-122.5499, 45.5262]}}


def params(old: str, new: str) -> str:
    """The shipped params.toml with ``old`` replaced by ``new`` (once)."""
    text = PARAMS.read_text()
    assert old in text, old
    return text.replace(old, new, 1)


@dataclass
class Case:
    """One bad input: ``argv`` of ``scmp-sim`` (``{data}``, ``{port}``: the data directory and a
    free UDP port), ``files`` written into the working directory first (str: text, bytes: raw,
    None: a directory; a name under ``data/`` is in the data directory), the substrings the one
    error line must hold, and extra environment (None: unset)."""

    id: str
    argv: list[str]
    needles: list[str]
    files: dict[str, str | bytes | None] = field(default_factory=dict)
    env: dict[str, str | None] = field(default_factory=dict)
    script: bool = False              # argv runs a script of the repository in a subprocess
    needs_portland: bool = False


def _png() -> bytes:
    import cv2   # opencv: heavy, only for the image cases

    ok, buf = cv2.imencode(".png", np.zeros((32, 32, 3), np.uint8))
    return buf.tobytes()


def _plain_checkpoint() -> bytes:
    import io

    import torch   # torch: heavy, only for the weights cases

    buf = io.BytesIO()
    torch.save({"state_dict": {"w": torch.zeros(2)}}, buf)
    return buf.getvalue()


CASES = [
    # --- worlds: endpoints ----------------------------------------------------------------------
    Case("world-start-partly-covered", ["plan", "w.toml"],
         ["w.toml: start (0, 0, 0) is not free: building box/1 (obstacle, 9.0 m) covers 45 m2 (45 %) of the 100 m2 "
          "cell but not its centre", "flight-clearance rule", "nearest free cell (0, 1, 0) on the same layer: "
          "set grid.start = [0, 1, 0]"], {"w.toml": PARTLY}),
    Case("world-goal-in-building", ["plan", "w.toml"],
         ["goal (2, 2, 0) is inside building box/0 (sparse, 9.0 m): its footprint covers the cell's centre (100 of",
          "nearest free cell (1, 2, 0) on the same layer: set grid.goal = [1, 2, 0]"],
         {"w.toml": BOX.replace("goal = [4, 4, 1]", "goal = [2, 2, 0]")}),
    Case("world-portland-start-partly-covered",
         ["plan", str(BAD / "portland_start_partly_covered.toml"), "--data-dir", str(PORTLAND)],
         ["start (0, 0, 0) is not free: building way/-3941 (obstacle, 9.0 m) covers 45 m2 (45 %) of the 100 m2 cell "
          "but not its centre", "flight-clearance rule", "set grid.start = [2, 0, 0]"], needs_portland=True),
    Case("world-grid-start-listed-obstacle", ["plan", "g.toml"],
         ["start (0, 0, 0) is inside an obstacle: grid.obstacles[1] lists it; nearest free cell (0, 1, 0)"],
         {"g.toml": GRID + "obstacles = [[1, 1, 1], [0, 0, 0]]\n"}),
    Case("world-start-outside-grid", ["plan", "w.toml"], ["start (9, 0, 0) lies outside the grid (5, 5, 2)"],
         {"w.toml": BOX.replace("start = [0, 0, 1]", "start = [9, 0, 0]")}),
    Case("world-via-in-obstacle", ["plan", "w.toml"], ["mission: via cell (2, 2, 0) is inside an obstacle"],
         {"w.toml": BOX + "[mission]\nreference_via = [[2, 2, 0]]\n"}),
    # --- worlds: schema and values ---------------------------------------------------------------
    Case("world-unknown-key", ["world", "info", "w.toml"], ["unknown key 'cel_size'", "did you mean cell_size?"],
         {"w.toml": BOX.replace("cell_size = 10.0", "cel_size = 10.0")}),
    Case("world-wrong-type", ["plan", "w.toml"], ["grid.cell_size must be a finite number, got 'ten'"],
         {"w.toml": BOX.replace("cell_size = 10.0", 'cell_size = "ten"')}),
    Case("world-unknown-kind", ["world", "info", "w.toml"], ["source.kind 'lidar' is not one of random, synthetic"],
         {"w.toml": BOX.replace('kind = "boxes"', 'kind = "lidar"')}),
    Case("world-cell-size-zero", ["plan", "w.toml"], ["grid.cell_size must be > 0 m, got 0"],
         {"w.toml": BOX.replace("cell_size = 10.0", "cell_size = 0.0")}),
    Case("world-shape-2d", ["plan", "w.toml"], ["grid.shape must be three positive integers, got [5, 5]"],
         {"w.toml": BOX.replace("shape = [5, 5, 2]", "shape = [5, 5]")}),
    Case("world-box-max-below-min", ["world", "info", "w.toml"], ["source.boxes[0]: max must exceed min"],
         {"w.toml": BOX.replace("max = [30.0, 30.0]", "max = [10.0, 30.0]")}),
    Case("world-box-class", ["plan", "w.toml"], ["source.boxes[0].class 'villa' is not one of"],
         {"w.toml": BOX.replace('class = "sparse"', 'class = "villa"')}),
    Case("world-risk-model", ["plan", "w.toml"], ["risk.model 'camra' is not one of", "camera"],
         {"w.toml": BOX + '[risk]\nmodel = "camra"\n'}),
    Case("world-presence-model", ["plan", "w.toml"], ["risk.presence", "'yrd'", "yard"],
         {"w.toml": BOX + '[risk]\nmodel = "sphere"\npresence = "yrd"\n'}),
    Case("world-time-of-day", ["plan", "w.toml"], ["w.toml", "mission.time_of_day 'dusk' is not one of day, night"],
         {"w.toml": BOX + '[mission]\ntime_of_day = "dusk"\n'}),
    Case("world-noise-on-grid", ["plan", "g.toml", "--noise-model", "spherical"],
         ["the spherical noise model needs a city", "use --noise-model none"],
         {"g.toml": 'name = "g"\n[grid]\nshape = [3, 3, 3]\nstart = [0, 0, 0]\ngoal = [2, 2, 2]\n'}),
    Case("world-cruise-speed-zero", ["plan", "w.toml"], ["mission.cruise_speed must be > 0 m/s, got 0"],
         {"w.toml": BOX + "[mission]\ncruise_speed = 0\n"}),
    Case("world-negative-budget", ["plan", "w.toml"], ["mission.t_b must be >= 0, got -5"],
         {"w.toml": BOX + "[mission]\nt_b = -5\n"}),
    Case("world-not-toml", ["world", "info", "w.toml"], ["w.toml", "not valid TOML"],
         {"w.toml": BOX.replace("[grid]", "[grid")}),
    Case("world-no-such-world", ["plan", "no-such-world"], ["no world 'no-such-world': give a path or one of"]),
    Case("world-data-file-missing", ["world", "info", "w.toml", "--data-dir", "{data}"],
         ["data file nowhere.osm not found under"],
         {"w.toml": 'name = "o"\n[source]\nkind = "osm"\nfiles = ["nowhere.osm"]\n'}),
    Case("world-no-data-dir", ["plan", "w.toml"], ["reads houses.geojson from a data directory: pass --data-dir DIR "
                                                   "or set SCMP_DATA_DIR"],
         {"w.toml": GEOJSON}, env={"SCMP_DATA_DIR": None}),
    # --- maps: OSM and GeoJSON files -------------------------------------------------------------
    Case("map-truncated-osm", ["plan", "w.toml"], ["truncated.osm: not valid OSM XML (truncated?)"],
         {"w.toml": f'[source]\nkind = "osm"\nfiles = ["{BAD / "truncated.osm"}"]\n'}),
    Case("map-empty-geojson", ["plan", "w.toml", "--data-dir", "{data}"], ["houses.geojson: empty file"],
         {"w.toml": GEOJSON, "data/houses.geojson": ""}),
    Case("map-not-json", ["world", "info", "w.toml", "--data-dir", "{data}"], ["houses.geojson: not JSON"],
         {"w.toml": GEOJSON, "data/houses.geojson": houses()[:-20]}),
    Case("map-projected-crs", ["plan", "w.toml"], ["is not WGS84 lon/lat; reproject"],
         {"w.toml": f'[source]\nkind = "geojson"\nfiles = ["{BAD / "projected_crs.geojson"}"]\n'}),
    Case("map-only-points", ["plan", "w.toml", "--data-dir", "{data}"], ["houses.geojson: no buildings"],
         {"w.toml": GEOJSON, "data/houses.geojson": json.dumps({"type": "FeatureCollection", "features": [POINT]})}),
    Case("map-fields-unknown-key", ["plan", "w.toml", "--data-dir", "{data}"],
         ["unknown key 'clas_field'", "did you mean class_field?"],
         {"w.toml": GEOJSON + '[source.fields]\nclas_field = "zoning"\n', "data/houses.geojson": houses()}),
    Case("map-mapping-bad-value", ["plan", "w.toml", "--data-dir", "{data}"], ["source.mapping.level_height_m"],
         {"w.toml": GEOJSON + "[source.mapping]\nlevel_height_m = -3\n", "data/houses.geojson": houses()}),
    # --- grid worlds -----------------------------------------------------------------------------
    Case("grid-obstacle-outside", ["plan", "g.toml"], ["grid.obstacles: cell (7, 0, 0) is outside the grid (3, 3, 3)"],
         {"g.toml": GRID + "obstacles = [[7, 0, 0]]\n"}),
    Case("grid-region-class", ["plan", "g.toml"], ["regions[0].class 'villa' is not one of"],
         {"g.toml": GRID + '[[regions]]\ncentre = [1, 1, 1]\nclass = "villa"\n'}),
    Case("grid-box-length", ["plan", "g.toml"], ["grid.obstacle_boxes[0] must be [x0, y0, z0, x1, y1, z1]"],
         {"g.toml": GRID + "obstacle_boxes = [[0, 1, 0, 2, 1]]\n"}),
    Case("grid-non-integer-cell", ["plan", "g.toml"], ["grid.start must hold integer cells"],
         {"g.toml": GRID.replace("start = [0, 0, 0]", "start = [0.5, 0, 0]")}),
    Case("grid-budget-too-small", ["plan", "g.toml"], ["impossible mission: infeasible (budget too small)"],
         {"g.toml": GRID + "[budget]\nt_b = 2\n"}),
    Case("grid-camera-ws", ["plan", "g.toml"], ["ws must be in (0, 1]"],
         {"g.toml": GRID + "[camera]\nmodes = [{name = 'a', ws = 0}]\n"}),
    # --- parameter files: params.toml through the airframe builder's own command line -----------
    Case("params-negative-mass", ["p.toml"], ["[body] mass_kg = -1 breaks the rule: must be > 0 kg"],
         {"p.toml": params("mass_kg = 2.355", "mass_kg = -1.0")}, script=True),
    Case("params-zero-arm", ["p.toml"], ["[body] arm_length_m = 0 breaks the rule: must be > 0 m"],
         {"p.toml": params("arm_length_m = 0.325", "arm_length_m = 0.0")}, script=True),
    Case("params-cannot-hover", ["p.toml"],
         ["the airframe cannot hover: the maximum thrust", "= 6.7 N must exceed the weight [body] mass_kg x g = 2.355 "
          "x 9.81 = 23.1 N"], {"p.toml": params("max_speed_rad_s = 838.0", "max_speed_rad_s = 300.0")}, script=True),
    Case("params-inertia", ["p.toml"], ["[body] izz_kg_m2 = 0.5 breaks the rule: a principal moment of inertia is at "
                                        "most the sum of the other two"],
         {"p.toml": params("izz_kg_m2 = 0.208", "izz_kg_m2 = 0.5")}, script=True),
    Case("params-mode-beyond-gimbal", ["p.toml"],
         ["[camera_modes.privacy] pitch_deg = 45 breaks the rule: the gimbal pitches within [gimbal] -90..30 deg"],
         {"p.toml": params("pitch_deg = 30.0", "pitch_deg = 45.0")}, script=True),
    Case("params-noise-night-louder", ["p.toml"],
         ["[noise] limit_night_dba = 60 breaks the rule: must be <= limit_day_dba (55 dBA)"],
         {"p.toml": params("limit_night_dba = 50.0", "limit_night_dba = 60.0")}, script=True),
    Case("params-noise-negative-weight", ["p.toml"], ["[noise] weight = -1 breaks the rule: must be >= 0"],
         {"p.toml": params("weight = 1.0 ", "weight = -1.0 ")}, script=True),
    Case("params-noise-unknown-key", ["p.toml"], ["unknown key 'limit_dya_dba'", "did you mean limit_day_dba?"],
         {"p.toml": params("limit_day_dba = 55.0", "limit_dya_dba = 55.0")}, script=True),
    Case("params-unknown-key", ["p.toml"], ["unknown key 'mas_kg'", "did you mean mass_kg?"],
         {"p.toml": params("mass_kg = 2.355", "mas_kg = 2.355")}, script=True),
    Case("params-not-toml", ["p.toml"], ["p.toml", "not valid TOML"],
         {"p.toml": params("[rotor]", "[rotor")}, script=True),
    # --- evaluation profiles (scmp_sim/data/profiles.toml through --profile / --set) ---------------
    Case("profile-unknown", ["experiment", "table1", "--profile", "nosuch", "--runs", "1", "--out", "o"],
         ["--profile: unknown profile 'nosuch'; choose from paper, paper-code"]),
    Case("profile-set-unknown-choice", ["experiment", "table1", "--set", "trigr=next", "--runs", "1", "--out", "o"],
         ["--set: unknown choice 'trigr'", "trigger"]),
    Case("profile-set-bad-value", ["experiment", "table1", "--set", "trigger=maybe", "--runs", "1", "--out", "o"],
         ["--set: choice trigger must be one of ahead, next, got 'maybe'"]),
    # --- detector weights and images ---------------------------------------------------------------
    Case("weights-garbage", ["perception", "detect", "i.png", "--weights", "g.pt", "-o", "boxes.png"],
         ["g.pt: not a readable weights file", "no pickled data in it"],
         {"i.png": b"png", "g.pt": b"garbage, not weights\n"}),
    Case("weights-plain-checkpoint", ["perception", "detect", "i.png", "--weights", "c.pt", "-o", "boxes.png"],
         ["c.pt: not a detector weights file"], {"i.png": b"png", "c.pt": b"checkpoint"}),
    Case("weights-run-garbage", ["run", "w.toml", "--weights", "g.pt", "--no-progress"],
         ["g.pt: not a readable weights file"], {"w.toml": BOX, "g.pt": b"\x00\x01 not weights"}),
    Case("image-not-an-image", ["perception", "detect", "x.png", "-o", "boxes.png"],
         ["x.png: not an image file OpenCV can read"], {"x.png": b"P6\n"}),
    Case("image-missing", ["perception", "detect", "nowhere.png"], ["nowhere.png: no such image file"]),
    # --- command lines -------------------------------------------------------------------------------
    Case("cli-connect-timeout-zero", ["run", "w.toml", "--link", "mavlink", "--connect", "udpin:127.0.0.1:{port}",
                                      "--perception", "oracle", "--connect-timeout", "0", "--out", "o"],
         ["--connect-timeout must be > 0 s, got 0"], {"w.toml": BOX}),
    Case("cli-connect-timeout-on-sim", ["run", "w.toml", "--connect-timeout", "5", "--out", "o"],
         ["--connect-timeout is for --link mavlink", "--link sim does not connect"], {"w.toml": BOX}),
    Case("cli-no-heartbeat-default-out", ["run", "w.toml", "--link", "mavlink", "--connect", "udpin:127.0.0.1:{port}",
                                          "--perception", "oracle", "--connect-timeout", "1", "--no-progress"],
         ["no heartbeat from a vehicle on udpin:127.0.0.1:", "within 1 s"], {"w.toml": BOX}),
    Case("cli-no-heartbeat-nested-out", ["run", "w.toml", "--link", "mavlink", "--connect", "udpin:127.0.0.1:{port}",
                                         "--perception", "oracle", "--connect-timeout", "1", "--no-progress",
                                         "--out", "made/for/this/run"],
         ["no heartbeat from a vehicle", "within 1 s"], {"w.toml": BOX}),
    Case("cli-renderer", ["run", "w.toml", "--perception", "oracle", "--renderer", "nosuch", "--no-progress"],
         ["--renderer must be tiny, egl or auto, got 'nosuch'"], {"w.toml": BOX}),
    Case("cli-not-an-int", ["experiment", "table1", "--runs", "abc"],
         ["scmp-sim experiment: error: argument --runs: invalid int value: 'abc'; see scmp-sim experiment --help"]),
    Case("cli-unknown-command", ["fly"], ["argument COMMAND: invalid choice: 'fly'"]),
    Case("cli-missing-world", ["world", "info"], ["the following arguments are required: world"]),
    Case("cli-map-unwritable", ["world", "map", "w.toml", "-o", "nodir/m.png"], ["cannot write nodir/m.png"],
         {"w.toml": BOX}),
    Case("cli-noise-weight-negative", ["plan", "w.toml", "--risk-model", "camera", "--noise-weight", "-1"],
         ["--noise-weight must be a finite number >= 0, got -1"], {"w.toml": BOX}),
    Case("cli-noise-model-unknown", ["plan", "w.toml", "--noise-model", "loud"],
         ["unknown noise model 'loud'; choose from none, spherical"], {"w.toml": BOX}),
    Case("cli-time-of-day", ["run", "w.toml", "--time-of-day", "dusk", "--no-progress"],
         ["--time-of-day 'dusk' is not one of day, night"], {"w.toml": BOX}),
    Case("cli-noise-on-random-worlds", ["experiment", "table1", "--noise-model", "spherical", "--runs", "1",
                                        "--out", "o"], ["--noise-model spherical needs a city", "table1"]),
    Case("cli-view-radius", ["plan", "w.toml", "--view-radius", "-1"], ["--view-radius must be >= 0, got -1"],
         {"w.toml": BOX}),
    Case("cli-sitl-speed", ["sitl", "w.toml", "--speed", "0"], ["--speed must be > 0, got 0"], {"w.toml": BOX}),
    Case("cli-sitl-resolution", ["sitl", "w.toml", "--resolution", "0x5"], ["--resolution must be WxH"],
         {"w.toml": BOX}),
]


def _listing(*dirs: Path) -> list[str]:
    """Every path under ``dirs`` (files and folders), relative to their parent."""
    return sorted(str(p.relative_to(d.parent)) for d in dirs for p in [d, *d.rglob("*")])


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _write(work: Path, data: Path, files: dict) -> None:
    special = {b"png": _png, b"checkpoint": _plain_checkpoint}
    for name, content in files.items():
        p = data / name[len("data/"):] if name.startswith("data/") else work / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if content is None:
            p.mkdir()
        elif isinstance(content, bytes):
            p.write_bytes(special[content]() if content in special else content)
        else:
            p.write_text(content)


def test_the_corpus_is_large_and_covers_every_kind():
    assert len(CASES) >= 30 and len({c.id for c in CASES}) == len(CASES)
    kinds = {c.id.split("-")[0] for c in CASES}
    assert kinds == {"world", "map", "grid", "params", "profile", "weights", "image", "cli"}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_and_leaves_nothing(case, tmp_path, monkeypatch, capfd):
    if case.needs_portland and not HAS_PORTLAND:
        pytest.skip(f"Portland OSM files not found under {PORTLAND} (set SCMP_DATA_DIR)")
    work, data, cache = tmp_path / "work", tmp_path / "data", tmp_path / "cache"
    for d in (work, data, cache):
        d.mkdir()
    _write(work, data, case.files)
    subs = {"{data}": str(data), "{port}": str(_free_udp_port())}
    argv = list(case.argv)
    for k, v in subs.items():
        argv = [a.replace(k, v) for a in argv]
    env = {"SCMP_CACHE_DIR": str(cache), "SCMP_DATA_DIR": str(data), **case.env}
    before = _listing(work, data, cache)
    if case.script:
        argv = [sys.executable, str(ROOT / "assets" / "m100" / "build_m100.py"), "--params", *argv, "--out", "built"]
        e = {k: v for k, v in {**os.environ, **env}.items() if v is not None}
        r = subprocess.run(argv, cwd=work, env=e, capture_output=True, text=True, timeout=120)
        rc, out, err = r.returncode, r.stdout, r.stderr
        prefix = "build_m100.py: error: "
    else:
        monkeypatch.chdir(work)
        for k, v in env.items():
            if v is None:
                monkeypatch.delenv(k, raising=False)
            else:
                monkeypatch.setenv(k, v)
        try:
            rc = main(argv)
        except SystemExit as e:        # argparse's errors exit
            rc = e.code
        out, err = capfd.readouterr()
        prefix = "scmp-sim"
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith(BANNER)]
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith(prefix) and ": error: " in line, line
    for needle in case.needles:
        assert needle in line, (needle, line)
    assert "Traceback" not in err + out
    after = _listing(work, data, cache)
    # the working and data directories as they were; the cache may have gained complete entries (the
    # private areas a failed run computed), never a half-written one (the caches write to a .tmp name
    # and rename it)
    assert [p for p in after if not p.startswith("cache")] == [p for p in before if not p.startswith("cache")]
    assert not [p for p in set(after) - set(before) if ".tmp" in p], after


def test_every_command_prints_the_world_warnings(tmp_path, monkeypatch, capfd):
    # a GeoJSON whose Point feature (a label) is skipped: plan, world info|map and run say so, one line
    # each, the same line (before, only `world info` did, inside its description)
    data = tmp_path / "data"
    data.mkdir()
    (data / "houses.geojson").write_text(houses(POINT))
    (tmp_path / "w.toml").write_text(GEOJSON)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SCMP_CACHE_DIR", str(tmp_path / "cache"))
    warning = ("scmp-sim: warning: houses.geojson feature/label: geometry type 'Point' is not Polygon or MultiPolygon "
               "(skipped)")
    port = str(_free_udp_port())
    for argv, rc_ok in ((["plan", "w.toml", "--planner", "PP"], 0), (["world", "info", "w.toml"], 0),
                        (["world", "map", "w.toml", "-o", "m.png"], 0),
                        (["run", "w.toml", "--link", "mavlink", "--connect", f"udpin:127.0.0.1:{port}",
                          "--perception", "oracle", "--connect-timeout", "1", "--no-progress"], 2)):
        rc = main([*argv, "--data-dir", str(data)])
        err = [ln for ln in capfd.readouterr().err.splitlines() if not ln.startswith(BANNER)]
        assert rc == rc_ok, (argv, err)
        assert err[0] == warning and sum(ln.startswith("scmp-sim: warning:") for ln in err) == 1, (argv, err)
        if rc_ok == 0:
            assert len(err) == 1, (argv, err)
        else:   # the run's own error after it
            assert len(err) == 2 and err[1].startswith("scmp-sim: error: no heartbeat"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "data", "m.png", "w.toml"]


@pytest.mark.skipif(not HAS_PORTLAND, reason=f"Portland OSM files not found under {PORTLAND} (set SCMP_DATA_DIR)")
def test_world_info_describes_the_partly_covered_start(capfd):
    # issue 24's case: `world info` used to refuse this world; now it describes it and marks the start
    world = BAD / "portland_start_partly_covered.toml"
    rc = main(["world", "info", str(world), "--data-dir", str(PORTLAND)])
    out, err = capfd.readouterr()
    assert rc == 1
    assert "grid (50, 50, 10)" in out and "occupied cells" in out and "private areas" in out
    assert "mission: start (0, 0, 0) (NOT FREE) goal (49, 49, 0)" in out
    marked = [ln for ln in out.splitlines() if ln.startswith("  NOT FREE: ")]
    assert len(marked) == 1 and "way/-3941 (obstacle, 9.0 m) covers 45 m2" in marked[0]
    assert "set grid.start = [2, 0, 0]" in marked[0]
    assert err.count("scmp-sim: warning:") == 2 and "the mission cannot fly: start (0, 0, 0)" in err
