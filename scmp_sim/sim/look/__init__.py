"""What the render clients show of a city beyond its collision meshes: the 'city' look.

The city model (:mod:`scmp_sim.world`) is buildings, classes, heights, grids, private areas and
the camera risk model; what a building or the ground *looks like* lives here, beside the renderer
that draws it (:mod:`scmp_sim.sim.scene`, :mod:`scmp_sim.sim.camera`), so that nothing the
planner or the risk model reads depends on appearance.

* :mod:`.city_look`: one city's look (:class:`~.city_look.CityLook`: roof specs, ground cover,
  height raster), the OBJ files and colour atlases of the render clients, the numba pass that
  colours the ground and casts the sun's shadows, the frustum test.
* :mod:`.roofs`: roof forms by building type and their render geometry (gable, hip, skillion,
  flat with parapet and rooftop equipment), per-class probabilities in ``roof_types.toml``.
* :mod:`.ground_cover`: the ground's material raster (lawns, streets, sidewalks, driveways,
  parking with stalls, soil) and seeded trees, cached on disk by content hash.
* :mod:`.materials`: the colour palettes (one distribution for every class) and the one colour
  draw (:func:`~.materials.draw_colours`) that the data generator's plain look uses too.

May import: :mod:`scmp_sim.world` (city, footprints, private areas), :mod:`scmp_sim.schema`,
:mod:`scmp_sim.resources`; numpy, numba, shapely, cv2, mapbox_earcut. Never pybullet (the scene
loads what this package writes) and never the rest of :mod:`scmp_sim.sim`. This file imports
nothing.
"""
