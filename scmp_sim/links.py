"""The link registry: how a mission reaches its aircraft, the one place a link name becomes a vehicle.

:data:`LINKS` (a :class:`planner.registry.Registry`) holds each link; an entry's factory is
``factory(scenario, *, connect, video, **options) -> Vehicle`` (:class:`scmp_sim.vehicle.Vehicle`)
and its capabilities (:class:`LinkTraits`) say what the link needs and whether its vehicle has
camera images, so a run is checked before anything connects. ``sim``: the PyBullet M100
(:func:`scmp_sim.sim.vehicle.sim_vehicle_for`); ``mavlink``: a MAVLink 2 aircraft
(:class:`scmp_sim.mavlink.vehicle.MavlinkVehicle`), a real one or ``scmp-sim sitl``.
:func:`open_vehicle` is what the composition root (:mod:`scmp_sim.assembly`) and ``scmp-sim
sitl`` call.

The vehicles' modules load only when a link is opened (pybullet and numba for the simulator,
pymavlink for MAVLink), so the command line lists the links in its help without loading them.

Imports: :mod:`planner.registry`, :mod:`scmp_sim.vehicle`; inside the factories
:mod:`scmp_sim.sim.vehicle` and :mod:`scmp_sim.mavlink.vehicle`.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.registry import Registry

from scmp_sim.vehicle import VehicleError

#: Options that only the simulator takes; dropped for a link whose vehicle is not the simulator
#: (``LinkTraits.sim_options`` False) so a caller can pass the same options to every link.
SIM_ONLY_OPTIONS = ("cache_dir", "control_hz", "renderer", "integrator", "resolution", "wind", "airframe",
                    "mesh_set", "split_render")


@dataclass(frozen=True)
class LinkTraits:
    """How a link reaches its aircraft. needs_connect: it needs a connection string
    (``--connect``); video_option: camera images come only from a ``--video`` stream (without
    one the vehicle has none: pose-only frames); sim_options: it takes the simulator's options
    (:data:`SIM_ONLY_OPTIONS`) and flies the scenario's own city (a pure grid world cannot be
    flown)."""

    needs_connect: bool
    video_option: bool
    sim_options: bool


def _sim_link(scenario, *, connect=None, video=None, **kw):
    if connect is not None or video is not None:
        raise VehicleError("--connect and --video are for --link mavlink; the simulator needs neither")
    # pybullet and numba: heavy, loaded only when the simulator flies
    from scmp_sim.sim.vehicle import sim_vehicle_for

    return sim_vehicle_for(scenario, **kw)


def _mavlink_link(scenario, *, connect=None, video=None, **kw):
    # pymavlink: heavy, loaded only when a MAVLink aircraft is flown (the package sets MAVLINK20=1 first)
    from scmp_sim.mavlink.vehicle import MavlinkVehicle

    return MavlinkVehicle.for_scenario(scenario, connect, video=video, **kw)


#: How a mission reaches its aircraft: factory(scenario, *, connect, video, **options) -> Vehicle.
LINKS: Registry[LinkTraits] = Registry("link", VehicleError, "--link", LinkTraits)
LINKS.register("sim", _sim_link, "the PyBullet M100 of scmp_sim.sim, standing at the world's start column",
               capabilities=LinkTraits(needs_connect=False, video_option=False, sim_options=True))
LINKS.register("mavlink", _mavlink_link, "a MAVLink 2 aircraft on --connect (a real one, or `scmp-sim sitl`)",
               capabilities=LinkTraits(needs_connect=True, video_option=True, sim_options=False))


def open_vehicle(link: str, scenario, *, connect: str | None = None, video: str | None = None, **kw):
    """The vehicle a mission flies over ``link`` (:data:`LINKS`): ``sim`` -> a SimVehicle
    standing at the scenario's start column (``scmp_sim.sim.vehicle.sim_vehicle_for(scenario,
    **kw)``: ``mesh_set`` or ``cache_dir``, ``control_hz``, ``renderer``, ...; ``connect`` and
    ``video`` must be None); ``mavlink`` -> a connected
    :class:`~scmp_sim.mavlink.vehicle.MavlinkVehicle` on ``connect`` (a connection string,
    :func:`scmp_sim.mavlink.link.parse_connection`), positions in the scenario's local ENU frame
    through its GeoFrame, camera frames from ``video`` (a cv2.VideoCapture URL or device; None: no
    images, capture() raises and the mission senses from pose-only frames, enough for the
    oracle). Simulator-only keywords (:data:`SIM_ONLY_OPTIONS`) are dropped for a link that does
    not take them; other keywords go to the link's vehicle (signing_key, link_timeout_s, ...).

    Raises :class:`scmp_sim.vehicle.VehicleError` (one line) for an unknown link, a missing or
    bad connection string, or a vehicle that does not answer.
    """
    entry = LINKS.get(link)
    traits = entry.capabilities
    if traits.needs_connect and not connect:
        raise VehicleError(f"--link {entry.name} needs --connect (e.g. udpin:127.0.0.1:14550)")
    if not traits.sim_options:
        for k in SIM_ONLY_OPTIONS:
            kw.pop(k, None)
    return entry(scenario, connect=connect, video=video, **kw)
