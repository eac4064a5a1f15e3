"""The MAVLink link: :class:`~scmp_sim.mavlink.vehicle.MavlinkVehicle` (a real or simulated
aircraft over MAVLink 2, implementing :class:`scmp_sim.vehicle.Vehicle`) and the SITL endpoint
(:mod:`scmp_sim.mavlink.sitl`, ``scmp-sim sitl``) that puts the PyBullet M100 behind MAVLink.
Which link a mission flies is chosen in one place, the link registry (:func:`scmp_sim.links.open_vehicle`).

Importing this package sets ``MAVLINK20=1`` in the environment: pymavlink picks its MAVLink 1 or 2
dialect modules from that variable when a connection is opened, and the gimbal manager messages
exist only in MAVLink 2. See README.md in this folder for the contract.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
