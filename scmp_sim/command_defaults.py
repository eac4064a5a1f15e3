"""The default entry of every extension axis, per command family: the one place they are set.

An axis (planner, perception kind, link, risk model, grid sensing model) is a registry owned by
its layer (:data:`planner.online.PLANNERS`, :data:`scmp_sim.sensing.factory.PERCEPTIONS`,
:data:`scmp_sim.assembly.LINKS`, :data:`scmp_sim.world.risk_model.RISK_MODELS`,
:data:`planner.sensing.SENSING_MODELS`). What a command
uses when its option is not given is chosen here, per family of commands, with the reason; the
commands, the experiments and the benchmarks read it from here, and tests/test_registries.py
checks that every name below resolves in its registry. A world file's own default (its ``[risk]
model`` when absent: ``sphere``, the paper's) is the world layer's,
:data:`scmp_sim.world.risk_model.DEFAULT_RISK_MODEL`.

Names only (no registry is imported): the command line's ``--help`` stays fast.

Imports: the standard library.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AxisDefaults:
    """One command family's defaults. planners: what it flies unless ``--planner(s)`` says
    otherwise (the first is the single planner of a one-planner command); perception, link: the
    same for ``--perception`` / ``--link`` (None: the family takes no such option); risk_model:
    ``--risk-model``'s default (None: the world file's ``[risk] model``); sensing: ``--sensing``'s
    default (None: the world file's ``[mission] sensing``, else its risk model's); noise_model:
    ``--noise-model``'s default (None: the risk model's, ``scmp_sim.world.noise.default_noise_model``:
    the spherical noise model wherever the risk model is one of yards, the camera model, none under
    the paper's sphere model)."""

    planners: tuple[str, ...]
    perception: str | None = None
    link: str | None = None
    risk_model: str | None = None
    noise_model: str | None = None
    sensing: str | None = None

    @property
    def planner(self) -> str:
        return self.planners[0]


#: ``scmp-sim run``, ``bench run``, ``bench sil``: one closed-loop mission. SC-MP with the shipped
#: detector in the loop over the simulator: the product's main job; the risk model is the world's
#: (the embedded default world plans with the camera model).
FLIGHT = AxisDefaults(planners=("SC-MP",), perception="yolo", link="sim")

#: ``scmp-sim plan``: one grid mission, SC-MP, on the world's own risk model.
PLAN = AxisDefaults(planners=("SC-MP",))

#: ``experiment table1|table2|fig3``: the paper's Section V.B planners and EXACT as the upper
#: reference, on random voxel worlds, which have no yards: the paper's sphere model, its
#: view-radius sensing and no noise model only (the paper-code profile too).
GRID_EXPERIMENT = AxisDefaults(planners=("SC", "PP", "SC-MP", "EXACT"), risk_model="sphere", sensing="radius",
                               noise_model="none")

#: ``experiment ablation``: the paper's three methods (EXACT is no part of Table I).
ABLATION = AxisDefaults(planners=("SC", "PP", "SC-MP"), risk_model="sphere", sensing="radius", noise_model="none")

#: ``experiment NAME --sim``: each grid episode's mission flown in the simulator. The oracle
#: senses as the grid model does, so the comparison isolates physics and the camera coupling
#: (``--perception yolo`` adds the detector); the listed worlds keep their own risk model.
SIM_EXPERIMENT = AxisDefaults(planners=("SC", "PP", "SC-MP", "EXACT"), perception="oracle", link="sim")

#: ``experiment city``: real cities under the camera risk model (what the gimbal camera resolves
#: of each yard) and the noise model (what residents hear at it: issue 25's new defaults), all four
#: planners on the grid, sensing with the risk model's own sensing model
#: (``camera`` under the camera model, what the camera can find; ``radius`` under ``--risk-model
#: sphere``); ``--sim K`` flies SC-MP and PP with the shipped detector, the product's own loop,
#: beside them.
CITY_EXPERIMENT = AxisDefaults(planners=("SC", "PP", "SC-MP", "EXACT"), perception="yolo", link="sim",
                               risk_model="camera", noise_model="spherical")
CITY_SIM_PLANNERS = ("SC-MP", "PP")

#: Every family, by the name tests and help texts use.
FAMILIES = {"flight": FLIGHT, "plan": PLAN, "grid-experiment": GRID_EXPERIMENT, "ablation": ABLATION,
            "sim-experiment": SIM_EXPERIMENT, "city-experiment": CITY_EXPERIMENT}
