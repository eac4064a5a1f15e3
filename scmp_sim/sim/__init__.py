"""The PyBullet simulator: the M100 airframe, rotor physics, flight controller, gimbal camera
and the city scene. Everything PyBullet-specific stays in this package; the mission code sees
only the :class:`scmp_sim.vehicle.Vehicle` protocol."""
