"""Colour palettes of the plain look's domain randomisation (``Appearance(look="plain")``, the
scene before issue 16). The draw of one colour per body from them is the city look's own
(:func:`scmp_sim.sim.look.materials.draw_colours`: a palette from a mixture, log-normal
lightness, a little chroma noise); the city look (the default) draws every class from the same
palettes (:mod:`scmp_sim.sim.look.materials`) instead of these class families.

Roofs (:data:`PALETTES`, mixed per class by :data:`CLASS_PALETTES`) come in disjoint hue
families: houses warm clay, brick and brown; medium density blue slate and navy; apartments
teal; commercial the achromatic whites, greys and tar black of flat roofs, with per-building
lightness and chroma variation. The class is meant to be inferable from what the camera sees on
any world: size and height do not carry it on real ones (on Portland the building=yes
'commercial' buildings and the small 'apartments' duplexes are house-sized), so the roof does,
as roof type and material do in aerial imagery. Ground: :data:`GROUND_PALETTES`; trees:
:data:`TREE_PALETTES`.

Imports nothing: data only.
"""

#: Roof / surface palettes: name -> (RGB 0..1, per-channel standard deviation).
PALETTES: dict[str, tuple[tuple[float, float, float], float]] = {
    # houses (sparse): warm clay / brick / brown shingle
    "terracotta": ((0.66, 0.31, 0.21), 0.05),
    "brick": ((0.55, 0.21, 0.17), 0.05),
    "brown": ((0.47, 0.28, 0.19), 0.04),
    # duplexes, terraces (medium): blue slate / painted blue metal
    "slate_blue": ((0.30, 0.39, 0.60), 0.05),
    "navy": ((0.20, 0.27, 0.50), 0.04),
    # apartments (dense): teal / verdigris membrane
    "teal": ((0.22, 0.52, 0.52), 0.05),
    "aqua_grey": ((0.38, 0.60, 0.62), 0.05),
    # commercial / industrial: achromatic flat roofs (white membrane, gravel greys, tar)
    "white": ((0.86, 0.86, 0.84), 0.05),
    "light_grey": ((0.66, 0.66, 0.65), 0.06),
    "asphalt_grey": ((0.42, 0.42, 0.43), 0.06),
    "tar_black": ((0.15, 0.15, 0.16), 0.03),
}
#: Per class id: palette mixture weights. The families are disjoint in hue (warm / blue / teal /
#: achromatic), with lightness and chroma varying within each, so that the class is inferable
#: from the roof on any world, also where the class does not follow from size (on Portland a
#: building=yes 'commercial' is house-sized, and a small 'apartments' duplex too).
CLASS_PALETTES: dict[int, dict[str, float]] = {
    0: {"terracotta": 1.0, "brick": 1.0, "brown": 1.0},
    1: {"slate_blue": 1.5, "navy": 1.0},
    2: {"teal": 1.5, "aqua_grey": 1.0},
    3: {"white": 1.0, "light_grey": 1.0, "asphalt_grey": 1.0, "tar_black": 0.7},
}
#: Ground and ground-patch palettes: grass greens, dry grass, soil, asphalt and concrete greys.
GROUND_PALETTES = {"grass": ((0.28, 0.42, 0.22), 0.05), "lush": ((0.20, 0.38, 0.16), 0.04),
                   "dry_grass": ((0.52, 0.50, 0.34), 0.05), "soil": ((0.45, 0.38, 0.28), 0.05),
                   "asphalt": ((0.33, 0.33, 0.34), 0.06), "concrete": ((0.58, 0.57, 0.55), 0.06)}
#: Tree crown palettes.
TREE_PALETTES = {"green": ((0.18, 0.32, 0.14), 0.04), "light": ((0.28, 0.42, 0.18), 0.04),
                 "dark": ((0.11, 0.20, 0.10), 0.03), "autumn": ((0.48, 0.36, 0.16), 0.06)}
#: Tree palette mixture weights (mostly mid and dark greens, a little autumn).
TREE_WEIGHTS = {"green": 4, "light": 2, "dark": 3, "autumn": 0.6}
