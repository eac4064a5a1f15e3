"""Segmentation labels of camera frames (the :class:`scmp_sim.vehicle.CameraFrame` convention).

A frame's segmentation image holds, per pixel, the index of the building seen there into
``city.buildings`` (>= 0) or one of the labels below. They live beside the frame type, not in the
simulator that renders them, because what reads a frame (``scmp_sim.sensing.exposure_meter``, the
data generator's labels, the tests) reads them too: :mod:`scmp_sim.sim.scene` maps PyBullet's
body ids to them and :mod:`scmp_sim.sim.camera` fills the ground and sky with them.

Imports nothing (constants only).
"""

SKY = -1      # nothing hit (sky / none)
GROUND = -2   # the ground (slab or computed ground plane)
UAV = -3      # the UAV's own visual body
CLUTTER = -4  # trees, garages and sheds of the city look: seen, never a labelled building
