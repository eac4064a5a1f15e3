"""One image of a data set: re-colour, render, post-process and label a source scene at a pose.

:func:`render_sample` renders with PyBullet's TinyRenderer through the scene's
:class:`~scmp_sim.sim.scene.CityScene`, its appearance drawn from one generator
(:mod:`scmp_sim.datagen.appearance`) and its boxes from the segmentation
(:mod:`scmp_sim.datagen.labels`): the pixels depend on the pose and the appearance draws, the
boxes on the pose only.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from scmp_sim.datagen.appearance import postprocess, randomise_appearance
from scmp_sim.datagen.labels import Box, label_segmentation
from scmp_sim.datagen.poses import CameraPose
from scmp_sim.datagen.settings import Appearance, LabelRule
from scmp_sim.datagen.source_scene import SourceScene
from scmp_sim.sim.camera import Renderer, linearise_depth


@dataclass(frozen=True, eq=False)
class Sample:
    """One rendered training image: RGB (uint8, before JPEG), boxes, pose, segmentation, draws,
    ignore regions (:func:`label_segmentation`)."""

    rgb: np.ndarray
    boxes: list[Box]
    pose: CameraPose
    segmentation: np.ndarray
    appearance: dict
    ignored: list[Box] = field(default_factory=list)


def render_sample(src: SourceScene, pose: CameraPose, rng: np.random.Generator | None = None,
                  rule: LabelRule = LabelRule(), app: Appearance = Appearance(),
                  renderer: Renderer | None = None) -> Sample:
    """Render one image of ``src`` at ``pose``: appearance drawn from ``rng`` (None or
    ``app.randomise`` False: the simulator's colours, no post-processing), boxes from the
    segmentation. The boxes depend on the pose only, never on the appearance draws. ``renderer``:
    one to reuse across images (default: a new TinyRenderer)."""
    if rng is None:
        app = replace(app, randomise=False)
        rng = np.random.default_rng(0)
    draws = randomise_appearance(src, rng, app, pose)
    r = renderer or Renderer("tiny")
    r.light_direction = list(draws["light_direction"])
    if src.scene.look == "city":           # the simulator's own frame: ground, trees, shadows
        r.shadow = False
        rgb0, depth, seg = r.render(src.scene, pose.position, pose.rotation, pose.intrinsics)
        sky = ~np.isfinite(depth)
    else:
        r.shadow = bool(draws["shadow"])
        rgba, zbuf, seg_raw = r.render_raw(src.scene, pose.position, pose.rotation, pose.intrinsics)
        seg = src.scene.segmentation_to_buildings(seg_raw, "tiny")
        sky = zbuf >= 1.0
        depth = linearise_depth(zbuf, pose.intrinsics.near, pose.intrinsics.far)
        rgb0 = np.ascontiguousarray(rgba[..., :3])
    rgb, post = postprocess(rgb0, sky, depth, rng, app)
    draws.update(post)
    boxes, ignored = label_segmentation(seg, src.city, rule)
    return Sample(rgb, boxes, pose, seg, draws, ignored)
