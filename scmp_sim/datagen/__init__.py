"""Simulator-generated training data for the YOLO building detector (issue 'Perception').

Worlds in, a YOLO data set out: random UAV camera poses over each world, rendered with
PyBullet's TinyRenderer, one box per visible building taken from the segmentation mask, and
domain randomisation so that a detector learns buildings rather than one palette. The contract
(what a data set contains, the label rule, ignore regions, determinism) and the modules are in
``README.md`` beside this file; :func:`scmp_sim.datagen.dataset.generate_dataset` is the entry
point.

This package file imports nothing, so that :mod:`scmp_sim.datagen.settings` (the label rule)
stays cheap to import.
"""
