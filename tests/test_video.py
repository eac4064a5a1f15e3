"""The run video (scmp_sim.outputs.video.VideoRecorder) and the chase camera (scmp_sim.sim.chase): an
H.264 MP4 that decodes with the expected frame count and size, chase view | onboard view.

Events: a grid-level SC-MP flight of the real synthetic-50 world (scmp_sim.mission.replay);
onboard frames rendered by the simulator's camera over the real city at the flown poses, with
detection boxes from the frame's segmentation (as the oracle perception would give)."""

from __future__ import annotations

import dataclasses
import math

import cv2
import imageio_ffmpeg
import numpy as np
import pybullet as p
import pytest

from perception.api import BoxDetection
from scmp_sim.mission.events import FrameCaptured
from scmp_sim.sim.camera import Renderer, camera_frame, camera_intrinsics
from scmp_sim.sim.chase import ChaseCamera, look_at
from scmp_sim.sim.gimbal import gimbal_rotation, quat_to_matrix
from scmp_sim.sim.scene import CityScene
from scmp_sim.outputs.video import VideoRecorder, timelapse
from scmp_sim.mission.replay import grid_events
from scmp_sim.world.mesh import build_meshes
from scmp_sim.world.scenario import load_scenario


@pytest.fixture(scope="module")
def world():
    sc = load_scenario("synthetic-50")
    client = p.connect(p.DIRECT)
    scene = CityScene(sc.city, build_meshes(sc.city, None), client)
    yield sc, scene
    scene.close()
    p.disconnect(client)


def _with_frames(sc, scene, events):
    """The events with a FrameCaptured after every StepArrived: the gimbal camera's view at the
    last pose, boxes around the buildings it sees."""
    r = Renderer("tiny")
    k = camera_intrinsics(resolution=(160, 160))
    out, pose = [], None
    for ev in events:
        out.append(ev)
        if ev.kind == "pose":
            pose = ev
        if ev.kind == "step" and pose is not None:
            rot = quat_to_matrix(pose.attitude) @ gimbal_rotation(pose.gimbal_pitch, pose.gimbal_yaw)
            f = camera_frame(r, scene, ev.t, pose.position, rot, k)
            dets = []
            for b in np.unique(f.segmentation[f.segmentation >= 0])[:4]:
                ys, xs = np.nonzero(f.segmentation == b)
                dets.append(BoxDetection(float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1),
                                         0.9, 0, sc.city.buildings[int(b)].cls.value))
            out.append(FrameCaptured(ev.t, ev.step, f, tuple(dets)))
    return out


def _decode(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, fr = cap.read()
        if not ok:
            break
        frames.append(fr[..., ::-1])
    cap.release()
    return frames


def test_video_chase_and_onboard(world, tmp_path):
    sc, scene = world
    events = _with_frames(sc, scene, list(grid_events(sc, "SC-MP", pose_hz=2.0, max_steps=8)))
    poses = [e for e in events if e.kind == "pose"]
    fps = 5
    chase = ChaseCamera(scene, "tiny", size=(320, 360))
    path = tmp_path / "run.mp4"
    rec = VideoRecorder(path, chase=chase, fps=fps, size=(640, 360))
    for ev in events:
        rec.on_event(ev)
    rec.close()
    expected = int(math.floor((poses[-1].t - poses[0].t) * fps + 1e-6)) + 1
    assert rec.frames_written == expected
    assert chase.frames == len(poses) and rec.chase_failures == 0
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    reader.close()
    assert meta["codec"].startswith("h264") and tuple(meta["size"]) == (640, 360)
    frames = _decode(path)
    assert len(frames) == expected
    assert all(f.shape == (360, 640, 3) for f in frames)
    last = frames[-1]
    left, right = last[30:-20, :320], last[30:-20, 321:]
    assert left.std() > 10, "chase view is flat"
    assert right.std() > 5 and abs(right.mean() - 24) > 5, "onboard view missing"
    assert path.stat().st_size < 5e6


def test_video_map_view_without_chase(world, tmp_path):
    sc, _ = world
    events = list(grid_events(sc, "SC-MP", pose_hz=4.0, max_steps=5))
    poses = [e for e in events if e.kind == "pose"]
    fps = 10                                   # above the pose rate: frames repeat
    path = tmp_path / "map.mp4"
    with VideoRecorder(path, fps=fps, size=(480, 270)) as rec:
        for ev in events:
            rec.on_event(ev)
    expected = int(math.floor((poses[-1].t - poses[0].t) * fps + 1e-6)) + 1
    frames = _decode(path)
    assert rec.frames_written == expected == len(frames)
    assert frames[0].shape == (270, 480, 3)
    left = frames[-1][24:-24, :240].astype(int)
    # the map: light background, buildings, the black reference path
    assert (left.max(axis=2) < 60).mean() > 1e-3
    assert (left.min(axis=2) > 200).mean() > 0.1
    fast = timelapse(path, tmp_path / "fast.mp4", factor=4)
    n = len(_decode(fast))
    assert abs(n - expected / 4) <= 2, (n, expected)


def test_video_size_is_checked(tmp_path):
    with pytest.raises(ValueError):
        VideoRecorder(tmp_path / "x.mp4", size=(641, 360))
    rec = VideoRecorder(tmp_path / "none.mp4")
    rec.close()                                  # no pose: no file
    assert not (tmp_path / "none.mp4").exists()


def test_look_at_frame():
    r = look_at([0, 0, 0], [0, 10, 0])           # looking north
    assert np.allclose(r[:, 2], [0, 1, 0]) and np.allclose(r[:, 0], [1, 0, 0]) and np.allclose(r[:, 1], [0, 0, -1])
    assert np.allclose(r.T @ r, np.eye(3))


def _with_pose_rate(events, hz):
    """The events with RunStarted naming the pose rate, as the mission loop's settings do."""
    return [dataclasses.replace(e, settings={**e.settings, "pose_hz": hz}) if e.kind == "run_started" else e
            for e in events]


def test_video_renders_the_chase_view_once_per_frame_at_the_panel_size(world, tmp_path):
    """With poses at 2 Hz and fps 10 asked for, the file is written at the pose rate: every chase
    render is one video frame (none repeated, none wasted), the chase camera renders at the left
    panel's size (not its own 320x360, resized), and the onboard panel is drawn once per onboard
    frame, not once per video frame."""
    sc, scene = world
    events = _with_frames(sc, scene, _with_pose_rate(list(grid_events(sc, "SC-MP", pose_hz=2.0, max_steps=6)), 2.0))
    poses = [e for e in events if e.kind == "pose"]
    last_pose = max(i for i, e in enumerate(events) if e.kind == "pose")
    shown = [e for e in events[:last_pose] if e.kind == "frame"]     # onboard frames a later pose shows
    chase = ChaseCamera(scene, "tiny", size=(320, 360))
    path = tmp_path / "run.mp4"
    rec = VideoRecorder(path, chase=chase, fps=10, size=(480, 270))
    for ev in events:
        rec.on_event(ev)
    rec.close()
    span = poses[-1].t - poses[0].t
    expected = int(math.floor(span * 2.0 + 1e-6)) + 1
    frames = _decode(path)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    reader.close()
    assert len(frames) == rec.frames_written == chase.frames == len(poses) == expected
    assert meta["fps"] == 2.0                          # chase renders per simulated second = the file's fps
    assert abs(meta["duration"] - expected / 2.0) < 0.6  # plays in (simulated) real time
    assert chase.size == (240, 270) and (chase.intrinsics.width, chase.intrinsics.height) == (240, 270)
    assert chase(poses[-1]).shape == (270, 240, 3)
    assert rec.rate == 2.0 and rec.frames_composed == expected
    assert rec.panels_drawn == len(shown) > 0


def test_video_keeps_fps_with_match_pose_rate_off(world, tmp_path):
    """match_pose_rate=False: ``fps`` frames per simulated second whatever the pose rate, each
    picture repeated (the behaviour before; bench run's previous code path)."""
    sc, _ = world
    events = _with_pose_rate(list(grid_events(sc, "SC-MP", pose_hz=2.0, max_steps=4)), 2.0)
    poses = [e for e in events if e.kind == "pose"]
    path = tmp_path / "map.mp4"
    with VideoRecorder(path, fps=6, size=(320, 180), match_pose_rate=False) as rec:
        for ev in events:
            rec.on_event(ev)
    expected = int(math.floor((poses[-1].t - poses[0].t) * 6 + 1e-6)) + 1
    assert rec.rate == 6 and rec.frames_written == expected == len(_decode(path))
    assert rec.frames_composed == len(poses) < expected
