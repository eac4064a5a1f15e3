"""The knobs of a rendered data set: its classes, the label rule, the pose ranges, the appearance.

* :data:`CLASSES` / :data:`CLASS_ID`: the detector's classes (ids 0..3, the order of
  :data:`perception.types.CLASS_NAMES`): ``sparse`` (houses), ``medium`` (duplexes), ``dense``
  (apartments), ``commercial`` (:attr:`BuildingClass.OBSTACLE`: commercial, industrial, anything
  non-residential). Ignored buildings (sheds, garages, slivers) have no class id: they are drawn
  as clutter and never labelled.
* :class:`LabelRule`: which visible buildings get a box, and which become ignore regions.
* :class:`PoseRanges`: the camera pose draws.
* :class:`Appearance`: the domain-randomisation knobs.

Why the label rule's 400 px floor (the same for every split): under it a house is a few pixels
of colour (in the oblique views most of a frame's buildings, far away), which a detector of
this size does not find reliably: with a 256 px floor a detector part-trained on these frames
missed (IoU < 0.5) 43 % of the Portland boxes of 256-400 px, 10 % of those of 400-800 px and
under 2 % of larger ones. 400 px is a 13 m house about 100 m away seen from 45 m up, beyond the
planner's view radius (3 cells, 30 m); DetectorPerception cuts at 150 m. Why ignore regions
(classed buildings the rule drops that still show ``ignore_min_pixels`` pixels): without them
training calls a 390 px house background and a 400 px one a house, which made the detector
hesitate on every house near the floor (recall 0.72 on Portland boxes of 400-600 px, 0.96-0.98
above), and the evaluation called a detection of a real, visible house a false alarm.

Imports: the standard library, :mod:`perception.types` and :mod:`scmp_sim.world.city` only,
so that :class:`LabelRule` is cheap to import (the perception bench and tests use it).
"""

from __future__ import annotations

from dataclasses import dataclass

from perception.types import CLASS_NAMES
from scmp_sim.world.city import BuildingClass

#: Detector classes, in class-id order (perception's list: one home).
CLASSES: tuple[str, ...] = CLASS_NAMES
#: BuildingClass -> class id (ignored buildings have none: never labelled).
CLASS_ID: dict[BuildingClass, int] = {
    BuildingClass.SPARSE: 0, BuildingClass.MEDIUM: 1, BuildingClass.DENSE: 2, BuildingClass.OBSTACLE: 3}


@dataclass(frozen=True)
class LabelRule:
    """Which visible buildings get a box: at least ``min_pixels`` visible pixels, and visible
    pixels at least ``min_fill`` of the tight box's area (see the module docstring for why 400).
    A classed building that fails the rule but shows at least ``ignore_min_pixels`` pixels is an
    ignore region ("don't care", as KITTI's DontCare or COCO's crowd boxes): it is really there,
    so a detection on it is neither a hit nor a false alarm, and training does not teach the
    model to call it background."""

    min_pixels: int = 400
    min_fill: float = 0.3
    ignore_min_pixels: int = 16


@dataclass(frozen=True)
class PoseRanges:
    """Camera pose draws (uniform ranges): altitude above ground (m), gimbal pitch (deg, -90
    straight down), horizontal FOV (deg; the Z3's wide end is 92); the camera stays
    ``clearance_m`` above every roof within ``clearance_radius_m``."""

    altitude_m: tuple[float, float] = (20.0, 120.0)
    pitch_deg: tuple[float, float] = (-90.0, -30.0)
    hfov_deg: tuple[float, float] = (70.0, 92.0)
    clearance_m: float = 8.0
    clearance_radius_m: float = 15.0


@dataclass(frozen=True)
class Appearance:
    """Domain-randomisation knobs. ``randomise=False``: the simulator's default colours (clutter
    in fixed greens and greys), fixed light, no post-processing but the JPEG encoding (quality
    ``jpeg_quality[1]``). The city look (default) draws every building's colours from one
    distribution whatever its class (:mod:`scmp_sim.sim.look.materials`); ``cross_class``, the class
    palettes and the clutter densities apply to the plain look only."""

    randomise: bool = True
    look: str = "city"                 # the scene's look (scmp_sim.sim.scene.LOOKS); "plain": class colours
    look_pool: int = 32                # city look: colour draws per scene, one picked per building per image
    colours: str = "drawn"             # city look: "drawn"; "permuted": each building takes the colours a building
                                       # of another class drew; "single": every building's from one palette per surface
    shadow_strength: tuple[float, float] = (0.30, 0.60)   # city look: share of light a shadow takes
    grain: tuple[float, float] = (0.04, 0.10)              # city look: ground grain amplitude
    cross_class: float = 0.0           # share of buildings coloured from all palettes (class not inferable)
    shadow_prob: float = 0.0           # TinyRenderer shadow maps only add a straight-edged band artefact
    light_elevation_deg: tuple[float, float] = (25.0, 85.0)
    blur_prob: float = 0.5
    blur_sigma: tuple[float, float] = (0.3, 1.3)
    noise_sigma: tuple[float, float] = (0.0, 7.0)
    brightness: tuple[float, float] = (-25.0, 25.0)
    contrast: tuple[float, float] = (0.75, 1.25)
    haze_prob: float = 0.5
    jpeg_quality: tuple[int, int] = (40, 95)
    trees_per_ha: float = 4.0          # clutter placed once per source scene
    patches_per_ha: float = 1.5
