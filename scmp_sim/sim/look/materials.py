"""What the rendered city is made of: one appearance distribution for every building class.

A real city does not paint its duplexes navy: roofs and walls of every class are drawn from the
same material palettes, whatever the class, so that what tells the classes apart in a frame is
what tells them apart in aerial imagery (roof form, footprint size and shape, storeys, the yard,
parking), never a colour code. The palettes are rough sRGB reflectances of common North American
materials as they appear in aerial orthophotos (asphalt shingle in charcoal, weathered grey,
brown and green; clay tile; painted and bare metal; white and grey membranes, gravel and tar on
flat roofs; siding, stucco, brick and concrete walls). They are estimates read off typical
orthophotos, not measurements; what matters here is that the class never selects the palette.

* :data:`ROOF`, :data:`WALL`, :data:`DETAIL`, :data:`TRIM`: name -> (RGB 0..1, sd); with
  :data:`ROOF_WEIGHTS` etc. the mixture each surface draws from.
* :data:`GROUND`: per ground material of :mod:`scmp_sim.sim.look.ground_cover` (by name) a palette
  mixture; :data:`TREE`: crown colours.
* :func:`draw_colours`: one colour per entry from a palette mixture (lightness varies log-normally,
  a little chroma noise, greys stay grey).
* :func:`surface_colours`: per building one colour per roofs.SURFACES kind, the same mixture for
  every class.

Imports numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Roof coverings (aerial appearance), for every class and every roof form alike.
ROOF: dict[str, tuple[tuple[float, float, float], float]] = {
    "shingle_charcoal": ((0.24, 0.24, 0.25), 0.03),
    "shingle_grey": ((0.44, 0.43, 0.41), 0.04),
    "shingle_brown": ((0.40, 0.32, 0.25), 0.04),
    "shingle_tan": ((0.56, 0.49, 0.39), 0.04),
    "shingle_green": ((0.27, 0.34, 0.28), 0.03),
    "shingle_black": ((0.14, 0.14, 0.15), 0.02),
    "clay_tile": ((0.62, 0.34, 0.24), 0.05),
    "slate": ((0.31, 0.35, 0.41), 0.03),
    "metal_white": ((0.80, 0.80, 0.78), 0.04),
    "metal_grey": ((0.60, 0.61, 0.62), 0.04),
    "metal_red": ((0.52, 0.21, 0.18), 0.04),
    "metal_green": ((0.25, 0.40, 0.31), 0.04),
    "metal_blue": ((0.26, 0.34, 0.46), 0.04),
    "membrane_white": ((0.86, 0.86, 0.84), 0.04),
    "membrane_grey": ((0.62, 0.62, 0.61), 0.05),
    "gravel": ((0.56, 0.54, 0.50), 0.05),
    "tar": ((0.20, 0.20, 0.21), 0.02),
}
#: Mixture weights of :data:`ROOF` (shingle most common, as on North American roofs of all kinds).
ROOF_WEIGHTS: dict[str, float] = {
    "shingle_charcoal": 3.0, "shingle_grey": 3.0, "shingle_brown": 2.0, "shingle_tan": 1.0,
    "shingle_green": 0.7, "shingle_black": 1.0, "clay_tile": 0.8, "slate": 0.8,
    "metal_white": 0.7, "metal_grey": 1.0, "metal_red": 0.5, "metal_green": 0.5, "metal_blue": 0.4,
    "membrane_white": 1.2, "membrane_grey": 1.0, "gravel": 1.0, "tar": 1.0,
}
#: Wall finishes (siding, stucco, brick, concrete), for every class alike.
WALL: dict[str, tuple[tuple[float, float, float], float]] = {
    "white": ((0.86, 0.85, 0.81), 0.03), "cream": ((0.84, 0.79, 0.65), 0.04),
    "beige": ((0.74, 0.67, 0.55), 0.04), "grey": ((0.60, 0.60, 0.60), 0.05),
    "blue_grey": ((0.50, 0.56, 0.62), 0.04), "sage": ((0.55, 0.60, 0.50), 0.04),
    "yellow": ((0.82, 0.74, 0.48), 0.04), "brick": ((0.55, 0.28, 0.21), 0.04),
    "brown": ((0.45, 0.35, 0.27), 0.04), "concrete": ((0.66, 0.65, 0.61), 0.05),
    "dark": ((0.28, 0.28, 0.30), 0.03),
}
#: Rooftop equipment (HVAC housings, stair and lift boxes): galvanised and painted metal, render.
DETAIL: dict[str, tuple[tuple[float, float, float], float]] = {
    "galvanised": ((0.70, 0.71, 0.72), 0.04), "grey": ((0.52, 0.53, 0.55), 0.05),
    "white": ((0.84, 0.84, 0.82), 0.03), "beige": ((0.72, 0.68, 0.58), 0.04),
}
#: Parapet copings, fire walls, eaves trim.
TRIM: dict[str, tuple[tuple[float, float, float], float]] = {
    "concrete": ((0.66, 0.65, 0.62), 0.05), "metal": ((0.55, 0.56, 0.57), 0.05),
    "white": ((0.85, 0.85, 0.83), 0.03), "dark": ((0.25, 0.25, 0.26), 0.03),
    "brick": ((0.52, 0.27, 0.21), 0.04),
}
#: Ground materials (names as :data:`scmp_sim.sim.look.ground_cover.MATERIALS`) -> palettes.
GROUND: dict[str, dict[str, tuple[tuple[float, float, float], float]]] = {
    "grass": {"green": ((0.30, 0.40, 0.20), 0.04), "dry": ((0.50, 0.48, 0.32), 0.05),
              "lush": ((0.22, 0.36, 0.16), 0.03)},
    "lawn": {"green": ((0.27, 0.42, 0.19), 0.04), "dry": ((0.47, 0.47, 0.30), 0.05),
             "lush": ((0.20, 0.38, 0.15), 0.03)},
    "street": {"asphalt": ((0.33, 0.33, 0.34), 0.04), "worn": ((0.42, 0.42, 0.41), 0.04)},
    "sidewalk": {"concrete": ((0.66, 0.65, 0.62), 0.04)},
    "driveway": {"concrete": ((0.62, 0.61, 0.58), 0.05), "asphalt": ((0.30, 0.30, 0.31), 0.04)},
    "parking": {"asphalt": ((0.30, 0.30, 0.31), 0.04), "worn": ((0.40, 0.40, 0.40), 0.04)},
    "marking": {"white": ((0.88, 0.88, 0.86), 0.03), "yellow": ((0.85, 0.75, 0.30), 0.04)},
    "soil": {"soil": ((0.45, 0.37, 0.27), 0.04), "bark": ((0.36, 0.26, 0.18), 0.04)},
    "path": {"concrete": ((0.64, 0.63, 0.60), 0.04), "pavers": ((0.58, 0.46, 0.38), 0.04)},
    # under a footprint (seen only where a render leaves a gap, e.g. under an eave): slab
    "building": {"slab": ((0.55, 0.54, 0.52), 0.04)},
}
#: Tree crowns.
TREE: dict[str, tuple[tuple[float, float, float], float]] = {
    "green": ((0.18, 0.31, 0.14), 0.03), "light": ((0.27, 0.40, 0.17), 0.03),
    "dark": ((0.11, 0.20, 0.11), 0.02), "blue_green": ((0.14, 0.25, 0.19), 0.02),
    "autumn": ((0.46, 0.34, 0.15), 0.05),
}
TREE_WEIGHTS: dict[str, float] = {"green": 4, "light": 2, "dark": 3, "blue_green": 1.5, "autumn": 0.5}

#: Per roofs.SURFACES kind: (palettes, weights). 'roof_b' (the second half of a duplex's roof)
#: draws from the roof palettes on its own, as two owners re-roof at different times.
SURFACE_PALETTES = {
    "wall": (WALL, None), "roof": (ROOF, ROOF_WEIGHTS), "roof_b": (ROOF, ROOF_WEIGHTS),
    "detail": (DETAIL, None), "trim": (TRIM, None),
}


def draw_colours(rng: np.random.Generator, palettes: dict, weights: Sequence[dict[str, float] | None] | dict | None,
                 n: int | None = None) -> np.ndarray:
    """RGB (n, 3) in [0.03, 0.97]: a palette drawn per entry from the mixture ``weights`` (one
    dict for all ``n`` entries, or one per entry; None: all palettes alike), its colour times a
    log-normal lightness (sd 0.12) plus noise of the palette's sd, mostly common to the three
    channels (greys stay grey)."""
    names = list(palettes)
    base = np.array([palettes[k][0] for k in names], dtype=float)
    sd = np.array([palettes[k][1] for k in names], dtype=float)
    if weights is None or isinstance(weights, dict):
        if n is None:
            raise ValueError("draw_colours: give n with a single mixture")
        r = np.ones(len(names)) if weights is None else np.array([float(weights.get(k, 0.0)) for k in names])
        pick = rng.choice(len(names), size=n, p=r / r.sum())
    else:
        n = len(weights)
        rows: dict[int, np.ndarray] = {}
        w = np.empty((n, len(names)))
        for j, wt in enumerate(weights):
            if id(wt) not in rows:
                r = np.ones(len(names)) if wt is None else np.array([float(wt.get(k, 0.0)) for k in names])
                rows[id(wt)] = np.cumsum(r / r.sum())
            w[j] = rows[id(wt)]
        pick = np.minimum((rng.random(n)[:, None] > w).sum(axis=1), len(names) - 1)
    grey = rng.normal(0.0, 1.0, (n, 1)) + rng.normal(0.0, 0.35, (n, 3))
    rgb = base[pick] * rng.lognormal(0.0, 0.12, n)[:, None] + grey * sd[pick][:, None]
    return np.clip(rgb, 0.03, 0.97)


def surface_colours(rng: np.random.Generator, n: int, surfaces: Sequence[str]) -> np.ndarray:
    """(n, len(surfaces), 3) RGB 0..1: per building one colour per surface kind, each drawn
    from that kind's palettes (:data:`SURFACE_PALETTES`), the same for every class. A duplex's
    second roof half ('roof_b') matches its first half in 60 % of buildings (an estimate: two
    owners often pick the same covering)."""
    out = np.empty((n, len(surfaces), 3))
    for j, s in enumerate(surfaces):
        pal, w = SURFACE_PALETTES[s]
        out[:, j] = draw_colours(rng, pal, w, n)
    if "roof" in surfaces and "roof_b" in surfaces:
        a, b = list(surfaces).index("roof"), list(surfaces).index("roof_b")
        same = rng.random(n) < 0.6
        out[same, b] = np.clip(out[same, a] * rng.lognormal(0.0, 0.04, (int(same.sum()), 1)), 0.03, 0.97)
    return out


def ground_palette(rng: np.random.Generator | None, materials: Sequence[str]) -> np.ndarray:
    """(len(materials), 3) RGB 0..1: one colour per ground material for a scene or an image
    (None: each material's first palette, undisturbed)."""
    out = np.empty((len(materials), 3))
    for j, m in enumerate(materials):
        pal = GROUND.get(m) or GROUND["grass"]
        if rng is None:
            out[j] = next(iter(pal.values()))[0]
        else:
            out[j] = draw_colours(rng, pal, None, 1)[0]
    return out
