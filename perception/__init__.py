"""Perception: camera frames + camera pose in, detected private regions out (torch + opencv).

- :mod:`perception.detector`: the plain-torch YOLO building detector (model, loss, NMS, data,
  train, evaluate, weights modules beside it); weights ship in ``perception/weights/``.
- :mod:`perception.localise` and :mod:`perception.fusion`: monocular localisation of boxes into
  the planner's grid and fusion across frames.
- :mod:`perception.types`: the shared types (class names, ``BoxDetection``, ``RegionUpdate``,
  the ``Perception`` protocol), numpy only; :mod:`perception.api` re-exports them beside
  ``DetectorPerception``.
Nothing here imports PyBullet or scmp_sim; the simulator's ground-truth oracle lives in
``scmp_sim.sensing.oracle``.
"""
