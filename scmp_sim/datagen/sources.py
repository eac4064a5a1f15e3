"""The worlds a data set is rendered from: source specs, the default train / held-out sources.

Source specs (``sources`` of :func:`scmp_sim.datagen.dataset.generate_dataset`; see
:func:`load_source`):

* ``"synthetic:<seed>"``: ``synthetic_city(seed, (600, 600))`` (:data:`SYNTHETIC_SIZE_M`);
* ``"mixed:<seed>"``: that synthetic city with shares of its houses re-classed
  (:func:`mix_classes`, :data:`MIXED_SHARES`): class balancing, every class at every size;
* ``"random:<seed>"``: the paper's random 10x10x10 voxel world,
  ``grid_city(random_world(default_rng(seed), (10, 10, 10), 0.3, 0.1).world)`` (one 10 m box
  per occupied voxel; ``random:0`` is the ``random-10`` world);
* anything :func:`~scmp_sim.world.scenario.load_scenario` loads: a world name under
  ``worlds/`` (``"portland-gateway-100"``) or a world file path, with the data directory of
  :func:`data_dir_default` (``$SCMP_DATA_DIR``, else ``<repo>/../shared/data``);
* a :class:`~scmp_sim.world.city.City` object (tests, hand-made scenes).

Default sources keep training and held-out evaluation worlds apart (:func:`default_sources`):
train :data:`DEFAULT_TRAIN_SOURCES` (``mixed:0..39``, the class-mixed synthetic cities), any other split :data:`DEFAULT_VAL_WORLD` (``portland-gateway-100``, real OSM
buildings) when its data files are there, else :data:`FALLBACK_VAL_SOURCES`
(``synthetic:100..104``), with a warning and a note saying so.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from planner.generate import random_world
from scmp_sim.resources import data_dir_or_shared
from scmp_sim.schema import read_toml
from scmp_sim.world.city import BuildingClass, City, WorldDataError
from scmp_sim.world.mesh import grid_city
from scmp_sim.world.scenario import load_scenario, resolve_world
from scmp_sim.world.synthetic import synthetic_city

#: Size of the synthetic cities of "synthetic:<seed>" sources (east, north) m.
SYNTHETIC_SIZE_M = (600.0, 600.0)
#: The random voxel worlds of "random:<seed>" sources: the paper's Section V.B worlds.
RANDOM_SHAPE = (10, 10, 10)
RANDOM_CELL_M = 10.0
RANDOM_OBSTACLE_DENSITY = 0.3
RANDOM_PRIVATE_DENSITY = 0.1

#: Training worlds: the class-mixed synthetic cities 0..39 (see :data:`MIXED_SHARES`). The random
#: voxel worlds (10 m cubes of every class) are no longer among them: under the city look a class
#: is told by roof form, size and surroundings, which a cube world does not have.
DEFAULT_TRAIN_SOURCES: tuple[str, ...] = tuple(f"mixed:{i}" for i in range(40))
#: "mixed:<seed>": the synthetic city of that seed with these shares of its houses (sparse)
#: re-classed, drawn per building from a seeded generator: medium 20 %, dense 10 %, commercial
#: 15 %. Class balancing, and every class at every size: in the synthetic generator the class
#: follows from size (houses ~120 m2, apartments and shops 400-900 m2), in real cities it does
#: not (Portland's building=yes 'commercial' and small 'apartments' are house-sized), so a
#: detector trained on the plain synthetic cities learns size alone. A re-classed building takes
#: its new class's look whole (the city look draws roof form, parking and yard from the class):
#: a house re-classed commercial is a house-sized flat-roofed building on a parking lot, as
#: Portland's small building=yes shops and offices are.
MIXED_SHARES: dict[BuildingClass, float] = {BuildingClass.MEDIUM: 0.20, BuildingClass.DENSE: 0.10,
                                            BuildingClass.OBSTACLE: 0.15}
#: Held-out evaluation world: real OSM buildings of Portland (needs the data directory).
DEFAULT_VAL_WORLD = "portland-gateway-100"
#: Held-out worlds when the Portland data is absent: synthetic cities no training default uses.
FALLBACK_VAL_SOURCES: tuple[str, ...] = tuple(f"synthetic:{i}" for i in range(100, 105))


def data_dir_default(explicit: str | Path | None = None) -> Path:
    """The data directory: ``explicit`` (taken as given, even ''), else ``$SCMP_DATA_DIR``, else
    ``<repo>/../shared/data`` (:func:`scmp_sim.resources.data_dir_or_shared`)."""
    return Path(explicit) if explicit is not None else data_dir_or_shared()


def _world_data_present(world: str, ddir: Path) -> bool:
    """Whether every data file a world file names exists under ``ddir``."""
    try:
        doc = read_toml(resolve_world(world), WorldDataError)
    except WorldDataError:
        return False
    files = doc.get("source", {}).get("files", [])
    return all((ddir / f).is_file() for f in files)


def default_sources(split: str, data_dir: str | Path | None = None) -> tuple[list[str], str]:
    """(sources, note) for a split: 'train' -> :data:`DEFAULT_TRAIN_SOURCES`; any other split
    -> [:data:`DEFAULT_VAL_WORLD`] if its data files are present, else
    :data:`FALLBACK_VAL_SOURCES`, the note saying so (also warned)."""
    if split == "train":
        return list(DEFAULT_TRAIN_SOURCES), ""
    ddir = data_dir_default(data_dir)
    if _world_data_present(DEFAULT_VAL_WORLD, ddir):
        return [DEFAULT_VAL_WORLD], ""
    note = (f"{DEFAULT_VAL_WORLD} data not under {ddir}: held-out split {split!r} uses "
            f"{', '.join(FALLBACK_VAL_SOURCES)} instead")
    warnings.warn(note)
    return list(FALLBACK_VAL_SOURCES), note


@dataclass(frozen=True, eq=False)
class Source:
    """A loaded world spec: ``spec`` as given (or 'city:<name>'), the City."""

    spec: str
    city: City


def load_spec_name(spec: str | City) -> str:
    """The name a source spec is recorded under (its string; 'city:<name>' for a City)."""
    return f"city:{spec.name}" if isinstance(spec, City) else str(spec).strip()


def _seed_of(spec: str, arg: str) -> int:
    try:
        return int(arg)
    except ValueError:
        raise WorldDataError(f"source {spec!r}: the seed must be an integer") from None


def load_source(spec: str | City, data_dir: str | Path | None = None) -> Source:
    """A source spec (see the module docstring) -> :class:`Source`. Raises WorldDataError."""
    s = load_spec_name(spec)
    if isinstance(spec, City):
        return Source(s, spec)
    kind, sep, arg = s.partition(":")
    if sep and kind in ("synthetic", "mixed"):
        city = synthetic_city(_seed_of(s, arg), SYNTHETIC_SIZE_M)
        if kind == "mixed":
            city = mix_classes(city, _seed_of(s, arg))
    elif sep and kind == "random":
        world = random_world(np.random.default_rng(_seed_of(s, arg)), RANDOM_SHAPE,
                             RANDOM_OBSTACLE_DENSITY, RANDOM_PRIVATE_DENSITY).world
        city = grid_city(world, RANDOM_CELL_M)
    else:
        sc = load_scenario(s, data_dir_default(data_dir))
        city = sc.city if sc.city is not None else grid_city(sc.mission.world, sc.cell_size)
    if not city.modelled():
        raise WorldDataError(f"source {s!r}: no buildings to render")
    return Source(s, city)


def mix_classes(city: City, seed: int, shares: dict[BuildingClass, float] | None = None) -> City:
    """``city`` with shares of its SPARSE buildings re-classed (:data:`MIXED_SHARES`), one
    uniform draw per building from ``default_rng([seed, 0x3173])``; the rest unchanged."""
    shares = MIXED_SHARES if shares is None else shares
    rng = np.random.default_rng([int(seed), 0x3173])
    cum = np.cumsum([float(v) for v in shares.values()])
    if cum.size and cum[-1] > 1.0:
        raise ValueError(f"mix_classes: shares sum to {cum[-1]:g} > 1")
    targets = list(shares)
    out = []
    for b, u in zip(city.buildings, rng.random(len(city.buildings))):
        if b.cls is BuildingClass.SPARSE:
            k = int(np.searchsorted(cum, u, side="right"))
            if k < len(targets):
                b = replace(b, cls=targets[k])
        out.append(b)
    return replace(city, name=f"{city.name}-mixed", buildings=tuple(out))
