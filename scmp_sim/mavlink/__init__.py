"""The MAVLink link: :class:`~scmp_sim.mavlink.vehicle.MavlinkVehicle` (a real or simulated
aircraft over MAVLink 2, implementing :class:`scmp_sim.vehicle.Vehicle`) and the SITL endpoint
(:mod:`scmp_sim.mavlink.sitl`, ``scmp-sim sitl``) that puts the PyBullet M100 behind MAVLink.

Importing this package sets ``MAVLINK20=1`` in the environment: pymavlink picks its MAVLink 1 or 2
dialect modules from that variable when a connection is opened, and the gimbal manager messages
exist only in MAVLink 2. See README.md in this folder for the contract.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

SIM_ONLY_OPTIONS = ("cache_dir", "control_hz", "renderer", "integrator", "resolution", "wind", "airframe")


def open_vehicle(link: str, scenario, *, connect: str | None = None, video: str | None = None, **kw):
    """The vehicle a mission flies: ``link='sim'`` -> a SimVehicle standing at the scenario's
    start column (``scmp_sim.sim.vehicle.sim_vehicle_for(scenario, **kw)``; ``connect`` and
    ``video`` must be None); ``link='mavlink'`` -> a connected
    :class:`~scmp_sim.mavlink.vehicle.MavlinkVehicle` on ``connect`` (a connection string,
    :func:`scmp_sim.mavlink.link.parse_connection`), positions in the scenario's local ENU frame
    through its GeoFrame, camera frames from ``video`` (a cv2.VideoCapture URL or device; None:
    capture() raises). Simulator-only keywords (``SIM_ONLY_OPTIONS``: cache_dir, control_hz,
    renderer, ...) are ignored for 'mavlink' so a caller can pass the same options to both;
    other keywords go to MavlinkVehicle (signing_key, link_timeout_s, ...).

    Raises :class:`scmp_sim.vehicle.VehicleError` (one line) for an unknown link, a bad
    connection string, or a vehicle that does not answer.
    """
    from ..vehicle import VehicleError

    if link == "sim":
        if connect is not None or video is not None:
            raise VehicleError("--connect and --video are for --link mavlink; the simulator needs neither")
        from ..sim.vehicle import sim_vehicle_for

        return sim_vehicle_for(scenario, **kw)
    if link == "mavlink":
        if not connect:
            raise VehicleError("--link mavlink needs --connect (e.g. udpin:127.0.0.1:14550)")
        from .vehicle import MavlinkVehicle

        for k in SIM_ONLY_OPTIONS:
            kw.pop(k, None)
        return MavlinkVehicle.for_scenario(scenario, connect, video=video, **kw)
    raise VehicleError(f"unknown link {link!r}: use 'sim' or 'mavlink'")
