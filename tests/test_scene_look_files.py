"""Where a 'city' scene's look files go when their cache folder cannot be written
(scmp_sim.sim.scene.CityScene._look_files): into a temporary folder, read back from there, and
removed on close; a frame of the scene then is the frame of the same scene whose files went to
a writable folder.

The unwritable folder is a path whose parent is a regular file: the tests run as root, where a
read-only mode bit does not stop a write, but nothing can create a folder inside a file.

Imports: numpy, pybullet, pytest, shapely and of the project the renderer (scmp_sim.sim.camera,
scmp_sim.sim.chase), the scene, the city and its meshes (scmp_sim.world).

Units: metres, local ENU (x east, y north, z up)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
from shapely.geometry import box

from scmp_sim.sim.camera import Renderer, camera_intrinsics
from scmp_sim.sim.chase import look_at
from scmp_sim.sim.scene import CityScene
from scmp_sim.world.city import Building, BuildingClass, City
from scmp_sim.world.mesh import build_meshes
from scmp_sim.world.synthetic import PORTLAND_GATEWAY

#: Two houses and an apartment block, 10-20 m apart.
BUILDINGS = tuple(
    Building(footprint=fp, height=h, cls=cls, source_id=sid, height_rule="height")
    for fp, h, cls, sid in ((box(-30, 5, -18, 15), 6.0, BuildingClass.SPARSE, "house-1"),
                            (box(-10, 5, 2, 15), 6.5, BuildingClass.SPARSE, "house-2"),
                            (box(10, -20, 30, 0), 14.0, BuildingClass.DENSE, "apartments")))
EYE = np.array([0.0, 0.0, 80.0])
K = camera_intrinsics(resolution=(96, 96), hfov_deg=90.0)


@pytest.fixture
def client():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(c)


def _scene(tmp_path: Path, client: int, render_dir: Path) -> CityScene:
    city = City("look-files", PORTLAND_GATEWAY, BUILDINGS, source="test")
    return CityScene(city, build_meshes(city, tmp_path / "meshes"), client, uav_visual=False, look="city",
                     render_dir=render_dir)


def test_unwritable_look_folder_falls_back_to_a_temporary_one(tmp_path, client):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a regular file where the cache folder's parent should be\n")
    unwritable = blocker / "look"
    scene = _scene(tmp_path, client, unwritable)
    writable = _scene(tmp_path, client, tmp_path / "look")
    try:
        files, trees, rows, folder = scene._look_files()
        # the files were written to (and are read from) a temporary folder, not the blocked path
        assert folder.is_dir() and folder.parent == Path(tempfile.gettempdir())
        assert (folder / "files.json").is_file()
        assert sorted(files) == [0, 1, 2] and rows >= 3         # an atlas row per building
        assert all(f.parent == folder and f.is_file() for f in [*files.values(), *trees])
        assert not blocker.is_dir() and blocker.read_text().startswith("a regular file")
        # the same look as a scene whose cache folder is writable: the same file names and frame
        w_files, w_trees, w_rows, w_folder = writable._look_files()
        assert w_folder == tmp_path / "look" and (w_folder / "files.json").is_file()
        assert {i: f.name for i, f in files.items()} == {i: f.name for i, f in w_files.items()}
        assert [f.name for f in trees] == [f.name for f in w_trees] and rows == w_rows
        rot = look_at(EYE, [0.0, 0.0, 0.0])
        rgb, depth, seg = Renderer("tiny").render(scene, EYE, rot, K)
        w_rgb, w_depth, w_seg = Renderer("tiny").render(writable, EYE, rot, K)
        assert set(np.unique(seg).tolist()) >= {0, 1, 2}          # every building's file was loaded
        assert np.array_equal(seg, w_seg) and np.array_equal(rgb, w_rgb)
        np.testing.assert_array_equal(depth, w_depth)
    finally:
        scene.close()
        writable.close()
    assert not folder.exists()                                      # the temporary folder goes on close
    assert (tmp_path / "look" / "files.json").is_file()             # the cache folder stays
