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

**Modules.** This one holds :class:`SitlEndpoint`: the socket, its peers, the loop and the
datagram parser; the endpoint's behaviour comes from three mixins: :mod:`.sitl_telemetry` (what it
sends), :mod:`.sitl_commands` (what it does with what it receives) and :mod:`.sitl_flight` (modes,
fence, targets, RTL, failsafe). :mod:`.sitl_config` holds :class:`SitlConfig`, :class:`SitlStats`,
:class:`Truth` and the tables; they are importable from here too.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections import deque

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2  # MAVLink 2 codec, always

from ..sim.vehicle import sim_vehicle_for
from ..vehicle import VehicleError
from .link import LinkError, is_loopback, parse_connection
from .signing import setup_signing
from .sitl_commands import SitlCommands
from .sitl_config import (ARMABLE_MODES, DEFAULT_RATES, HOLD_MODES, MAX_PEERS, MODE_NAMES, MODES, SitlConfig,
                          SitlStats, Truth)
from .sitl_flight import SitlFlight
from .sitl_telemetry import SitlTelemetry
from .video import MjpegServer

__all__ = ["SitlEndpoint", "SitlConfig", "SitlStats", "Truth", "MODES", "MODE_NAMES", "HOLD_MODES",
           "ARMABLE_MODES", "DEFAULT_RATES", "MAX_PEERS"]


class _Sink:
    """File-like target of the pymavlink codec: frames go to every peer."""

    def __init__(self, ep: "SitlEndpoint") -> None:
        self.ep = ep

    def write(self, buf: bytes) -> None:
        self.ep._sendto_peers(bytes(buf))


class SitlEndpoint(SitlTelemetry, SitlCommands, SitlFlight):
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
                self._sock.bind(("127.0.0.1" if is_loopback(spec.host) else "0.0.0.0", 0))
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
            self.video = MjpegServer(cfg.video_bind, cfg.video_port)
        self._next_frame = 0.0
        self._wall0 = 0.0
        self._sim0 = 0.0
        self.closed = False
        self._snapshot()

    @property
    def address(self) -> tuple[str, int]:
        """Where the endpoint's socket is bound."""
        return self._sock.getsockname()[:2]

    @property
    def video_url(self) -> str | None:
        return self.video.url if self.video is not None else None

    # --- state ------------------------------------------------------------------------------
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

    # --- the socket -------------------------------------------------------------------------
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
        """Count ``m``, remember its sender as a peer and hand it to :meth:`_handle` when it is
        for this vehicle."""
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


def _geo_frame(scenario):
    g = getattr(scenario, "grid", None)
    if g is not None:
        return g.frame
    city = getattr(scenario, "city", None)
    if city is not None and getattr(city, "frame", None) is not None:
        return city.frame
    raise VehicleError(f"world {getattr(scenario, 'name', '?')} has no geo frame: the SITL needs a city")
