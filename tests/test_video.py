"""The run video (scmp_sim.outputs.video.VideoRecorder) and the chase camera (scmp_sim.sim.chase): an
H.264 MP4 that decodes with the expected frame count and size (1280 x 720 by default), chase view
(the city look: sky gradient, ground cover) | onboard view, the HUD drawn at the frame's scale.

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
from scmp_sim.sim.camera import Renderer, camera_frame, camera_intrinsics, sky_rows
from scmp_sim.sim.chase import ChaseCamera, ChaseSettings, look_at
from scmp_sim.sim.gimbal import gimbal_rotation, quat_to_matrix
from scmp_sim.sim.scene import CityScene
from scmp_sim.outputs.video import VIDEO_SIZE, VideoRecorder, timelapse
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
    """The default video: 1280 x 720 H.264, the chase view (rendered at 320 x 360, shown at
    640 x 720) beside the onboard view, one frame per pose."""
    sc, scene = world
    events = _with_frames(sc, scene, list(grid_events(sc, "SC-MP", pose_hz=2.0, max_steps=8)))
    poses = [e for e in events if e.kind == "pose"]
    fps = 5
    chase = ChaseCamera(scene, "tiny")
    path = tmp_path / "run.mp4"
    rec = VideoRecorder(path, chase=chase, fps=fps)
    assert rec.size == VIDEO_SIZE == (1280, 720)
    assert chase.size == (640, 720) and chase.render_size == (320, 360)
    for ev in events:
        rec.on_event(ev)
    rec.close()
    expected = int(math.floor((poses[-1].t - poses[0].t) * fps + 1e-6)) + 1
    assert rec.frames_written == expected
    assert chase.frames == len(poses) and rec.chase_failures == 0
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    reader.close()
    assert meta["codec"].startswith("h264") and tuple(meta["size"]) == (1280, 720)
    frames = _decode(path)
    assert len(frames) == expected
    assert all(f.shape == (720, 1280, 3) for f in frames)
    last = frames[-1]
    left, right = last[60:-40, :640], last[60:-40, 642:]
    assert left.std() > 10, "chase view is flat"
    assert right.std() > 5 and abs(right.mean() - 24) > 5, "onboard view missing"
    assert path.stat().st_size < 5e6
    # the colours come through the YUV 4:2:0 frames made here (BT.601 studio range, as ffmpeg
    # reads them): the decoded last chase panel is the composed one (2.8 on average at CRF 27,
    # the same as from RGB frames), no channel shifted on average beyond the codec's 1.2
    composed = rec.compose(poses[-1])[:, :640].astype(float)
    diff = last[:, :640].astype(float) - composed
    assert np.abs(diff).mean() < 5 and np.abs(diff.reshape(-1, 3).mean(axis=0)).max() < 2.5, diff.reshape(-1, 3).mean(axis=0)


def _chase_sample(pos, heading_rad):
    return type("S", (), dict(t=0.0, position=np.asarray(pos, dtype=float),
                              velocity=5.0 * np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0]),
                              attitude=np.array([0.0, 0.0, 0.0, 1.0])))()


def _greenish(img):
    """Pixels whose green channel leads red and blue by 10 or more (lawns, grass, tree crowns)."""
    c = img.astype(int)
    return (c[..., 1] > c[..., 0] + 10) & (c[..., 1] > c[..., 2] + 10)


def test_chase_view_has_the_city_look(world):
    """The chase view shows what the onboard camera shows: the sky gradient above the city (not
    TinyRenderer's white), and the ground cover below it (lawns among streets and driveways; not
    one flat grey), along an SC-MP flight. At the chase camera's own near / far planes (0.5 /
    300 m) TinyRenderer's cleared depth reads 0.99999994 rather than 1, and every empty pixel
    used to be taken for geometry at the far plane: white sky, no ground."""
    sc, scene = world
    poses = [e for e in grid_events(sc, "SC-MP", pose_hz=1.0, max_steps=24) if e.kind == "pose"][4::6]
    chase = ChaseCamera(scene, "tiny", settings=ChaseSettings(ring=False))
    assert (chase.intrinsics.near, chase.intrinsics.far) == (0.5, 300.0)
    sky = sky_rows(chase.render_size[1]).astype(int)
    green, colours = [], []
    for pose in poses:
        img = chase(pose)
        assert img.shape == (720, 640, 3)
        # the top rows: the sky gradient's blue, scaled up from the 360 rendered rows
        top = img[:20].reshape(-1, 3).astype(int)
        assert np.abs(np.median(top, axis=0) - sky[:10].mean(axis=0)).max() < 12, np.median(top, axis=0)
        assert not (img > 245).all(axis=2).any(), "TinyRenderer's white background shows"
        low = img[480:]                              # the bottom third: the ground near the UAV
        green.append(_greenish(low).mean())
        colours.append(len(np.unique(low.reshape(-1, 3) // 8, axis=0)))
    assert len(poses) >= 3
    # a flat grey ground in a plain render has a handful of shades and no green
    assert np.mean(green) > 0.1 and max(green) > 0.2, green
    assert min(colours) > 60 and np.median(colours) > 100, colours


def test_chase_render_scale_is_checked_and_the_half_render_is_the_full_one_scaled(world):
    """render_scale outside (0, 1] is refused; 1 renders every shown pixel; the default half
    render, scaled up, is the full render's picture: within 8 of it on average (0..255), and
    closer to it than the full render moved by 6 px is (a misplaced or mis-scaled picture is not)."""
    sc, scene = world
    with pytest.raises(ValueError):
        ChaseCamera(scene, "tiny", settings=ChaseSettings(render_scale=0.0))
    with pytest.raises(ValueError):
        ChaseCamera(scene, "tiny", settings=ChaseSettings(render_scale=1.5))
    full = ChaseCamera(scene, "tiny", size=(160, 180), settings=ChaseSettings(render_scale=1.0))
    half = ChaseCamera(scene, "tiny", size=(160, 180))
    assert full.render_size == full.size == half.size == (160, 180) and half.render_size == (80, 90)
    poses = [e for e in grid_events(sc, "SC-MP", pose_hz=1.0, max_steps=24) if e.kind == "pose"][4::6]
    for pose in poses:
        a, h = full(pose).astype(int), half(pose).astype(int)
        assert a.shape == h.shape == (180, 160, 3)
        d = np.abs(a - h).mean()
        assert d < 8
        assert d < 0.7 * min(np.abs(a[:, 6:] - h[:, :-6]).mean(), np.abs(a[6:] - h[:-6]).mean())


def test_hud_is_drawn_at_the_frames_scale(world, tmp_path):
    """The HUD's layout scales with the frame's height: at 1280 x 720 the top bar is 44 px, its
    text twice the height and stroke of the 640 x 360 frame's, in the same place relative to
    the frame; the bottom label and the onboard caption are drawn."""
    sc, scene = world
    events = _with_frames(sc, scene, list(grid_events(sc, "SC-MP", pose_hz=2.0, max_steps=2)))
    pose = [e for e in events if e.kind == "pose"][-1]
    spans = {}
    for size in ((640, 360), (1280, 720)):
        rec = VideoRecorder(tmp_path / "hud.mp4", size=size)
        for ev in events:
            if ev.kind != "pose":
                rec.on_event(ev)
        img = rec.compose(pose)
        w, h = size
        s = h // 360
        bar = img[:22 * s, : w // 2].astype(int)
        lit = bar.min(axis=2) > 200                          # the white status line
        assert (np.abs(bar[~lit] - 20) < 100).mean() > 0.9      # on the dark bar
        rows = np.nonzero(lit.any(axis=1))[0]
        cols = np.nonzero(lit.any(axis=0))[0]
        spans[h] = (rows.max() - rows.min() + 1, cols.max() - cols.min() + 1)
        assert (img[22 * s] != 20).any(axis=-1).mean() > 0.5   # below the bar: the picture
        label = img[h - 24 * s:h, : w // 4].min(axis=2) > 200  # "SC-MP | world", bottom left
        assert label.mean() > 0.02
        caption = img[h - 24 * s:h, w // 2 + 4:].min(axis=2) > 200    # the onboard caption line
        assert caption.mean() > 0.01
        rec.close()
    (h1, w1), (h2, w2) = spans[360], spans[720]
    assert 1.7 < h2 / h1 < 2.3 and 1.8 < w2 / w1 < 2.2, spans
    assert h2 >= 14, "the status line is too small to read at 720 px"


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


def test_an_encoder_failure_is_raised_in_the_runs_thread(world, tmp_path):
    """The pipe to ffmpeg is fed from the recorder's own thread; when ffmpeg fails (here its file
    is /dev/full: no space left), the error comes out of a later on_event in the caller's thread
    (the event bus then detaches the recorder and keeps the error), not lost in the thread."""
    sc, _ = world
    events = list(grid_events(sc, "SC-MP", pose_hz=5.0, max_steps=20))
    target = tmp_path / "full.mp4"
    target.symlink_to("/dev/full")
    rec = VideoRecorder(target, size=(320, 180))
    with pytest.raises(OSError):
        for ev in events:
            rec.on_event(ev)
        rec.close()
    assert rec.frames_written > 0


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
    # shown at the panel's size, rendered at half of it each way (render_scale 0.5) and scaled up
    assert chase.size == (240, 270) and chase.render_size == (120, 135)
    assert (chase.intrinsics.width, chase.intrinsics.height) == (120, 135)
    assert (chase.view_intrinsics.width, chase.view_intrinsics.height) == (240, 270)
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
