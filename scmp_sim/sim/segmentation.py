"""Segmentation labels of rendered frames (the :class:`scmp_sim.vehicle.CameraFrame` convention).

A segmentation image holds, per pixel, the building's index into ``city.buildings`` (>= 0) or
one of the labels below. :mod:`scmp_sim.sim.scene` maps PyBullet's body ids to them and
:mod:`scmp_sim.sim.camera` reads them; both import them from here (and ``scene`` re-exports
them, where they were first defined).
"""

SKY = -1      # nothing hit (sky / none)
GROUND = -2   # the ground slab
UAV = -3      # the UAV's own visual body
CLUTTER = -4  # trees, garages and sheds of the city look: seen, never a labelled building
