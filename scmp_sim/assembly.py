"""The composition root: the one place that builds a run.

A run is a world (a :class:`~scmp_sim.world.scenario.Scenario`), a vehicle behind a link
(``sim``: the PyBullet M100; ``mavlink``: a MAVLink aircraft, real or ``scmp-sim sitl``), a
perception (``yolo`` or ``oracle``), a planner, an :class:`~scmp_sim.mission.events.EventBus`
with the chosen outputs subscribed, the exposure meter that measures every frame's privacy
exposure (``make_exposure_meter``), and the mission loop that flies it
(:func:`scmp_sim.mission.loop.run_mission`). ``scmp-sim run``, ``bench sil``, the ``experiment
--sim`` sweep workers and (for its vehicle) ``scmp-sim sitl`` all come through here::

    spec = RunSpec(planner="scmp", perception="yolo", link="sim")
    with assemble_run(scenario, spec) as run:       # perception, vehicle, event bus
        run.subscribe(FlightLog(out / "flight_log.jsonl"))
        result = run.fly()                           # MissionResult
    # leaving the block closes the bus (subscribers flush) and the vehicle

Callers that keep expensive parts between runs (a sweep worker's meshes and detector) or wrap
them (a benchmark's timers) pass them in (``mesh_set=``, ``perception=``, ``vehicle=``).

The names (planner, perception, link) are their registries' (:data:`planner.online.PLANNERS`,
:data:`scmp_sim.sensing.factory.PERCEPTIONS`, :data:`scmp_sim.links.LINKS`), the defaults the
flight family's (:data:`scmp_sim.command_defaults.FLIGHT`).

Imports: world, vehicle, links (sim, mavlink), sensing, mission (it is above them all); nothing
imports it but the commands, benchmarks and experiments.
"""

from __future__ import annotations

import math
import functools
from dataclasses import dataclass, field, replace

from scmp_sim import command_defaults, threads
from scmp_sim.errors import UserError
from scmp_sim.links import LINKS, open_vehicle
from scmp_sim.mission.config import MissionConfig, MissionResult, planner_name
from scmp_sim.mission.events import EventBus
from scmp_sim.mission.loop import check_sensing, run_mission
from scmp_sim.sensing.exposure_meter import ExposureMeter
from scmp_sim.sensing.factory import check_perception, kind_needs_images, make_perception
from scmp_sim.vehicle import has_camera

__all__ = ["LINKS", "Run", "RunSpec", "assemble_run", "check_flyable", "make_exposure_meter", "make_run_perception",
           "make_run_vehicle", "open_vehicle", "video_recorder"]


@dataclass(frozen=True)
class RunSpec:
    """What to fly, apart from the world: names as the command line takes them, checked and
    normalised on construction (``planner`` becomes the planner/online.py name, ``perception``
    lower case); a bad name is a one-line :class:`~scmp_sim.errors.UserError`.

    planner: scmp | pp | sc | exact | exact-nocam; perception: yolo | oracle; link: sim |
    mavlink, with ``connect`` / ``video`` / ``signing_key`` / ``connect_timeout_s`` (seconds to
    wait for the first heartbeat; default the vehicle's, 15 s) for MAVLink; ``cache_dir``,
    ``control_hz`` (a divisor of the 240 Hz physics), ``renderer``, ``split_render`` (camera
    frames rendered with a helper process; None: where the thread policy gives more than one
    core, :class:`~scmp_sim.sim.vehicle.SimVehicle`) for the simulator;
    ``weights`` / ``conf`` for YOLO; ``view_radius`` (cells) for the oracle (default the
    world's); ``seed`` draws the prior map, ``exploration_rate`` its share (default the world's).

    A perception that needs camera images (yolo) over ``link='mavlink'`` without ``video`` is
    refused here, before a detector is loaded or a vehicle opened (let alone armed); the oracle
    flies without video, from the pose in the telemetry.
    """

    planner: str = command_defaults.FLIGHT.planner
    perception: str = command_defaults.FLIGHT.perception
    link: str = command_defaults.FLIGHT.link
    connect: str | None = None
    video: str | None = None
    signing_key: str | None = None
    connect_timeout_s: float | None = None
    cache_dir: str | None = None
    control_hz: int | None = None
    renderer: str | None = None
    split_render: bool | None = None
    weights: str | None = None
    conf: float | None = None
    view_radius: float | None = None
    seed: int = 0
    exploration_rate: float | None = None
    config: MissionConfig = field(default_factory=MissionConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "planner", planner_name(self.planner))
        object.__setattr__(self, "perception", check_perception(self.perception))
        object.__setattr__(self, "link", LINKS.canonical(self.link))
        if self.signing_key and not LINKS.capabilities(self.link).needs_connect:
            raise UserError("--signing-key is for --link mavlink")
        if self.connect_timeout_s is not None:
            if not LINKS.capabilities(self.link).needs_connect:
                raise UserError(f"--connect-timeout is for --link mavlink (a link that connects); --link {self.link} "
                                "does not connect")
            if not (math.isfinite(self.connect_timeout_s) and self.connect_timeout_s > 0):
                raise UserError(f"--connect-timeout must be > 0 s, got {self.connect_timeout_s:g}")
        if self.control_hz is not None and (self.control_hz < 1 or 240 % self.control_hz):
            raise UserError(f"--control-hz must divide the 240 Hz physics rate, got {self.control_hz}")
        if self.exploration_rate is not None and not (0.0 <= self.exploration_rate <= 1.0):
            raise UserError(f"--exploration-rate must be in [0, 1], got {self.exploration_rate}")
        if not self.has_camera and kind_needs_images(self.perception):
            raise UserError(f"--perception {self.perception} needs camera images and --link {self.link} without --video "
                            "has none: give --video URL (e.g. the SITL's http://127.0.0.1:5800/video.mjpg) or use "
                            "--perception oracle, which needs only the pose from telemetry")

    @property
    def has_camera(self) -> bool:
        """Whether the spec's vehicle gives camera images: the simulator does; a link whose
        images come from a stream (``LinkTraits.video_option``: MAVLink) with ``video`` only."""
        return not LINKS.capabilities(self.link).video_option or bool(self.video)

    def with_(self, **changes) -> "RunSpec":
        return replace(self, **changes)


def _video_in_child(spec, path, kw: dict):
    """In a video process: the chase camera over a replica of the vehicle's scene, and the recorder."""
    # pybullet, numba (the replica scene) and imageio-ffmpeg: heavy, in the video process only
    from scmp_sim.outputs.video import VideoRecorder
    from scmp_sim.sim.chase import ChaseCamera
    from scmp_sim.sim.render_split import build_replica

    scene, renderer = build_replica(spec)
    return VideoRecorder(path, chase=ChaseCamera(scene, renderer), **kw)


def video_recorder(vehicle, path, *, separate: bool | None = None, **kw):
    """The run video's subscriber for ``vehicle`` (``kw`` go to
    :class:`~scmp_sim.outputs.video.VideoRecorder`: fps, size, ...): with the chase view of a
    simulated vehicle (none for a MAVLink aircraft). ``separate`` (default: where the thread
    policy gives this process more than one core, :mod:`scmp_sim.threads`): the recorder and its
    chase view run in a process of their own over a replica of the vehicle's scene
    (:class:`~scmp_sim.outputs.subscriber_process.SubscriberProcess`), beside the flight
    instead of after every pose of it: the same video, the chase view rendered by the same
    scene from the same poses."""
    # pybullet (the chase camera) and imageio-ffmpeg (the recorder): heavy, only when a run records
    from scmp_sim.outputs.subscriber_process import SubscriberProcess
    from scmp_sim.outputs.video import VideoRecorder
    from scmp_sim.sim.chase import chase_camera
    from scmp_sim.sim.render_split import replica_of

    scene, renderer = getattr(vehicle, "scene", None), getattr(vehicle, "renderer", None)
    if separate is None:
        separate = threads.POLICY is not None and threads.POLICY.parallel
    if not separate or scene is None or renderer is None:
        return VideoRecorder(path, chase=chase_camera(vehicle), **kw)
    return SubscriberProcess(functools.partial(_video_in_child, replica_of(scene, renderer), path, kw), "video")


def check_flyable(scenario) -> None:
    """A one-line UserError for a world with no city to fly in (a pure grid world)."""
    if scenario.city is None:
        raise UserError(f"world {scenario.name} is a pure grid world with no city to fly in; "
                        "use `scmp-sim plan` for it")


def make_run_perception(scenario, spec: RunSpec, detector=None):
    """The spec's perception for ``scenario`` (``detector``: shared YOLO weights)."""
    return make_perception(spec.perception, scenario, spec.weights, spec.conf, view_radius=spec.view_radius,
                           detector=detector)


def make_run_vehicle(scenario, spec: RunSpec, mesh_set=None):
    """The spec's vehicle for ``scenario`` (``mesh_set``: prebuilt city meshes for the simulator)."""
    if LINKS.capabilities(spec.link).sim_options:
        check_flyable(scenario)
    kw = {"signing_key": spec.signing_key} if spec.signing_key else {}
    if spec.connect_timeout_s is not None:
        kw["connect_timeout_s"] = spec.connect_timeout_s
    if mesh_set is not None:
        kw["mesh_set"] = mesh_set
    return open_vehicle(spec.link, scenario, connect=spec.connect, video=spec.video, cache_dir=spec.cache_dir,
                        control_hz=spec.control_hz, renderer=spec.renderer, split_render=spec.split_render, **kw)


def make_exposure_meter(scenario) -> ExposureMeter | None:
    """The exposure meter of ``scenario``'s frames (scmp_sim.sensing.exposure_meter): its private
    areas (``Scenario.private_areas()``, computed once per scenario for a sphere world) and
    physical camera modes (``Scenario.camera_risk``). None where the world has either not: a pure
    grid world, or camera modes without physical settings; such a run measures nothing."""
    risk = getattr(scenario, "camera_risk", None)
    if risk is None or getattr(scenario, "grid", None) is None:
        return None
    areas = scenario.private_areas()
    if areas is None:
        return None
    return ExposureMeter(areas, risk)


class Run:
    """An assembled run: ``vehicle``, ``perception``, ``bus``; :meth:`fly` flies it once.

    Use it as a context manager (or call :meth:`close`): closing closes the bus first (the
    subscribers flush: log, HTML view, video) and then the vehicle."""

    def __init__(self, scenario, spec: RunSpec, vehicle, perception, bus: EventBus, meter=None) -> None:
        self.scenario = scenario
        self.spec = spec
        self.vehicle = vehicle
        self.perception = perception
        self.bus = bus
        #: measures every frame's privacy exposure (FrameExposed events); None: nothing measured
        self.meter = meter
        self._closed = False

    def subscribe(self, subscriber) -> None:
        """Add an output (an event-bus subscriber: flight log, viewer, recorder, progress bar)."""
        self.bus.subscribe(subscriber)

    def fly(self) -> MissionResult:
        s = self.spec
        return run_mission(self.scenario, self.vehicle, self.perception, s.planner, self.bus, seed=s.seed,
                           exploration_rate=s.exploration_rate, config=s.config, perception_name=s.perception,
                           world_name=self.scenario.name, meter=self.meter)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.bus.close()
        finally:
            self.vehicle.close()

    def __enter__(self) -> "Run":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def assemble_run(scenario, spec: RunSpec, *, perception=None, vehicle=None, mesh_set=None, detector=None,
                 subscribers=()) -> Run:
    """Build a :class:`Run` of ``scenario`` as ``spec`` says: the perception (unless given),
    then the vehicle (unless given; ``mesh_set`` reuses built meshes), an event bus with
    ``subscribers``. If building the vehicle fails nothing is left open. A perception that
    needs images and a vehicle without them is a one-line error (MissionError) before the
    vehicle is opened (or, for a given vehicle, before the run is returned). The run's exposure
    meter (:func:`make_exposure_meter`) is built once here, before the vehicle."""
    if LINKS.capabilities(spec.link).sim_options:
        check_flyable(scenario)
    if perception is None:
        perception = make_run_perception(scenario, spec, detector)
    # whether the vehicle will have images is known from the spec: refuse before connecting
    check_sensing(perception, spec.has_camera if vehicle is None else has_camera(vehicle), spec.perception)
    meter = make_exposure_meter(scenario)
    if vehicle is None:
        vehicle = make_run_vehicle(scenario, spec, mesh_set)
    bus = EventBus()
    for sub in subscribers:
        bus.subscribe(sub)
    return Run(scenario, spec, vehicle, perception, bus, meter)
