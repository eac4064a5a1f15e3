"""The paper's Section V.B evaluation (``scmp-sim experiment``): conditions, sweeps, tables.

Conditions (:mod:`~scmp_sim.experiments.conditions`) become sweep tasks
(:mod:`~scmp_sim.experiments.tasks`) run on an executor into a resumable results file
(:mod:`~scmp_sim.experiments.sweep`); the driver (:mod:`~scmp_sim.experiments.driver`) turns the
file into CSV/JSON and the tables (:mod:`~scmp_sim.experiments.tables`). See README.md.

Nothing is imported here: a sweep worker that runs grid tasks loads only what they need.
"""
