"""The embedded default worlds: what ``scmp-sim plan`` and ``scmp-sim run`` fly without a world
file, and :func:`load_world`, the one loader of "a world name, a world file or the default".

Both defaults are the same seeded synthetic 500 m x 500 m city on a 50x50x10 grid of 10 m cells
(:mod:`scmp_sim.world.synthetic`, no data directory needed), crossed corner to corner:
- ``plan``'s grid default: layer 0, R 3, ER 0.5;
- ``run``'s flight default: 15 m up (grid layer 1), ER 0.3 (the paper's Table I low exploration
  rate: a third of the regions found online), planned against the camera risk model
  (``[risk] model = "camera"``: what the 4K nadir camera resolves of the yards, about 160 px/m
  at 15 m, "recognise"), so SC-MP both detours and reconfigures the camera on the way.

Imports: :mod:`scmp_sim.world.scenario`.
"""

from __future__ import annotations

from scmp_sim.world.scenario import Scenario, load_scenario, scenario_from_dict

#: ``scmp-sim run``'s default: grid layer flown and exploration rate.
FLIGHT_LAYER = 1
FLIGHT_ER = 0.3


def grid_default_data(seed: int = 0) -> dict:
    """``scmp-sim plan``'s embedded world as world-file data (the schema of world/scenario.py)."""
    return {"name": f"synthetic-default-{seed}",
            "description": "embedded default: a synthetic city (no data directory needed)",
            "source": {"kind": "synthetic", "seed": seed, "size_m": [500, 500]},
            "grid": {"cell_size": 10.0, "shape": [50, 50, 10], "origin": [0.0, 0.0], "start": [0, 0, 0],
                     "goal": [49, 49, 0]},
            "mission": {"delta": 0.125, "view_radius": 3, "exploration_rate": 0.5, "seed": seed}}


def flight_default_data(seed: int = 0) -> dict:
    """``scmp-sim run``'s embedded world: the grid default flown on layer 1 at ER 0.3."""
    d = grid_default_data(seed)
    d["grid"]["start"] = [0, 0, FLIGHT_LAYER]
    d["grid"]["goal"] = [49, 49, FLIGHT_LAYER]
    d["mission"]["exploration_rate"] = FLIGHT_ER
    d["risk"] = {"model": "camera"}
    return d


def load_world(world: str | None, data_dir: str | None = None, seed: int = 0, *,
               flight: bool = True, risk_model: str | None = None, check_endpoints: bool = True,
               sensing: str | None = None, **noise) -> Scenario:
    """The scenario of ``world`` (a name under worlds/ or a world file), or, for None or
    ``'default'``, the embedded default of seed ``seed``: the flight default (``flight=True``,
    ``scmp-sim run``) or the grid default (``scmp-sim plan``). Bad input raises a one-line
    :class:`~scmp_sim.world.city.WorldDataError`; ``check_endpoints`` False loads a world whose
    start or goal is not free, to be described (``Scenario.blocked_endpoints``); ``sensing``: the
    grid sensing model (None: the world file's, else its risk model's); ``noise``: the noise
    settings of :func:`~scmp_sim.world.scenario.scenario_from_dict` (``noise_model``,
    ``noise_weight``, ``time_of_day``)."""
    if world and world != "default":
        return load_scenario(world, data_dir, risk_model=risk_model, check_endpoints=check_endpoints, sensing=sensing,
                             **noise)
    if flight:
        return scenario_from_dict(flight_default_data(seed), "default",
                                  f"<embedded synthetic city, seed {seed}, layer {FLIGHT_LAYER}>", None,
                                  risk_model=risk_model, check_endpoints=check_endpoints, sensing=sensing, **noise)
    return scenario_from_dict(grid_default_data(seed), "default", f"<embedded synthetic city, seed {seed}>", None,
                              risk_model=risk_model, check_endpoints=check_endpoints, sensing=sensing, **noise)
