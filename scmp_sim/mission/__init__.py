"""The mission: the closed loop that flies a planner's trajectory with a Vehicle and a Perception
(:mod:`~scmp_sim.mission.loop`), its settings and result (``config``), the planner's belief
(``belief``), the event stream it publishes (``events``) and the grid replay that publishes the
same events without a simulator (``replay``). See README.md in this folder."""
