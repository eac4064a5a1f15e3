"""Sensing: what turns a camera frame (and pose) into region updates for the mission loop.

``factory.make_perception(kind, scenario)`` builds a :class:`perception.api.Perception`:
``'yolo'`` (the shipped detector + localisation + fusion, :mod:`perception`) or ``'oracle'``
(:class:`~scmp_sim.sensing.oracle.OraclePerception`, the grid model's view radius answered from
the scenario). See README.md in this folder.
"""
