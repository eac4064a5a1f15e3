"""The SITL endpoint: the PyBullet M100 (:class:`scmp_sim.sim.vehicle.SimVehicle`) behind MAVLink 2,
behaving like an ArduPilot Copter for the messages a ground station or companion computer uses.

**Clock.** One loop steps the simulation in scaled real time (``speed`` simulated seconds per
wall second; when the simulation cannot keep up it runs slower and the lag is counted, never
skipped). ``time_boot_ms`` in every message is the simulation time, so telemetry, frames and the
flight log of a mission share one clock.

**Link.** UDP. ``udpout:HOST:PORT`` (default ``udpout:127.0.0.1:14550``, what ArduPilot SITL
does: send to the ground station's port) or ``udpin:HOST:PORT`` (listen there). Either way the
endpoint also answers every address that sent it a valid (and, with signing, authenticated)
message in the last ``peer_timeout_s``, up to ``MAX_PEERS``. The socket binds 127.0.0.1 unless
the connection string names another address. Each datagram is parsed on its own (a truncated
frame never swallows the next datagram's message) with pymavlink's robust parser; everything
that fails is counted in :class:`SitlStats` by reason and otherwise ignored: the loop keeps
flying. At most ``max_datagrams_per_tick`` datagrams are read per loop tick, so a flood slows
the link (the kernel drops what overflows its buffer) but not the flight.

**Vehicle.** HEARTBEAT (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, copter custom modes),
SYS_STATUS, GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED (NED from the home point),
ATTITUDE, VFR_HUD, EXTENDED_SYS_STATE, HOME_POSITION, GPS_GLOBAL_ORIGIN, SYSTEM_TIME,
POSITION_TARGET_LOCAL_NED / GLOBAL_INT (the accepted target), ESC_TELEMETRY_1_TO_4 (rotor rpm),
GIMBAL_MANAGER_STATUS, GIMBAL_DEVICE_ATTITUDE_STATUS, STATUSTEXT; rates settable with
MAV_CMD_SET_MESSAGE_INTERVAL, single messages with MAV_CMD_REQUEST_MESSAGE. Commands (each
answered by COMMAND_ACK): arm / disarm (with arming checks), DO_SET_MODE and SET_MODE, NAV_TAKEOFF,
NAV_LAND, NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED, DO_REPOSITION, DO_MOUNT_CONTROL,
DO_GIMBAL_MANAGER_PITCHYAW; messages SET_POSITION_TARGET_LOCAL_NED / GLOBAL_INT (position or
velocity, GUIDED only), GIMBAL_MANAGER_SET_PITCHYAW, PARAM_* for a few parameters, TIMESYNC,
MISSION_REQUEST_LIST (no mission). Modes: STABILIZE, ALT_HOLD, LOITER, POSHOLD, BRAKE (all hold
position here: there are no sticks), GUIDED, RTL, LAND; AUTO is refused (no mission).

**Safety.** Ground-station failsafe: once a GCS heartbeat has been seen, when none arrives for
``failsafe_timeout_s`` (default 2 s) while flying, the vehicle switches to RTL (climb to
``rtl_alt_m`` above home, fly home, land) or LAND (``failsafe_action``) and says so in STATUSTEXT.
Geofence: the world's grid (its horizontal extent plus ``fence_margin_m``, from the ground to
the grid's top): targets outside are refused (COMMAND_ACK DENIED for commands, STATUSTEXT for
SET_POSITION_TARGET, which has no ACK) and counted. Signing (``signing_key``): everything sent
is signed, every message received without a good signature is dropped and counted.

**Camera.** With ``video_port`` not None, an MJPEG server (:class:`~.video.MjpegServer`) on
``video_bind`` serves the gimbal camera at ``video_fps`` (wall clock) while a client watches.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from . import frames as fr
from .link import LinkError, parse_connection
from .signing import setup_signing
from ..vehicle import VehicleError

from pymavlink.dialects.v20 import ardupilotmega as mav2  # noqa: E402  (MAVLink 2 codec, always)

# ArduPilot Copter custom modes (ArduCopter/mode.h)
MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
         "POSHOLD": 16, "BRAKE": 17}
MODE_NAMES = {v: k for k, v in MODES.items()}
HOLD_MODES = ("STABILIZE", "ALT_HOLD", "LOITER", "POSHOLD", "BRAKE")
ARMABLE_MODES = ("STABILIZE", "ALT_HOLD", "LOITER", "POSHOLD", "GUIDED", "BRAKE")
FORCE_DISARM = 21196          # MAV_CMD_COMPONENT_ARM_DISARM param2 magic: disarm even in flight
MAX_PEERS = 8
MIN_FLIGHT_ALT_M = 0.5
#: Default telemetry rates (Hz, wall clock), as ArduPilot's SRx_ stream groups roughly give.
DEFAULT_RATES = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "GPS_RAW_INT": 5.0,
    "GLOBAL_POSITION_INT": 20.0, "LOCAL_POSITION_NED": 20.0, "ATTITUDE": 20.0, "VFR_HUD": 4.0,
    "EXTENDED_SYS_STATE": 4.0, "HOME_POSITION": 0.5, "GPS_GLOBAL_ORIGIN": 0.2,
    "POSITION_TARGET_LOCAL_NED": 4.0, "POSITION_TARGET_GLOBAL_INT": 4.0, "ESC_TELEMETRY_1_TO_4": 4.0,
    "GIMBAL_MANAGER_STATUS": 1.0, "GIMBAL_DEVICE_ATTITUDE_STATUS": 10.0,
}
SENSORS = (mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav2.MAV_SYS_STATUS_SENSOR_3D_MAG
           | mav2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav2.MAV_SYS_STATUS_SENSOR_GPS
           | mav2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav2.MAV_SYS_STATUS_AHRS
           | mav2.MAV_SYS_STATUS_SENSOR_BATTERY | mav2.MAV_SYS_STATUS_GEOFENCE)


@dataclass
class SitlConfig:
    """Options of the endpoint (see the module docstring); times in seconds, distances in metres."""

    connect: str = "udpout:127.0.0.1:14550"
    speed: float = 1.0                  # simulated s per wall s
    failsafe_timeout_s: float = 2.0     # GCS heartbeat silence before the failsafe
    failsafe_action: str = "rtl"        # rtl | land | none
    rtl_alt_m: float | None = None      # above home; None: 5 m over the tallest building, >= 15 m
    fence_margin_m: float = 0.0         # around the grid's horizontal extent
    signing_key: bytes | None = None
    video_port: int | None = 0          # None: no video; 0: a free port
    video_bind: str = "127.0.0.1"
    video_fps: float = 5.0
    sysid: int = 1
    compid: int = 1                     # MAV_COMP_ID_AUTOPILOT1
    tick_s: float = 0.01
    max_datagrams_per_tick: int = 400
    peer_timeout_s: float = 5.0
    velocity_timeout_s: float = 3.0     # a velocity target expires (-> hold), as ArduPilot's guided


@dataclass
class SitlStats:
    """What the endpoint received and what it did with it (counts)."""

    datagrams: int = 0
    bytes: int = 0
    messages: int = 0
    bad_crc: int = 0
    bad_prefix: int = 0
    bad_length: int = 0
    bad_other: int = 0
    truncated: int = 0
    signature_rejected: int = 0
    not_for_us: int = 0
    handler_errors: int = 0
    unhandled: int = 0
    commands: int = 0
    commands_rejected: int = 0
    fence_rejected: int = 0
    targets_ignored: int = 0
    gcs_heartbeats: int = 0
    sent: int = 0
    deferred_ticks: int = 0            # ticks that left datagrams in the socket for the next tick
    lag_s: float = 0.0                 # wall time the simulation fell behind real time (x speed)
    by_type: Counter = field(default_factory=Counter)

    @property
    def dropped(self) -> int:
        """Datagram contents dropped as garbage or unauthenticated."""
        return (self.bad_crc + self.bad_prefix + self.bad_length + self.bad_other + self.truncated
                + self.signature_rejected)

    def summary(self) -> str:
        return (f"{self.datagrams} datagrams, {self.messages} messages, dropped {self.dropped} "
                f"(crc {self.bad_crc}, prefix {self.bad_prefix}, length {self.bad_length}, "
                f"truncated {self.truncated}, other {self.bad_other}, signature {self.signature_rejected}), "
                f"{self.commands} commands ({self.commands_rejected} refused), fence {self.fence_rejected}")


@dataclass(frozen=True)
class Truth:
    """A snapshot of the simulation for tests and status lines (taken by the loop each tick)."""

    t: float
    wall: float
    position: np.ndarray
    velocity: np.ndarray
    gimbal_pitch_deg: float
    gimbal_yaw_deg: float
    armed: bool
    airborne: bool
    crashed: bool
    mode: str


class _Reject(Exception):
    """A command refused: result code and the reason (sent as STATUSTEXT too)."""

    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result
        self.text = text


class _Sink:
    """File-like target of the pymavlink codec: frames go to every peer."""

    def __init__(self, ep: "SitlEndpoint") -> None:
        self.ep = ep

    def write(self, buf: bytes) -> None:
        self.ep._sendto_peers(bytes(buf))


class SitlEndpoint:
    """A MAVLink vehicle in front of a SimVehicle.

    ``SitlEndpoint(scenario, config, vehicle=None, **sim_kw)``: the vehicle is
    ``sim_vehicle_for(scenario, **sim_kw)`` unless given. :meth:`start` runs the loop in a thread
    (:meth:`stop` ends it), :meth:`run` in the calling thread. After start, the simulation
    belongs to the loop: read it through :meth:`truth`.
    """

    def __init__(self, scenario, config: SitlConfig | None = None, vehicle=None, **sim_kw) -> None:
        self.cfg = cfg = config or SitlConfig()
        if not (cfg.speed > 0 and math.isfinite(cfg.speed)):
            raise VehicleError(f"--speed must be a positive number, got {cfg.speed}")
        if cfg.failsafe_action not in ("rtl", "land", "none"):
            raise VehicleError(f"failsafe action must be rtl, land or none, got {cfg.failsafe_action!r}")
        if not (cfg.failsafe_timeout_s > 0 and math.isfinite(cfg.failsafe_timeout_s)):
            raise VehicleError(f"failsafe timeout must be > 0 s, got {cfg.failsafe_timeout_s}")
        spec = parse_connection(cfg.connect)
        if spec.kind not in ("udpin", "udpout"):
            raise LinkError(f"the SITL endpoint speaks UDP: use udpin:HOST:PORT or udpout:HOST:PORT, not {spec}")
        self.scenario = scenario
        self.geo = _geo_frame(scenario)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            if spec.kind == "udpin":
                self._sock.bind((spec.host, spec.port))
                self._dest = None
            else:
                self._sock.bind(("127.0.0.1" if _loopback_host(spec.host) else "0.0.0.0", 0))
                self._dest = (socket.gethostbyname(spec.host), spec.port)
        except OSError as e:
            self._sock.close()
            raise LinkError(f"SITL endpoint {spec}: {e.strerror or e}") from None
        self._sock.setblocking(False)
        self.spec = spec
        self._peers: dict[tuple, float] = {}
        self.mav = mav2.MAVLink(_Sink(self), srcSystem=cfg.sysid, srcComponent=cfg.compid)
        self.mav.robust_parsing = True
        if cfg.signing_key is not None:
            setup_signing(self.mav, cfg.signing_key, link_id=0, allow_unsigned=frozenset({mav2.MAVLINK_MSG_ID_RADIO_STATUS}))
        if vehicle is None:
            from ..sim.vehicle import sim_vehicle_for

            vehicle = sim_vehicle_for(scenario, **sim_kw)
        self.v = vehicle
        self._own_vehicle = True
        st = vehicle.state()
        self.home = np.array([float(st.position[0]), float(st.position[1]), 0.0])   # ground under the start
        self._fence = self._fence_box()
        self.rtl_alt = self._rtl_alt()
        self.stats = SitlStats()
        self.mode = "STABILIZE"
        self._rates = dict(DEFAULT_RATES)
        self._next_send: dict[str, float] = {}
        self._cruise = float(getattr(vehicle, "cruise_speed", 5.0))
        self._target: np.ndarray | None = None      # ENU position target (GUIDED / RTL legs)
        self._target_yaw: float | None = None
        self._vel_until = 0.0                       # sim time a velocity target expires
        self._rtl_phase = ""
        self._crash_reported = False
        self._airborne_prev = False
        self._last_gcs_hb: float | None = None      # wall
        self.failsafes: list[tuple[float, float, str, float]] = []   # (wall, sim t, action, silence s)
        self._status_queue: deque[tuple[int, str]] = deque(maxlen=32)
        self._params = {"SYSID_THISMAV": float(cfg.sysid), "FS_GCS_ENABLE": 0.0 if cfg.failsafe_action == "none" else
                        (1.0 if cfg.failsafe_action == "rtl" else 5.0),
                        "FS_GCS_TIMEOUT": float(cfg.failsafe_timeout_s), "RTL_ALT": self.rtl_alt * 100.0,
                        "WPNAV_SPEED": self._cruise * 100.0, "FENCE_ENABLE": 1.0, "PILOT_TKOFF_ALT": 250.0}
        self._param_order = list(self._params)
        self._lock = threading.Lock()
        self._truth: Truth | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.video = None
        self.camera_log: deque[tuple[float, np.ndarray]] = deque(maxlen=400)   # (sim t, camera ENU) per frame
        if cfg.video_port is not None:
            from .video import MjpegServer

            self.video = MjpegServer(cfg.video_bind, cfg.video_port)
        self._next_frame = 0.0
        self._wall0 = 0.0
        self._sim0 = 0.0
        self.closed = False
        self._snapshot()

    # --- geometry ---------------------------------------------------------------------------
    def _fence_box(self) -> tuple[float, float, float, float, float]:
        g = getattr(self.scenario, "grid", None)
        m = self.cfg.fence_margin_m
        if g is None:
            b = self.scenario.city.bounds()
            return (b[0] - m, b[1] - m, b[2] + m, b[3] + m, 120.0)
        e0, n0, e1, n1 = g.spec.extent
        return (e0 - m, n0 - m, e1 + m, n1 + m, g.spec.shape[2] * g.spec.cell_size)

    def _rtl_alt(self) -> float:
        if self.cfg.rtl_alt_m is not None:
            return float(self.cfg.rtl_alt_m)
        city = getattr(self.scenario, "city", None)
        top = max((float(b.base + b.height) for b in city.buildings), default=0.0) if city is not None else 0.0
        return float(min(max(15.0, top + 5.0), self._fence[4] - 1.0))

    def inside_fence(self, p) -> bool:
        e0, n0, e1, n1, top = self._fence
        x, y, z = (float(a) for a in p)
        return e0 <= x <= e1 and n0 <= y <= n1 and -0.01 <= z <= top

    @property
    def address(self) -> tuple[str, int]:
        """Where the endpoint's socket is bound."""
        return self._sock.getsockname()[:2]

    @property
    def video_url(self) -> str | None:
        return self.video.url if self.video is not None else None

    # --- sending ----------------------------------------------------------------------------
    def _sendto_peers(self, buf: bytes) -> None:
        dests = set(self._peers)
        if self._dest is not None:
            dests.add(self._dest)
        for d in dests:
            try:
                self._sock.sendto(buf, d)
                self.stats.sent += 1
            except OSError:     # unreachable peer, full buffer: telemetry is best effort
                pass

    def statustext(self, severity: int, text: str) -> None:
        """Send a STATUSTEXT (ArduPilot style: one line, chunked past 50 characters)."""
        data = text.encode("ascii", "replace")
        if len(data) <= 50:
            self.mav.statustext_send(severity, data)
        else:
            sid = (len(self._status_queue) + 1) & 0xFFFF or 1
            for k in range(0, len(data), 50):
                self.mav.statustext_send(severity, data[k:k + 50], id=sid, chunk_seq=k // 50)
        self._status_queue.append((severity, text))

    def _boot_ms(self) -> int:
        return int(round(self.v.t * 1000.0)) & 0xFFFFFFFF

    def _latlonalt(self, p) -> tuple[int, int, int]:
        lon, lat = self.geo.to_lonlat(float(p[0]), float(p[1]))
        return int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round((self.geo.alt + float(p[2])) * 1000))

    def _send(self, name: str) -> None:
        m, v = self.mav, self.v
        if name == "HEARTBEAT":
            st = self._st
            base = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav2.MAV_MODE_FLAG_STABILIZE_ENABLED
            if self.mode == "GUIDED":
                base |= mav2.MAV_MODE_FLAG_GUIDED_ENABLED
            if st.armed:
                base |= mav2.MAV_MODE_FLAG_SAFETY_ARMED
            if st.crashed:
                status = mav2.MAV_STATE_EMERGENCY
            elif self.failsafes and self.mode in ("RTL", "LAND") and st.armed:
                status = mav2.MAV_STATE_CRITICAL
            else:
                status = mav2.MAV_STATE_ACTIVE if st.armed else mav2.MAV_STATE_STANDBY
            m.heartbeat_send(mav2.MAV_TYPE_QUADROTOR, mav2.MAV_AUTOPILOT_ARDUPILOTMEGA, base, MODES[self.mode], status)
        elif name == "SYS_STATUS":
            m.sys_status_send(SENSORS, SENSORS, SENSORS, 200, 22800, 500, 90, 0, 0, 0, 0, 0, 0)
        elif name == "SYSTEM_TIME":
            m.system_time_send(int(time.time() * 1e6), self._boot_ms())
        elif name == "GPS_RAW_INT":
            lat, lon, alt = self._latlonalt(self._st.position)
            vel = self._st.velocity
            cog = int(round((math.degrees(math.atan2(vel[0], vel[1])) % 360.0) * 100)) % 36000
            m.gps_raw_int_send(int(v.t * 1e6), 3, lat, lon, alt, 80, 120, int(round(math.hypot(vel[0], vel[1]) * 100)),
                               cog, 12)
        elif name == "GLOBAL_POSITION_INT":
            st = self._st
            lat, lon, alt = self._latlonalt(st.position)
            vn = fr.enu_to_ned(st.velocity)
            hdg = int(round((math.degrees(fr.yaw_enu_to_ned(st.yaw)) % 360.0) * 100)) % 36000
            m.global_position_int_send(self._boot_ms(), lat, lon, alt, int(round((st.position[2] - self.home[2]) * 1000)),
                                       *(int(round(c * 100)) for c in vn), hdg)
        elif name == "LOCAL_POSITION_NED":
            st = self._st
            pn = fr.enu_to_ned(st.position - self.home)
            vn = fr.enu_to_ned(st.velocity)
            m.local_position_ned_send(self._boot_ms(), *pn, *vn)
        elif name == "ATTITUDE":
            st = self._st
            r, p, y = fr.attitude_to_mavlink(st.attitude)
            w = np.asarray(st.angular_velocity, dtype=float)
            m.attitude_send(self._boot_ms(), r, p, y, float(w[0]), float(-w[1]), float(-w[2]))
        elif name == "VFR_HUD":
            st = self._st
            gs = float(math.hypot(st.velocity[0], st.velocity[1]))
            hdg = int(round(math.degrees(fr.yaw_enu_to_ned(st.yaw)) % 360.0)) % 360
            thr = int(min(100, 100 * float(np.mean(st.rotor_speeds)) / max(1e-6, self._w_max))) if len(st.rotor_speeds) else 0
            m.vfr_hud_send(gs, gs, hdg, thr, float(self.geo.alt + st.position[2]), float(st.velocity[2]))
        elif name == "EXTENDED_SYS_STATE":
            m.extended_sys_state_send(mav2.MAV_VTOL_STATE_UNDEFINED, self._landed_state())
        elif name == "HOME_POSITION":
            lat, lon, alt = self._latlonalt(self.home)
            m.home_position_send(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(v.t * 1e6))
        elif name == "GPS_GLOBAL_ORIGIN":
            lat, lon, alt = self._latlonalt(self.home)
            m.gps_global_origin_send(lat, lon, alt, int(v.t * 1e6))
        elif name == "POSITION_TARGET_LOCAL_NED":
            if self._target is not None:
                pn = fr.enu_to_ned(self._target - self.home)
                yaw = fr.yaw_enu_to_ned(self._target_yaw) if self._target_yaw is not None else 0.0
                m.position_target_local_ned_send(self._boot_ms(), mav2.MAV_FRAME_LOCAL_NED, 0b0000101111111000
                                                 if self._target_yaw is None else 0b0000100111111000,
                                                 *pn, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw, 0.0)
        elif name == "POSITION_TARGET_GLOBAL_INT":
            if self._target is not None:
                lat, lon, alt = self._latlonalt(self._target)
                m.position_target_global_int_send(self._boot_ms(), mav2.MAV_FRAME_GLOBAL_INT, 0b0000101111111000, lat, lon,
                                                  alt / 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        elif name == "ESC_TELEMETRY_1_TO_4":
            w = np.asarray(self._st.rotor_speeds, dtype=float)[:4]
            rpm = [int(min(65535, abs(x) * 60.0 / (2 * math.pi))) for x in w] + [0] * (4 - len(w))
            m.esc_telemetry_1_to_4_send([30] * 4, [2280] * 4, [0] * 4, [0] * 4, rpm, [0] * 4)
        elif name == "GIMBAL_MANAGER_STATUS":
            m.gimbal_manager_status_send(self._boot_ms(), mav2.GIMBAL_MANAGER_FLAGS_ROLL_LOCK
                                         | mav2.GIMBAL_MANAGER_FLAGS_PITCH_LOCK, 1, 0, 0, 0, 0)
        elif name == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            g = v.gimbal
            q = fr.gimbal_quat_wxyz(g.pitch, g.yaw)
            m.gimbal_device_attitude_status_send(0, 0, self._boot_ms(), mav2.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
                                                 | mav2.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                                                 | mav2.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, q,
                                                 math.nan, math.nan, math.nan, 0, math.nan, math.nan, 1)
        elif name == "GIMBAL_MANAGER_INFORMATION":
            g = v.gimbal
            m.gimbal_manager_information_send(self._boot_ms(), mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
                                              | mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
                                              | mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_ROLL_LOCK
                                              | mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK, 1, 0.0, 0.0,
                                              math.radians(g.pitch_min_deg), math.radians(g.pitch_max_deg),
                                              -math.radians(g.yaw_max_deg), -math.radians(g.yaw_min_deg))
        elif name == "GIMBAL_DEVICE_INFORMATION":
            g = v.gimbal
            m.gimbal_device_information_send(self._boot_ms(), b"scmp-sim", b"Zenmuse Z3 (sim)", b"", 0, 0, 1,
                                             mav2.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS
                                             | mav2.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_AXIS, 0, 0.0, 0.0,
                                             math.radians(g.pitch_min_deg), math.radians(g.pitch_max_deg),
                                             -math.radians(g.yaw_max_deg), -math.radians(g.yaw_min_deg), 1)
        elif name == "AUTOPILOT_VERSION":
            caps = (mav2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | mav2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | mav2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | mav2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | mav2.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
            m.autopilot_version_send(caps, (4 << 24) | (5 << 16) | (0 << 8) | 255, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                     0, 0, 0x5C3D5153 + self.cfg.sysid)
        else:
            raise KeyError(name)

    # --- state ------------------------------------------------------------------------------
    @property
    def _w_max(self) -> float:
        return float(getattr(self.v.rotors, "w_max", 1.0)) if hasattr(self.v, "rotors") else 1.0

    def _landed_state(self) -> int:
        st = self._st
        if not st.airborne:
            return mav2.MAV_LANDED_STATE_ON_GROUND
        if self.mode == "LAND" or self._rtl_phase == "land":
            return mav2.MAV_LANDED_STATE_LANDING
        if self.v.mode == "takeoff":
            return mav2.MAV_LANDED_STATE_TAKEOFF
        return mav2.MAV_LANDED_STATE_IN_AIR

    def _snapshot(self) -> None:
        st = self.v.state()
        self._st = st
        with self._lock:
            self._truth = Truth(float(st.t), time.monotonic(), np.asarray(st.position, dtype=float).copy(),
                                np.asarray(st.velocity, dtype=float).copy(), math.degrees(st.gimbal_pitch),
                                math.degrees(st.gimbal_yaw), bool(st.armed), bool(st.airborne), bool(st.crashed), self.mode)

    def truth(self) -> Truth:
        """The simulation as of the last loop tick (thread-safe)."""
        with self._lock:
            assert self._truth is not None
            return self._truth

    def status_texts(self) -> list[tuple[int, str]]:
        """STATUSTEXTs sent so far (severity, text), the last 32."""
        return list(self._status_queue)

    # --- the loop ---------------------------------------------------------------------------
    def start(self) -> "SitlEndpoint":
        """Run the loop in a background thread."""
        if self._thread is not None:
            return self
        self._thread = threading.Thread(target=self.run, name="sitl-endpoint", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """End the loop (from any thread) and wait for it."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(10.0)

    def run(self, duration_s: float | None = None) -> None:
        """Step the simulation in scaled real time and serve the link until :meth:`stop` or
        ``duration_s`` wall seconds."""
        cfg = self.cfg
        self._wall0 = time.monotonic()
        self._sim0 = self.v.t
        dt = float(self.v.dt)
        end = None if duration_s is None else self._wall0 + float(duration_s)
        self.statustext(mav2.MAV_SEVERITY_INFO, "ArduCopter V4.5.0 (scmp-sim SITL)")
        while not self._stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            self._receive(now)
            target = self._sim0 + cfg.speed * (now - self._wall0)
            behind = target - self.v.t
            n = int(behind / dt)
            max_n = max(1, int(round(0.1 * cfg.speed / dt)))  # at most 0.1 wall-s worth per tick
            if n > max_n:
                if behind > 0.5 * cfg.speed:                     # hopelessly behind: run slower, count it
                    self.stats.lag_s += (behind - max_n * dt) / cfg.speed
                    self._sim0 -= behind - max_n * dt
                n = max_n
            if n > 0:
                self.v.step(n)
            self._snapshot()
            self._fly(now)
            self._failsafe(now)
            self._telemetry(now)
            self._camera(now)
            sleep = cfg.tick_s - (time.monotonic() - now)
            if sleep > 0:
                try:
                    select.select([self._sock], [], [], sleep)
                except (OSError, ValueError):
                    break
        self.closed_loop = True

    def close(self) -> None:
        """Stop the loop, close the socket, the video server and the simulation."""
        if self.closed:
            return
        self.stop()
        self.closed = True
        try:
            self._sock.close()
        finally:
            if self.video is not None:
                self.video.close()
            if self._own_vehicle:
                self.v.close()

    def __enter__(self) -> "SitlEndpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- receiving --------------------------------------------------------------------------
    def _receive(self, now: float) -> None:
        mav, stats = self.mav, self.stats
        for k in range(self.cfg.max_datagrams_per_tick):
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:           # ICMP port unreachable from a peer that went away, ...
                continue
            stats.datagrams += 1
            stats.bytes += len(data)
            mav.buf = bytearray()     # one datagram, one parse: no frame spans datagrams
            mav.buf_index = 0
            mav.expected_length = mav2.HEADER_LEN_V1 + 2
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:         # the robust parser should not raise; count it if it does
                stats.bad_other += 1
                continue
            if mav.buf_len() > 0:
                stats.truncated += 1
            for m in msgs:
                self._dispatch(m, addr, now)
        stats.deferred_ticks += 1

    def _dispatch(self, m, addr, now: float) -> None:
        stats = self.stats
        t = m.get_type()
        if t == "BAD_DATA":
            reason = str(getattr(m, "reason", ""))
            if "signature" in reason:
                stats.signature_rejected += 1
            elif "CRC" in reason:
                stats.bad_crc += 1
            elif "prefix" in reason:
                stats.bad_prefix += 1
            elif "length" in reason or "unpack" in reason.lower():
                stats.bad_length += 1
            else:
                stats.bad_other += 1
            return
        if t == "UNKNOWN" or t.startswith("UNKNOWN"):
            stats.unhandled += 1
            return
        if m.get_srcSystem() == self.cfg.sysid and m.get_srcComponent() == self.cfg.compid:
            stats.not_for_us += 1      # our own id: an echo or a spoof
            return
        stats.messages += 1
        stats.by_type[t] += 1
        if len(self._peers) < MAX_PEERS or addr in self._peers:
            self._peers[addr] = now
        for a, seen in list(self._peers.items()):
            if now - seen > self.cfg.peer_timeout_s:
                del self._peers[a]
        ts = getattr(m, "target_system", None)
        if ts is not None and ts not in (0, self.cfg.sysid):
            stats.not_for_us += 1
            return
        try:
            self._handle(t, m, now)
        except Exception as e:   # a handler bug must not stop the vehicle; count it and say so
            stats.handler_errors += 1
            self.statustext(mav2.MAV_SEVERITY_ERROR, f"SITL: {t} handling failed: {type(e).__name__}")

    def _handle(self, t: str, m, now: float) -> None:
        if t == "HEARTBEAT":
            if m.type == mav2.MAV_TYPE_GCS or m.autopilot == mav2.MAV_AUTOPILOT_INVALID:
                self._last_gcs_hb = now
                self.stats.gcs_heartbeats += 1
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command_msg(t, m)
        elif t == "SET_MODE":
            try:
                self._set_mode_custom(int(m.custom_mode))
                res = mav2.MAV_RESULT_ACCEPTED
            except _Reject as r:
                res = r.result
                self.statustext(mav2.MAV_SEVERITY_WARNING, r.text)
            self.mav.command_ack_send(mav2.MAVLINK_MSG_ID_SET_MODE, res, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        elif t in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self._position_target(t, m)
        elif t == "GIMBAL_MANAGER_SET_PITCHYAW":
            if not (math.isnan(m.pitch) and math.isnan(m.yaw)):
                self._gimbal(math.degrees(m.pitch) if math.isfinite(m.pitch) else None,
                             -math.degrees(m.yaw) if math.isfinite(m.yaw) else None)
        elif t == "PARAM_REQUEST_LIST":
            for i, k in enumerate(self._param_order):
                self._param_value(k, i)
        elif t == "PARAM_REQUEST_READ":
            pid = _param_id(m.param_id)
            if pid in self._params:
                self._param_value(pid, self._param_order.index(pid))
            elif 0 <= m.param_index < len(self._param_order) and not pid:
                self._param_value(self._param_order[m.param_index], m.param_index)
        elif t == "PARAM_SET":
            pid = _param_id(m.param_id)
            if pid in self._params and math.isfinite(m.param_value):
                self._set_param(pid, float(m.param_value))
                self._param_value(pid, self._param_order.index(pid))
        elif t == "TIMESYNC":
            if m.tc1 == 0:
                self.mav.timesync_send(int(self.v.t * 1e9), m.ts1)
        elif t == "MISSION_REQUEST_LIST":
            self.mav.mission_count_send(m.get_srcSystem(), m.get_srcComponent(), 0, getattr(m, "mission_type", 0))
        elif t in ("REQUEST_DATA_STREAM", "SYSTEM_TIME", "RADIO_STATUS", "MISSION_ACK", "PING"):
            pass
        else:
            self.stats.unhandled += 1

    def _param_value(self, pid: str, index: int) -> None:
        self.mav.param_value_send(pid.encode(), self._params[pid], mav2.MAV_PARAM_TYPE_REAL32, len(self._params), index)

    def _set_param(self, pid: str, value: float) -> None:
        if pid == "FS_GCS_TIMEOUT" and value > 0:
            self.cfg.failsafe_timeout_s = value
        elif pid == "FS_GCS_ENABLE":
            self.cfg.failsafe_action = "none" if value == 0 else ("land" if value == 5 else "rtl")
        elif pid == "RTL_ALT" and value > 0:
            self.rtl_alt = value / 100.0
        elif pid == "WPNAV_SPEED" and value > 0:
            self._cruise = value / 100.0
        else:
            return
        self._params[pid] = value

    # --- commands ---------------------------------------------------------------------------
    def _command_msg(self, t: str, m) -> None:
        self.stats.commands += 1
        cmd = int(m.command)
        p = [m.param1, m.param2, m.param3, m.param4]
        if t == "COMMAND_LONG":
            p += [m.param5, m.param6, m.param7]
            frame = mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT
            xy_int = False
        else:
            p += [m.x, m.y, m.z]
            frame = int(m.frame)
            xy_int = True
        try:
            res = self._command(cmd, p, frame, xy_int, m)
        except _Reject as r:
            res = r.result
            self.stats.commands_rejected += 1
            self.statustext(mav2.MAV_SEVERITY_WARNING if r.result != mav2.MAV_RESULT_UNSUPPORTED
                            else mav2.MAV_SEVERITY_INFO, r.text)
        except VehicleError as e:   # the simulator refused (crashed, not armed): FAILED, with why
            res = mav2.MAV_RESULT_FAILED
            self.stats.commands_rejected += 1
            self.statustext(mav2.MAV_SEVERITY_WARNING, str(e)[:150])
        self.mav.command_ack_send(cmd, res, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        if cmd == mav2.MAV_CMD_REQUEST_MESSAGE and res == mav2.MAV_RESULT_ACCEPTED:
            self._send(_MSG_BY_ID[int(p[0])])
        elif cmd == mav2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and res == mav2.MAV_RESULT_ACCEPTED:
            self._send("AUTOPILOT_VERSION")
        elif cmd == mav2.MAV_CMD_GET_HOME_POSITION and res == mav2.MAV_RESULT_ACCEPTED:
            self._send("HOME_POSITION")

    def _command(self, cmd: int, p: list, frame: int, xy_int: bool, m) -> int:
        A = mav2.MAV_RESULT_ACCEPTED
        st = self._st
        finite = all(isinstance(x, int) or math.isfinite(x) for x in p[:4])
        if cmd == mav2.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1:
                return self._arm()
            if p[0] == 0:
                if st.airborne and int(round(p[1])) != FORCE_DISARM:
                    raise _Reject(mav2.MAV_RESULT_DENIED, "Disarm: vehicle is flying (force with 21196)")
                self.v.disarm()
                self._target = None
                self.statustext(mav2.MAV_SEVERITY_INFO, "Disarming motors")
                return A
            raise _Reject(mav2.MAV_RESULT_DENIED, f"Arm: param1 must be 0 or 1, got {p[0]}")
        if cmd == mav2.MAV_CMD_DO_SET_MODE:
            if not (int(p[0]) & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) or not math.isfinite(p[1]):
                raise _Reject(mav2.MAV_RESULT_DENIED, "Mode change needs a custom mode (base mode flag 1)")
            self._set_mode_custom(int(p[1]))
            return A
        if cmd == mav2.MAV_CMD_NAV_TAKEOFF:
            alt = float(p[6])
            if self.mode != "GUIDED":
                raise _Reject(mav2.MAV_RESULT_DENIED, f"Takeoff: needs GUIDED mode, in {self.mode}")
            if not st.armed:
                raise _Reject(mav2.MAV_RESULT_DENIED, "Takeoff: not armed")
            if st.airborne:
                raise _Reject(mav2.MAV_RESULT_DENIED, "Takeoff: already flying")
            if not (math.isfinite(alt) and alt >= MIN_FLIGHT_ALT_M):
                raise _Reject(mav2.MAV_RESULT_DENIED, f"Takeoff: altitude {alt} m must be >= {MIN_FLIGHT_ALT_M} m")
            if frame == mav2.MAV_FRAME_GLOBAL or frame == mav2.MAV_FRAME_GLOBAL_INT:
                alt -= self.geo.alt + self.home[2]
            tgt = np.array([st.position[0], st.position[1], self.home[2] + alt])
            self._check_fence(tgt, "Takeoff")
            self.v.start_takeoff(alt)
            self._target = tgt
            self._target_yaw = None
            return A
        if cmd == mav2.MAV_CMD_NAV_LAND:
            if not st.armed:
                raise _Reject(mav2.MAV_RESULT_DENIED, "Land: not armed")
            self._enter("LAND")
            return A
        if cmd == mav2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not st.armed:
                raise _Reject(mav2.MAV_RESULT_DENIED, "RTL: not armed")
            self._enter("RTL")
            return A
        if cmd == mav2.MAV_CMD_DO_CHANGE_SPEED:
            sp = float(p[1])
            if not (math.isfinite(sp) and sp > 0):
                raise _Reject(mav2.MAV_RESULT_DENIED, f"Change speed: {p[1]} m/s must be > 0")
            self._cruise = sp
            self._params["WPNAV_SPEED"] = sp * 100.0
            if self.mode == "GUIDED" and self._target is not None and st.airborne and self.v.mode == "position":
                self.v.start_goto(self._target, self._cruise, self._target_yaw)
            return A
        if cmd == mav2.MAV_CMD_DO_REPOSITION:
            if self.mode != "GUIDED" or not st.airborne:
                raise _Reject(mav2.MAV_RESULT_DENIED, f"Reposition: needs GUIDED and flying, in {self.mode}")
            if not xy_int:
                raise _Reject(mav2.MAV_RESULT_COMMAND_INT_ONLY, "Reposition: send it as COMMAND_INT")
            tgt = self._global_to_enu(p[4] / 1e7, p[5] / 1e7, float(p[6]), frame)
            if math.isfinite(p[0]) and p[0] > 0:
                self._cruise = float(p[0])
            self._goto(tgt, None, "Reposition")
            return A
        if cmd == mav2.MAV_CMD_DO_MOUNT_CONTROL:
            pitch = float(p[0]) if math.isfinite(p[0]) else None
            yaw = -float(p[2]) if math.isfinite(p[2]) else None
            self._gimbal(pitch, yaw)
            return A
        if cmd == mav2.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            pitch = float(p[0]) if math.isfinite(p[0]) else None
            yaw = -float(p[1]) if math.isfinite(p[1]) else None
            self._gimbal(pitch, yaw)
            return A
        if cmd == mav2.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _MSG_BY_ID.get(int(p[0])) if finite else None
            if name is None or name not in self._rates:
                raise _Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Message interval: message {p[0]} not streamed")
            us = float(p[1])
            if us == -1:
                self._rates[name] = 0.0
            elif us == 0:
                self._rates[name] = DEFAULT_RATES[name]
            elif us > 0:
                self._rates[name] = min(50.0, 1e6 / us)
            else:
                raise _Reject(mav2.MAV_RESULT_DENIED, f"Message interval: {us} us")
            return A
        if cmd == mav2.MAV_CMD_REQUEST_MESSAGE:
            name = _MSG_BY_ID.get(int(p[0])) if finite else None
            if name is None or name not in _REQUESTABLE:
                raise _Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Request message: {p[0]} not available")
            return A
        if cmd in (mav2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mav2.MAV_CMD_GET_HOME_POSITION):
            return A
        raise _Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Command {cmd} not supported")

    def _arm(self) -> int:
        st = self._st
        if st.crashed:
            raise _Reject(mav2.MAV_RESULT_FAILED, "PreArm: vehicle crashed")
        if st.armed:
            return mav2.MAV_RESULT_ACCEPTED
        if self.mode not in ARMABLE_MODES:
            raise _Reject(mav2.MAV_RESULT_DENIED, f"Arm: mode {self.mode} not armable")
        if st.airborne:
            raise _Reject(mav2.MAV_RESULT_DENIED, "Arm: not on the ground")
        if not self.inside_fence(st.position):
            raise _Reject(mav2.MAV_RESULT_DENIED, "PreArm: vehicle outside the fence")
        self.v.arm()
        self.statustext(mav2.MAV_SEVERITY_INFO, "Arming motors")
        return mav2.MAV_RESULT_ACCEPTED

    def _set_mode_custom(self, custom: int) -> None:
        name = MODE_NAMES.get(custom)
        if name is None:
            raise _Reject(mav2.MAV_RESULT_DENIED, f"Mode change to {custom} failed: unknown mode")
        if name == "AUTO":
            raise _Reject(mav2.MAV_RESULT_DENIED, "Mode change to AUTO failed: no mission")
        self._enter(name)

    def _enter(self, name: str) -> None:
        """Switch flight mode (ArduPilot semantics, hold modes hold position)."""
        st = self._st
        prev = self.mode
        self.mode = name
        self._rtl_phase = ""
        if st.armed and st.airborne and not st.crashed:
            if name == "LAND":
                self.v.start_land()
                self._target = None
            elif name == "RTL":
                self._rtl_phase = "start"
            elif name in HOLD_MODES or (name == "GUIDED" and prev != "GUIDED"):
                self.v.hold()
                self._target = np.asarray(self.v.state().position, dtype=float)
                self._target_yaw = None
        if name != prev:
            self.statustext(mav2.MAV_SEVERITY_INFO, f"Mode {name}")
            self._next_send["HEARTBEAT"] = 0.0     # tell the GCS now

    def _check_fence(self, tgt, what: str) -> None:
        if not self.inside_fence(tgt):
            self.stats.fence_rejected += 1
            e0, n0, e1, n1, top = self._fence
            raise _Reject(mav2.MAV_RESULT_DENIED,
                          f"Fence: {what} target ({tgt[0]:.1f}, {tgt[1]:.1f}, {tgt[2]:.1f}) outside "
                          f"[{e0:.0f}..{e1:.0f}] x [{n0:.0f}..{n1:.0f}] x [0..{top:.0f}] m")

    def _goto(self, tgt: np.ndarray, yaw: float | None, what: str) -> None:
        if not np.all(np.isfinite(tgt)):
            raise _Reject(mav2.MAV_RESULT_DENIED, f"{what}: target not finite")
        self._check_fence(tgt, what)
        self.v.start_goto(tgt, self._cruise, yaw)
        self._target = tgt
        self._target_yaw = yaw
        self._send("POSITION_TARGET_LOCAL_NED")
        self._send("POSITION_TARGET_GLOBAL_INT")

    def _global_to_enu(self, lat: float, lon: float, alt: float, frame: int) -> np.ndarray:
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
                and -90 <= lat <= 90 and -180 <= lon <= 180):
            raise _Reject(mav2.MAV_RESULT_DENIED, "Target: latitude/longitude out of range")
        e, n = self.geo.to_local(lon, lat)
        if frame in (mav2.MAV_FRAME_GLOBAL, mav2.MAV_FRAME_GLOBAL_INT):
            z = alt - self.geo.alt
        else:                           # relative to home (terrain frames: the ground is flat, at home)
            z = alt + self.home[2]
        return np.array([float(e), float(n), float(z)])

    def _position_target(self, t: str, m) -> None:
        st = self._st
        if self.mode != "GUIDED" or not st.armed or not st.airborne:
            self.stats.targets_ignored += 1
            if self.stats.targets_ignored % 20 == 1:
                why = f"mode {self.mode}" if self.mode != "GUIDED" else ("not armed" if not st.armed else "not flying")
                self.statustext(mav2.MAV_SEVERITY_WARNING, f"Guided target ignored: {why}")
            return
        mask = int(m.type_mask)
        pos_ok = not (mask & 0b111)
        vel_ok = not (mask & 0b111000)
        yaw = None
        if not (mask & 0b10000000000) and math.isfinite(m.yaw):
            yaw = fr.yaw_ned_to_enu(float(m.yaw))
        try:
            if pos_ok:
                if t == "SET_POSITION_TARGET_LOCAL_NED":
                    f = int(m.coordinate_frame)
                    off = np.array([m.x, m.y, m.z], dtype=float)
                    if f == mav2.MAV_FRAME_LOCAL_NED:
                        tgt = self.home + fr.ned_to_enu(off)
                    elif f == mav2.MAV_FRAME_LOCAL_OFFSET_NED:
                        tgt = st.position + fr.ned_to_enu(off)
                    elif f in (mav2.MAV_FRAME_BODY_NED, mav2.MAV_FRAME_BODY_OFFSET_NED):
                        c, s = math.cos(st.yaw), math.sin(st.yaw)
                        fwd, right, down = off
                        tgt = st.position + np.array([c * fwd + s * right, s * fwd - c * right, -down])
                    else:
                        raise _Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Guided: frame {f} not supported")
                else:
                    tgt = self._global_to_enu(m.lat_int / 1e7, m.lon_int / 1e7, float(m.alt), int(m.coordinate_frame))
                self._goto(tgt, yaw, "Guided")
            elif vel_ok:
                vn = np.array([m.vx, m.vy, m.vz], dtype=float)
                if not np.all(np.isfinite(vn)):
                    raise _Reject(mav2.MAV_RESULT_DENIED, "Guided: velocity not finite")
                if t == "SET_POSITION_TARGET_LOCAL_NED" and int(m.coordinate_frame) in (mav2.MAV_FRAME_BODY_NED,
                                                                                       mav2.MAV_FRAME_BODY_OFFSET_NED):
                    c, s = math.cos(st.yaw), math.sin(st.yaw)
                    ve = np.array([c * vn[0] + s * vn[1], s * vn[0] - c * vn[1], -vn[2]])
                else:
                    ve = fr.ned_to_enu(vn)
                rate = 0.0 if (mask & 0b100000000000) or not math.isfinite(m.yaw_rate) else -float(m.yaw_rate)
                self.v.set_velocity(ve, rate)
                self._target = None
                self._vel_until = self.v.t + self.cfg.velocity_timeout_s
            else:
                self.stats.targets_ignored += 1
        except _Reject as r:
            self.statustext(mav2.MAV_SEVERITY_WARNING, r.text)

    def _gimbal(self, pitch_deg: float | None, yaw_deg: float | None) -> None:
        g = self.v.gimbal
        tp, ty = g.target_deg
        p = tp if pitch_deg is None else pitch_deg
        y = ty if yaw_deg is None else yaw_deg
        if not self.v.set_gimbal(p, y, wait=False):
            self.statustext(mav2.MAV_SEVERITY_INFO, f"Gimbal: ({p:g}, {y:g}) deg limited")

    # --- the flight: modes, failsafe ---------------------------------------------------------
    def _fly(self, now: float) -> None:
        st, v = self._st, self.v
        if st.crashed and not self._crash_reported:
            self._crash_reported = True
            detail = next((e.detail for e in reversed(v.events()) if e.kind == "crash"), "")
            self.statustext(mav2.MAV_SEVERITY_CRITICAL, f"Crash: {detail}"[:150])
            self._target = None
            return
        if st.crashed:
            return
        if self._airborne_prev and not st.airborne:
            if st.armed:
                v.disarm()
                self.statustext(mav2.MAV_SEVERITY_INFO, "Land complete: disarmed")
            self._target = None
        self._airborne_prev = st.airborne
        if self.mode == "RTL" and st.armed and st.airborne:
            self._rtl_step()
        if self._vel_until and v.t > self._vel_until and v.mode == "velocity":
            self._vel_until = 0.0
            v.hold()

    def _rtl_step(self) -> None:
        st, v = self._st, self.v
        pos = np.asarray(st.position, dtype=float)
        alt = max(self.rtl_alt, float(pos[2] - self.home[2]))
        over_home = np.array([self.home[0], self.home[1], self.home[2] + alt])
        if self._rtl_phase == "start":
            self._rtl_phase = "climb"
            self._target = np.array([pos[0], pos[1], self.home[2] + alt])
            v.start_goto(self._target, self._cruise, None)
        elif self._rtl_phase == "climb" and abs(pos[2] - self._target[2]) < 0.5:
            self._rtl_phase = "return"
            self._target = over_home
            v.start_goto(self._target, self._cruise, None)
        elif self._rtl_phase == "return" and np.linalg.norm(pos[:2] - self.home[:2]) < 1.0 \
                and float(np.linalg.norm(st.velocity)) < 0.5:
            self._rtl_phase = "land"
            self._target = None
            v.start_land()

    def _failsafe(self, now: float) -> None:
        cfg, st = self.cfg, self._st
        if cfg.failsafe_action == "none" or self._last_gcs_hb is None:
            return
        silence = now - self._last_gcs_hb
        if silence < cfg.failsafe_timeout_s or not (st.armed and st.airborne) or st.crashed:
            return
        if self.mode in ("RTL", "LAND"):
            return
        if self.failsafes and self.failsafes[-1][0] >= self._last_gcs_hb:
            return                        # this silence already triggered it (the GCS may switch back)
        action = "RTL" if cfg.failsafe_action == "rtl" else "LAND"
        self.failsafes.append((now, float(self.v.t), action, silence))
        self.statustext(mav2.MAV_SEVERITY_CRITICAL, f"GCS Failsafe: no heartbeat for {silence:.1f} s, {action}")
        self._enter(action)

    # --- telemetry and camera ----------------------------------------------------------------
    def _telemetry(self, now: float) -> None:
        for name, hz in self._rates.items():
            if hz <= 0:
                continue
            due = self._next_send.get(name, 0.0)
            if now >= due:
                self._next_send[name] = max(due + 1.0 / hz, now) if due else now + 1.0 / hz
                self._send(name)

    def _camera(self, now: float) -> None:
        if self.video is None or self.video.clients <= 0 or now < self._next_frame:
            return
        self._next_frame = max(self._next_frame + 1.0 / self.cfg.video_fps, now)
        f = self.v.capture()
        self.camera_log.append((float(f.t), np.asarray(f.position, dtype=float).copy()))
        self.video.publish_rgb(f.rgb, float(f.t))


def _param_id(raw) -> str:
    s = raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return s.split("\x00")[0].strip()


def _loopback_host(host: str) -> bool:
    from .link import is_loopback

    return is_loopback(host)


def _geo_frame(scenario):
    g = getattr(scenario, "grid", None)
    if g is not None:
        return g.frame
    city = getattr(scenario, "city", None)
    if city is not None and getattr(city, "frame", None) is not None:
        return city.frame
    raise VehicleError(f"world {getattr(scenario, 'name', '?')} has no geo frame: the SITL needs a city")


_MSG_BY_ID = {getattr(mav2, f"MAVLINK_MSG_ID_{n}"): n for n in list(DEFAULT_RATES) + [
    "GIMBAL_MANAGER_INFORMATION", "GIMBAL_DEVICE_INFORMATION", "AUTOPILOT_VERSION"]}
_REQUESTABLE = set(_MSG_BY_ID.values())
