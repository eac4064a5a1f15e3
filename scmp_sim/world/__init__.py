"""Worlds: cities of buildings (real or synthetic), their grids for the planner and meshes.

Data flows one way: source files -> :class:`City` (buildings in local ENU metres) ->
:func:`discretise` (planner grid) and :mod:`.mesh` (trimesh meshes for the simulator).
"""
