"""Viewers of a run's event stream (scmp_sim.mission.events): the live meshcat view and the static HTML."""
