"""Perception: camera frames + camera pose in, detected private regions out (torch + opencv).

Not built yet: the detector and monocular localisation arrive with a later issue. The grid-level
experiments use the view-radius sensing model of :mod:`planner.episode` instead.
"""
