"""A run's outputs: the subscribers of its event stream (:mod:`scmp_sim.mission.events`).

Flight log (``flightlog``), privacy report and summary (``report``), video (``video``), the live
meshcat and static HTML views (``viewer/``), the progress bar (``progress``) and the output
directory rule (``files``). They receive every event in order and never call back into the
mission. See README.md in this folder.
"""
