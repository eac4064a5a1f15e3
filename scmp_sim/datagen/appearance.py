"""What a rendered image looks like: scene re-colouring and light, then camera-like degradation.

* :func:`randomise_appearance` (before rendering): every building's visual re-coloured from its
  class's roof palettes (:mod:`scmp_sim.datagen.palettes`); ``cross_class`` (default 0) draws a
  share from all palettes. Sheds and garages (ignored buildings, never labelled) take house
  roofs, as they do next to houses (any roof colour would give small blue / teal / grey boxes,
  i.e. false medium, dense and commercial detections). Ground, trees and ground patches are
  re-coloured too; a per-image tint; light direction azimuth uniform, elevation 25-85 deg. No
  cast shadows: TinyRenderer's shadow map only adds a straight-edged dark band over the ground
  at these scales (``shadow_prob``, default 0). Only bodies that may be seen are re-coloured
  (:meth:`~scmp_sim.datagen.source_scene.SourceScene.in_view`); the colours are drawn for all,
  so the image does not depend on it.
* :func:`postprocess` (after rendering): sky gradient where nothing was hit, optional depth
  haze, a smooth illumination field, white balance, brightness and contrast jitter, Gaussian
  blur (half the images), Gaussian noise, and the JPEG quality (40-95) of the encoding.

The draws are made from one generator in a fixed order, so an image's appearance is a pure
function of that generator's seed. Imports pybullet and cv2 at the top: rendering only.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pybullet as p

from scmp_sim.datagen.palettes import CLASS_PALETTES, GROUND_PALETTES, PALETTES, TREE_PALETTES, TREE_WEIGHTS
from scmp_sim.datagen.poses import CameraPose
from scmp_sim.datagen.settings import Appearance
from scmp_sim.datagen.source_scene import SourceScene
from scmp_sim.sim.look import materials
from scmp_sim.sim.look.materials import draw_colours
from scmp_sim.sim.look.ground_cover import MATERIALS
from scmp_sim.sim.look.roofs import SURFACES
from scmp_sim.sim.scene import GROUND_RGBA
from scmp_sim.world.city import BuildingClass
from scmp_sim.world.mesh import building_colour


def randomise_appearance(src: SourceScene, rng: np.random.Generator, app: Appearance = Appearance(),
                         pose: CameraPose | None = None) -> dict:
    """Re-colour the render client of ``src`` (buildings, ground, clutter) and draw the light;
    returns the draws ({'light_direction', 'shadow'}). With ``app.randomise`` False: the
    simulator's default colours and light. ``pose``: re-colour only what may be seen from it
    (:meth:`SourceScene.in_view`; the draws are made for every body all the same, so the image
    is the same as with all re-coloured, at a fraction of the PyBullet calls)."""
    if getattr(src, "look", "plain") == "city":
        return _randomise_city(src, rng, app, pose)
    c_id = src.render_client
    seen_b, seen_c = src.in_view(pose) if pose is not None else (
        np.ones(len(src.indices), bool), np.ones(len(src.clutter), bool))
    if not app.randomise:
        src.scene.set_building_colours({int(i): building_colour(src.city.buildings[i].cls, src.city.buildings[i].height) / 255.0
                                        for i in src.indices})
        src.scene.set_ground_colour(GROUND_RGBA)
        plain = {"tree": [0.2, 0.35, 0.15, 1.0], "patch": [0.45, 0.45, 0.45, 1.0], "shed": [0.75, 0.75, 0.72, 1.0]}
        for uid, kind in src.clutter:
            p.changeVisualShape(uid, -1, rgbaColor=plain[kind], physicsClientId=c_id)
        return {"light_direction": [0.4, -0.5, 1.0], "shadow": False}
    tint = rng.normal(1.0, 0.02, 3)                          # a per-image palette cast
    cross = rng.random(len(src.indices)) < app.cross_class
    rgb = draw_colours(rng, PALETTES, [None if x else CLASS_PALETTES[k] for k, x in zip(src.class_ids.tolist(), cross)])
    rgb = np.clip(rgb * tint, 0.0, 1.0)
    for k in np.flatnonzero(seen_b).tolist():
        p.changeVisualShape(src.uids[k], -1, rgbaColor=[*rgb[k].tolist(), 1.0], physicsClientId=c_id)
    g = draw_colours(rng, GROUND_PALETTES, [None])[0]
    src.scene.set_ground_colour(np.clip(g * tint, 0, 1).tolist() + [1.0])
    if src.clutter:
        shed_w = [CLASS_PALETTES[0]] * len(src.clutter)   # sheds and garages: house roofs (never labelled)
        trees = draw_colours(rng, TREE_PALETTES, [TREE_WEIGHTS] * len(src.clutter))
        patches = draw_colours(rng, GROUND_PALETTES, [None] * len(src.clutter))
        sheds = draw_colours(rng, PALETTES, shed_w)
        kinds = np.array([kind for _, kind in src.clutter])
        cols = np.where((kinds == "tree")[:, None], trees, np.where((kinds == "patch")[:, None], patches, sheds))
        cols = np.clip(cols * tint, 0, 1).tolist()
        for k in np.flatnonzero(seen_c).tolist():
            p.changeVisualShape(src.clutter[k][0], -1, rgbaColor=[*cols[k], 1.0], physicsClientId=c_id)
    az = rng.uniform(0.0, 2 * math.pi)
    el = math.radians(rng.uniform(*app.light_elevation_deg))
    light = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    return {"light_direction": [round(x, 6) for x in light], "shadow": bool(rng.random() < app.shadow_prob)}


def _randomise_city(src: SourceScene, rng: np.random.Generator, app: Appearance, pose: CameraPose | None) -> dict:
    """The city look's draws: per building one of ``app.look_pool`` colour draws of the scene
    (each a full draw of :mod:`scmp_sim.sim.look.materials`, the same distribution for every class),
    the ground's material colours, the shadow strength, the ground grain and the light."""
    look = src.scene.city_look
    if not app.randomise:
        src.scene.use_look_colours("tiny", 0)
        look.ground_colours = materials.ground_palette(np.random.default_rng([look.seed, 0x6C00]), MATERIALS)
        look.shadow_strength, look.grain = 0.45, 0.07
        return {"light_direction": [0.4, -0.5, 1.0], "shadow": True}
    bodies = src.scene.render_world("tiny").look_bodies
    idx = np.array(sorted(bodies), dtype=np.int64)
    pick = rng.integers(0, max(1, app.look_pool), len(idx))
    if pose is not None:                       # re-bind only what may be seen (draws made for all)
        seen_b, _ = src.in_view(pose)
        seen = set(src.indices[seen_b].tolist())
        keep = np.array([(int(i) in seen) or src.city.buildings[int(i)].cls is BuildingClass.IGNORED for i in idx], bool)
    else:
        keep = np.ones(len(idx), bool)
    tk = int(rng.integers(0, max(1, app.look_pool)))
    sub = int(rng.integers(0, 2 ** 62))     # drawn in every mode, so that the modes share every other draw
    if app.colours == "drawn":
        src.scene.use_look_colours("tiny", pick[keep], idx[keep], trees=False)
    else:                                   # the colour-shortcut check: one texture for this image
        image = _shortcut_atlas(src, np.random.default_rng(sub), app.colours, idx, pick)
        src.scene.use_look_image("tiny", image, idx[keep])
    rw = src.scene.render_world("tiny")
    tt = src.scene.look_texture("tiny", tk)[1]
    for u in rw.tree_bodies:
        p.changeVisualShape(u, -1, textureUniqueId=tt, physicsClientId=rw.client)
    tint = rng.normal(1.0, 0.02, 3)
    look.ground_colours = np.clip(materials.ground_palette(rng, MATERIALS) * tint, 0, 1)
    look.shadow_strength = float(rng.uniform(*app.shadow_strength))
    look.grain = float(rng.uniform(*app.grain))
    az = rng.uniform(0.0, 2 * math.pi)
    el = math.radians(rng.uniform(*app.light_elevation_deg))
    light = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    return {"light_direction": [round(x, 6) for x in light], "shadow": True,
            "shadow_strength": round(look.shadow_strength, 4), "grain": round(look.grain, 4), "tree_colours": tk}


COLOUR_MODES = ("drawn", "permuted", "single")


def _shortcut_atlas(src: SourceScene, rng: np.random.Generator, mode: str, idx: np.ndarray, pick: np.ndarray) -> np.ndarray:
    """The atlas of one image of the colour-shortcut check. 'permuted': building i gets the row a
    building of another class drew (its pool draw ``pick``), chosen at random; 'single': every
    building's surfaces drawn from one palette each (the first of :mod:`scmp_sim.sim.look.materials`'
    per surface), lightness varying as usual. Either way no colour can tell a class."""
    if mode not in COLOUR_MODES:
        raise ValueError(f"colours must be one of {', '.join(COLOUR_MODES)}, got {mode!r}")
    scene = src.scene
    rows = scene.look_rows()
    base = scene.look_atlas_image(0)
    out = base.copy()
    if mode == "single":
        n = out.shape[0]
        for j, sname in enumerate(SURFACES):
            pal, _ = materials.SURFACE_PALETTES[sname]
            first = next(iter(pal))
            cols = materials.draw_colours(rng, {first: pal[first]}, None, n)
            out[:, j] = np.round(cols * 255).astype(np.uint8)
        return out
    cls = np.array([src.city.buildings[int(i)].cls.value for i in idx])
    for a, i in enumerate(idx.tolist()):
        other = np.flatnonzero(cls != cls[a])
        if not len(other):
            continue
        b = int(other[rng.integers(0, len(other))])
        donor = scene.look_atlas_image(int(pick[b]))
        out[rows[i]] = donor[rows[int(idx[b])]]
    return out


def _smooth_field(rng: np.random.Generator, h: int, w: int, cells: int = 6) -> np.ndarray:
    small = rng.normal(0.0, 1.0, (cells, cells)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def postprocess(rgb: np.ndarray, sky: np.ndarray, depth: np.ndarray, rng: np.random.Generator,
                app: Appearance = Appearance()) -> tuple[np.ndarray, dict]:
    """Camera-like degradation of a rendered RGB image (see the module docstring); ``sky``: the
    pixels where nothing was hit, ``depth``: metres along the optical axis. Returns (uint8 RGB,
    the draws); the JPEG quality is drawn here too (``'jpeg_quality'``)."""
    h, w = rgb.shape[:2]
    if not app.randomise:
        return rgb, {"jpeg_quality": int(app.jpeg_quality[1])}
    img = rgb.astype(np.float32)
    top = np.clip(np.array([0.45, 0.62, 0.86]) + rng.normal(0, 0.05, 3), 0, 1) * 255
    hor = np.clip(np.array([0.82, 0.86, 0.90]) + rng.normal(0, 0.04, 3), 0, 1) * 255
    if sky.any():
        t = (np.arange(h, dtype=np.float32) / max(h - 1, 1))[:, None, None]
        grad = top[None, None, :] * (1 - t) + hor[None, None, :] * t
        img = np.where(sky[..., None], np.broadcast_to(grad, img.shape), img)
    meta: dict = {}
    if rng.random() < app.haze_prob:
        length = rng.uniform(1000.0, 4000.0)
        d = np.where(np.isfinite(depth), depth, 1e9).astype(np.float32)
        f = (1.0 - np.exp(-d / length))[..., None] * (~sky)[..., None]
        img = img * (1 - f) + hor[None, None, :] * f
        meta["haze_m"] = round(float(length), 3)
    amp = rng.uniform(0.0, 0.12)
    img = img * (1.0 + amp * _smooth_field(rng, h, w))[..., None]
    gains = rng.normal(1.0, 0.03, 3)                         # white balance
    contrast = rng.uniform(*app.contrast)
    bright = rng.uniform(*app.brightness)
    mean = img.mean()
    img = (img * gains[None, None, :] - mean) * contrast + mean + bright
    if rng.random() < app.blur_prob:
        s = rng.uniform(*app.blur_sigma)
        img = cv2.GaussianBlur(img, (0, 0), s)
        meta["blur_sigma"] = round(float(s), 4)
    sigma = rng.uniform(*app.noise_sigma)
    img = img + rng.normal(0.0, sigma, img.shape).astype(np.float32)
    meta.update(contrast=round(float(contrast), 4), brightness=round(float(bright), 4),
                noise_sigma=round(float(sigma), 4), jpeg_quality=int(rng.integers(app.jpeg_quality[0], app.jpeg_quality[1] + 1)))
    return np.clip(img + 0.5, 0, 255).astype(np.uint8), meta
