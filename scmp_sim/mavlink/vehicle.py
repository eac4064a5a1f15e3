"""``MavlinkVehicle``: the :class:`scmp_sim.vehicle.Vehicle` protocol over MAVLink 2 (pymavlink).

The same mission code flies the simulator and a MAVLink aircraft (ArduPilot Copter in GUIDED, or
PX4 in OFFBOARD with a setpoint stream); :func:`scmp_sim.mavlink.open_vehicle` picks one.

**Connection.** A connection string (:mod:`.link`); a GCS HEARTBEAT goes out at 1 Hz; the first
autopilot HEARTBEAT names the vehicle (system, component, autopilot type: ArduPilot or PX4). A
receive thread keeps the latest telemetry; commands run in the caller's thread.

**Frames.** Positions are the world's local ENU metres: LOCAL_POSITION_NED (NED from the
vehicle's EKF origin, GPS_GLOBAL_ORIGIN, else HOME_POSITION) shifted by that origin through the
world's :class:`~scmp_sim.world.geo.GeoFrame`; without an origin, GLOBAL_POSITION_INT through the
GeoFrame. Altitudes: AMSL is taken as the GeoFrame's height datum (the simulator does the same;
a real aircraft's AMSL differs from the ellipsoid by the geoid, metres: give the world's
``[frame] alt`` as the AMSL of its origin). Targets go out as SET_POSITION_TARGET_LOCAL_NED in
the same origin (or GLOBAL_INT without one). Attitude from ATTITUDE (FRD -> FLU), gimbal from
GIMBAL_DEVICE_ATTITUDE_STATUS, airborne from EXTENDED_SYS_STATE, rotor speeds from
ESC_TELEMETRY_1_TO_4 where sent (else an empty array). ``state().t`` is the vehicle's
``time_boot_ms`` (s): the simulator's own time behind the SITL endpoint.

**Commands.** COMMAND_LONG with COMMAND_ACK: ``ack_timeout_s`` per try, ``retries`` tries
(confirmation counting up); a refused command (any result but ACCEPTED) or one never
acknowledged raises :class:`~scmp_sim.vehicle.VehicleError` with one line (and the vehicle's last
STATUSTEXT, which says why). Position targets have no ACK in MAVLink: a new target counts as
accepted when the vehicle echoes it in POSITION_TARGET_LOCAL_NED / GLOBAL_INT, refused when it
says so in a STATUSTEXT (the SITL's geofence), unacknowledged otherwise. Blocking commands
(takeoff, goto, land) wait on telemetry in vehicle time. The gimbal: GIMBAL_MANAGER_SET_PITCHYAW
when the vehicle answers GIMBAL_MANAGER_INFORMATION (gimbal protocol v2; a message without ACK:
``wait=True`` confirms it by the gimbal's attitude), else MAV_CMD_DO_MOUNT_CONTROL (acknowledged).

**Link loss.** No vehicle HEARTBEAT for ``link_timeout_s``: the vehicle records a ``link``
event, stops commanding (the PX4 setpoint stream stops; nothing else is sent but GCS heartbeats,
so the aircraft's own failsafe takes over) and every later command raises ``VehicleError('link
lost ...')`` until :meth:`resume` is called.

**Camera.** ``video``: a :class:`~.video.VideoSource` URL or device; :meth:`capture` returns the
first frame that arrives after the call, its time the arrival time (minus ``video_latency_s``)
mapped to vehicle time through the telemetry clock, and its camera pose interpolated from the
pose history at that time (position linearly, attitude by normalised quaternion interpolation,
gimbal angles linearly), through the M100's gimbal geometry (assets/m100/params.toml).
"""

from __future__ import annotations

import math
import os
import threading
import time
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from . import frames as fr
from .link import LinkError, open_connection, parse_connection
from .signing import load_key, setup_signing
from ..vehicle import CameraFrame, VehicleError, VehicleEvent, VehicleState

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav2  # noqa: E402

APM_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
             "POSHOLD": 16, "BRAKE": 17}
#: PX4 custom modes: (main << 16) | (sub << 24) (px4_custom_mode.h)
PX4_MODES = {"OFFBOARD": 6 << 16, "POSCTL": 3 << 16, "AUTO.LOITER": (4 << 16) | (3 << 24),
             "AUTO.RTL": (4 << 16) | (5 << 24), "AUTO.LAND": (4 << 16) | (6 << 24),
             "AUTO.TAKEOFF": (4 << 16) | (2 << 24)}
RESULTS = {getattr(mav2, n): n[len("MAV_RESULT_"):] for n in dir(mav2)
           if n.startswith("MAV_RESULT_") and n != "MAV_RESULT_ENUM_END"}
POS_ONLY = 0b0000101111111000          # x, y, z used; velocity, acceleration, yaw rate ignored; yaw ignored
POS_YAW = 0b0000100111111000           # ... and yaw used
VEL_ONLY = 0b0000011111000111          # vx, vy, vz and yaw rate used
SETPOINT_HZ = 10.0                     # PX4 offboard stream (PX4 wants > 2 Hz)


@dataclass(frozen=True)
class _Pose:
    t: float
    position: np.ndarray
    attitude: np.ndarray
    gimbal_pitch: float
    gimbal_yaw: float


class MavlinkVehicle:
    """A MAVLink 2 aircraft as a :class:`scmp_sim.vehicle.Vehicle` (see the module docstring).

    connect: connection string; geo: the world's GeoFrame (None: the vehicle's own origin is the
    world origin); grid: the world's GridMap for :meth:`goto_cell`; video: camera source (None:
    :meth:`capture` raises); signing_key: 32 bytes or a key file path (MAVLink 2 signing);
    link_timeout_s: vehicle heartbeat silence counted as link loss; ack_timeout_s, retries:
    per command; connect_timeout_s: for the first heartbeat; cruise_speed: m/s when goto gets none.
    """

    def __init__(self, connect: str, *, geo=None, grid=None, video: str | None = None,
                 signing_key: bytes | str | os.PathLike | None = None, link_timeout_s: float = 3.0,
                 ack_timeout_s: float = 1.0, retries: int = 3, connect_timeout_s: float = 15.0,
                 cruise_speed: float = 5.0, video_latency_s: float = 0.0, source_system: int = 255,
                 source_component: int = 190) -> None:
        self.spec = parse_connection(connect)
        for name, v in (("link_timeout_s", link_timeout_s), ("ack_timeout_s", ack_timeout_s),
                        ("connect_timeout_s", connect_timeout_s), ("cruise_speed", cruise_speed)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise VehicleError(f"{name} must be a positive number, got {v!r}")
        key = None
        if signing_key is not None:
            key = bytes(signing_key) if isinstance(signing_key, (bytes, bytearray)) else load_key(signing_key)
            if len(key) != 32:
                raise VehicleError(f"a signing key has 32 bytes, got {len(key)}")
        self.geo = geo
        self.grid = grid
        self.link_timeout_s = float(link_timeout_s)
        self.ack_timeout_s = float(ack_timeout_s)
        self.retries = max(1, int(retries))
        self.cruise_speed = float(cruise_speed)
        self.video_latency_s = float(video_latency_s)
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._events: list[VehicleEvent] = []
        self._listeners: list[list] = []
        self._acks: list = []
        self._texts: deque[tuple[float, int, str]] = deque(maxlen=64)   # (local time, severity, text)
        self._poses: deque[_Pose] = deque(maxlen=600)
        self._clock: deque[tuple[float, float]] = deque(maxlen=600)      # (local monotonic, vehicle t)
        self._closed = False
        self.lost = False
        self.target_system = 0
        self.target_component = 0
        self.autopilot = ""
        self.custom_mode = -1
        self.system_status = 0
        self._armed = False
        self._crashed = False
        self._crash_detail = ""
        self._landed_state = 0
        self._t = 0.0
        self._pos_local: np.ndarray | None = None
        self._pos_global: np.ndarray | None = None
        self._vel = np.zeros(3)
        self._att = np.array([0.0, 0.0, 0.0, 1.0])
        self._rates = np.zeros(3)
        self._rotors = np.zeros(0)
        self._gimbal = (0.0, 0.0)
        self._gimbal_v2 = False
        self._gimbal_limits = None                   # (pitch_min, pitch_max, yaw_min, yaw_max) deg, ours
        self._origin_enu: np.ndarray | None = None
        self._home_enu: np.ndarray | None = None
        self._echo: tuple[float, np.ndarray] | None = None   # (local time, ENU target)
        self._last_hb = 0.0
        self._last_telemetry = 0.0
        self._airborne_seen = False
        self._speed_sent: float | None = None
        self._target_sent: np.ndarray | None = None
        self._yaw_sent: float | None = None
        self._setpoint: tuple | None = None          # PX4 stream: (type_mask, ned xyz, ned v, yaw, yaw_rate)
        self._hfov = 92.0
        self._video = None
        self.conn = open_connection(self.spec, source_system, source_component)
        if key is not None:
            setup_signing(self.conn.mav, key, link_id=1)
        self._rx = threading.Thread(target=self._rx_loop, name="mavlink-rx", daemon=True)
        self._rx.start()
        self._hb = threading.Thread(target=self._hb_loop, name="mavlink-gcs-heartbeat", daemon=True)
        self._hb.start()
        try:
            self._handshake(float(connect_timeout_s))
            if video is not None:
                from .video import VideoSource

                self._video = VideoSource(video)
        except BaseException:
            self.close()
            raise

    @classmethod
    def for_scenario(cls, scenario, connect: str, video: str | None = None, **kw) -> "MavlinkVehicle":
        """A vehicle flying ``scenario``'s world: its GeoFrame, grid and cruise speed."""
        grid = getattr(scenario, "grid", None)
        geo = grid.frame if grid is not None else getattr(getattr(scenario, "city", None), "frame", None)
        kw.setdefault("cruise_speed", float(getattr(scenario, "cruise_speed", 5.0)))
        return cls(connect, geo=geo, grid=grid, video=video, **kw)

    # --- connection ---------------------------------------------------------------------------
    def _handshake(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        with self._cond:
            while not self.target_system:
                left = end - time.monotonic()
                if left <= 0:
                    hint = " (signing: is the key the vehicle's?)" if self.conn.mav.signing.secret_key else ""
                    raise LinkError(f"no heartbeat from a vehicle on {self.spec} within {timeout:g} s{hint}")
                self._cond.wait(min(0.2, left))
        # best effort: the streams and one-off messages this class reads (a vehicle may refuse some)
        for msg_id, hz in ((mav2.MAVLINK_MSG_ID_ATTITUDE, 20), (mav2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20),
                           (mav2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20), (mav2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 4),
                           (mav2.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS, 10),
                           (mav2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 4)):
            self._command_quiet(mav2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        for msg_id in (mav2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mav2.MAVLINK_MSG_ID_HOME_POSITION,
                       mav2.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION):
            self._command_quiet(mav2.MAV_CMD_REQUEST_MESSAGE, msg_id)
        with self._cond:
            end2 = time.monotonic() + min(5.0, timeout)
            while (self._origin_enu is None or (self._pos_local is None and self._pos_global is None)) \
                    and time.monotonic() < end2:
                self._cond.wait(0.1)
            if self._pos_local is None and self._pos_global is None:
                raise LinkError(f"vehicle {self.target_system} on {self.spec} sends no position telemetry")

    def _command_quiet(self, cmd: int, *p: float) -> bool:
        try:
            self._command(cmd, list(p), "request", tries=1)
            return True
        except VehicleError:
            return False

    def _send(self, fn: str, *args) -> None:
        with self._send_lock:
            getattr(self.conn.mav, fn)(*args)

    def _hb_loop(self) -> None:
        """GCS heartbeat at 1 Hz; the PX4 offboard setpoint stream at SETPOINT_HZ while one is set."""
        next_hb = 0.0
        while not self._closed:
            now = time.monotonic()
            try:
                if now >= next_hb:
                    next_hb = now + 1.0
                    self._send("heartbeat_send", mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0,
                               mav2.MAV_STATE_ACTIVE)
                sp = self._setpoint
                if sp is not None and not self.lost:
                    self._send_setpoint(*sp)
            except Exception:     # a closed socket at shutdown
                pass
            time.sleep(1.0 / SETPOINT_HZ)

    def _rx_loop(self) -> None:
        conn = self.conn
        while not self._closed:
            try:
                m = conn.recv_msg()
            except Exception:     # socket closed under us, or a transport error: the watchdog reports it
                if self._closed:
                    return
                m = None
                time.sleep(0.05)
            if m is None:
                self._watchdog()
                try:
                    conn.select(0.05)
                except Exception:
                    time.sleep(0.05)
                continue
            try:
                self._on_message(m)
            except Exception:     # a malformed field must not kill the receive thread
                pass

    def _watchdog(self) -> None:
        if self.target_system and not self.lost and not self._closed:
            silence = time.monotonic() - self._last_hb
            if silence > self.link_timeout_s:
                with self._cond:
                    self.lost = True
                    self._setpoint = None
                    self._event("link", f"link lost: no heartbeat from vehicle {self.target_system} for {silence:.1f} s")
                    self._cond.notify_all()

    def resume(self) -> None:
        """Accept commands again after a link loss (once heartbeats are back)."""
        if time.monotonic() - self._last_hb > self.link_timeout_s:
            raise VehicleError("cannot resume: still no heartbeat from the vehicle")
        with self._cond:
            self.lost = False
            self._event("link", "link resumed by the operator")

    # --- telemetry ----------------------------------------------------------------------------
    def _event(self, kind: str, detail: str) -> None:
        pos = self._position() if (self._pos_local is not None or self._pos_global is not None) else np.zeros(3)
        self._events.append(VehicleEvent(self._t, kind, detail, pos))

    def _origin_from(self, lat: float, lon: float, alt_m: float) -> np.ndarray:
        if self.geo is None:
            return np.zeros(3)
        e, n = self.geo.to_local(lon, lat)
        return np.array([float(e), float(n), alt_m - self.geo.alt])

    def _position(self) -> np.ndarray:
        if self._pos_local is not None and (self._origin_enu is not None or self.geo is None):
            o = self._origin_enu if self._origin_enu is not None else np.zeros(3)
            return o + self._pos_local
        if self._pos_global is not None:
            return self._pos_global.copy()
        return self._pos_local.copy() if self._pos_local is not None else np.zeros(3)

    def _on_message(self, m) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            return
        src = m.get_srcSystem()
        now = time.monotonic()
        if t == "HEARTBEAT":
            if m.type == mav2.MAV_TYPE_GCS or m.autopilot == mav2.MAV_AUTOPILOT_INVALID:
                return
            with self._cond:
                if not self.target_system:
                    self.target_system, self.target_component = src, m.get_srcComponent()
                    self.autopilot = "px4" if m.autopilot == mav2.MAV_AUTOPILOT_PX4 else (
                        "ardupilot" if m.autopilot == mav2.MAV_AUTOPILOT_ARDUPILOTMEGA else f"autopilot {m.autopilot}")
                if src != self.target_system or m.get_srcComponent() != self.target_component:
                    return
                self._last_hb = now
                self._armed = bool(m.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED)
                if m.custom_mode != self.custom_mode and self.custom_mode != -1:
                    self._event("mode", f"mode {self.mode_name(m.custom_mode)}")
                self.custom_mode = int(m.custom_mode)
                self.system_status = int(m.system_status)
                if m.system_status in (mav2.MAV_STATE_EMERGENCY, mav2.MAV_STATE_FLIGHT_TERMINATION) and not self._crashed:
                    self._crashed = True
                    self._crash_detail = self._crash_detail or "the vehicle reports an emergency"
                    self._event("crash", self._crash_detail)
                self._cond.notify_all()
            return
        if not self.target_system or src != self.target_system:
            return
        with self._cond:
            if t == "ATTITUDE":
                self._t = m.time_boot_ms / 1000.0
                self._att = fr.attitude_from_mavlink(m.roll, m.pitch, m.yaw)
                self._rates = np.array([m.rollspeed, -m.pitchspeed, -m.yawspeed])
                self._clock.append((now, self._t))
                self._last_telemetry = now
                self._record_pose()
            elif t == "LOCAL_POSITION_NED":
                self._t = max(self._t, m.time_boot_ms / 1000.0)
                self._pos_local = fr.ned_to_enu((m.x, m.y, m.z))
                self._vel = fr.ned_to_enu((m.vx, m.vy, m.vz))
                self._last_telemetry = now
                self._record_pose()
            elif t == "GLOBAL_POSITION_INT":
                if self.geo is not None:
                    self._pos_global = self._origin_from(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0)
                if self._pos_local is None:
                    self._vel = fr.ned_to_enu((m.vx / 100.0, m.vy / 100.0, m.vz / 100.0))
                self._last_telemetry = now
            elif t == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                self._gimbal = fr.gimbal_from_quat_wxyz(m.q)
            elif t == "EXTENDED_SYS_STATE":
                prev = self._landed_state
                self._landed_state = int(m.landed_state)
                air = self._landed_state in (mav2.MAV_LANDED_STATE_IN_AIR, mav2.MAV_LANDED_STATE_TAKEOFF,
                                             mav2.MAV_LANDED_STATE_LANDING)
                if air and not self._airborne_seen:
                    self._airborne_seen = True
                    self._event("takeoff", f"airborne at t = {self._t:.2f} s")
                elif prev and not air and self._airborne_seen and self._landed_state == mav2.MAV_LANDED_STATE_ON_GROUND:
                    self._airborne_seen = False
                    p = self._position()
                    self._event("landed", f"landed at ({p[0]:.1f}, {p[1]:.1f}) m")
            elif t == "COMMAND_ACK":
                self._acks.append((now, int(m.command), int(m.result)))
                del self._acks[:-32]
            elif t == "STATUSTEXT":
                text = m.text.decode("ascii", "replace") if isinstance(m.text, bytes) else str(m.text)
                text = text.split("\x00")[0].strip()
                self._texts.append((now, int(m.severity), text))
                low = text.lower()
                if low.startswith("crash"):
                    if not self._crashed:
                        self._crashed = True
                        self._crash_detail = text
                        self._event("crash", text)
                elif "failsafe" in low:
                    self._event("failsafe", text)
                elif low.startswith("fence"):
                    self._event("limit", text)
            elif t in ("POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT"):
                if t == "POSITION_TARGET_LOCAL_NED":
                    o = self._origin_enu if self._origin_enu is not None else np.zeros(3)
                    tgt = o + fr.ned_to_enu((m.x, m.y, m.z))
                elif self.geo is not None:
                    tgt = self._origin_from(m.lat_int / 1e7, m.lon_int / 1e7, float(m.alt))
                else:
                    return
                self._echo = (now, tgt)
            elif t == "GPS_GLOBAL_ORIGIN":
                self._origin_enu = self._origin_from(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
            elif t == "HOME_POSITION":
                self._home_enu = self._origin_from(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
            elif t == "GIMBAL_MANAGER_INFORMATION":
                self._gimbal_v2 = True
                self._gimbal_limits = (math.degrees(m.pitch_min), math.degrees(m.pitch_max),
                                       -math.degrees(m.yaw_max), -math.degrees(m.yaw_min))
            elif t == "ESC_TELEMETRY_1_TO_4":
                self._rotors = np.asarray(m.rpm, dtype=float) * (2 * math.pi / 60.0)
            else:
                return
            self._cond.notify_all()

    def _record_pose(self) -> None:
        if self._pos_local is None and self._pos_global is None:
            return
        p = _Pose(self._t, self._position(), self._att.copy(), self._gimbal[0], self._gimbal[1])
        if self._poses and self._poses[-1].t == p.t:
            self._poses[-1] = p
        else:
            self._poses.append(p)

    def mode_name(self, custom: int | None = None) -> str:
        c = self.custom_mode if custom is None else custom
        table = PX4_MODES if self.autopilot == "px4" else APM_MODES
        for k, v in table.items():
            if v == c:
                return k
        return str(c)

    @property
    def mode(self) -> str:
        """The vehicle's flight mode name (from its HEARTBEAT)."""
        return self.mode_name()

    def _airborne(self) -> bool:
        if self._landed_state:
            return self._landed_state in (mav2.MAV_LANDED_STATE_IN_AIR, mav2.MAV_LANDED_STATE_TAKEOFF,
                                          mav2.MAV_LANDED_STATE_LANDING)
        ground = self._home_enu[2] if self._home_enu is not None else 0.0
        return bool(self._position()[2] - ground > 0.5)

    def state(self) -> VehicleState:
        with self._cond:
            return VehicleState(self._t, self._position(), self._vel.copy(), self._att.copy(), self._rates.copy(),
                                self._rotors.copy(), float(self._gimbal[0]), float(self._gimbal[1]), self._armed,
                                self._airborne(), self._crashed)

    def events(self) -> list[VehicleEvent]:
        with self._cond:
            return list(self._events)

    def status_texts(self) -> list[str]:
        """The vehicle's STATUSTEXTs received so far (the last 64)."""
        with self._cond:
            return [x[2] for x in self._texts]

    # --- commands -----------------------------------------------------------------------------
    def _check(self, what: str) -> None:
        if self._closed:
            raise VehicleError(f"cannot {what}: the link is closed")
        if self.lost:
            raise VehicleError(f"cannot {what}: link lost (no heartbeat from vehicle {self.target_system} "
                               f"for > {self.link_timeout_s:g} s)")
        if self._crashed:
            raise VehicleError(f"cannot {what}: the vehicle crashed ({self._crash_detail})")

    def _last_text(self, since: float, max_severity: int = mav2.MAV_SEVERITY_WARNING) -> str:
        for t, sev, text in reversed(self._texts):
            if t >= since and sev <= max_severity:
                return text
        return ""

    def _command(self, cmd: int, params: Sequence[float], what: str, tries: int | None = None) -> None:
        """COMMAND_LONG with retries; raises VehicleError unless ACCEPTED."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        n = tries or self.retries
        t_first = time.monotonic()
        for k in range(n):
            t_sent = time.monotonic()
            self._send("command_long_send", self.target_system, self.target_component, cmd, k, *p)
            end = t_sent + self.ack_timeout_s
            with self._cond:
                while True:
                    ack = next((a for a in self._acks if a[0] >= t_sent and a[1] == cmd), None)
                    if ack is not None and ack[2] == mav2.MAV_RESULT_IN_PROGRESS:
                        self._acks.remove(ack)
                        end = time.monotonic() + self.ack_timeout_s
                        continue
                    if ack is not None:
                        self._acks.remove(ack)
                        if ack[2] == mav2.MAV_RESULT_ACCEPTED:
                            return
                        self._cond.wait_for(lambda: False, 0.05)   # the STATUSTEXT that says why follows the ACK
                        why = self._last_text(t_first - 0.05, mav2.MAV_SEVERITY_INFO)
                        raise VehicleError(f"{what} refused by vehicle {self.target_system}: "
                                           f"{RESULTS.get(ack[2], ack[2])}" + (f" ({why})" if why else ""))
                    if self.lost:
                        raise VehicleError(f"{what}: link lost")
                    left = end - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(left)
        raise VehicleError(f"{what}: no COMMAND_ACK from vehicle {self.target_system} after {n} tries "
                           f"({time.monotonic() - t_first:.1f} s)")

    def _set_mode(self, name: str) -> None:
        if self.mode == name:
            return
        if self.autopilot == "px4":
            c = PX4_MODES[name]
            self._command(mav2.MAV_CMD_DO_SET_MODE, [mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (c >> 16) & 0xFF, c >> 24],
                          f"mode {name}")
        else:
            self._command(mav2.MAV_CMD_DO_SET_MODE, [mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, APM_MODES[name]],
                          f"mode {name}")
        self._wait_wall(lambda: self.mode == name, 3.0, f"mode {name}: the vehicle's heartbeat does not show it")

    def _wait_wall(self, pred: Callable[[], bool], timeout: float, fail: str) -> None:
        end = time.monotonic() + timeout
        with self._cond:
            while not pred():
                if self.lost:
                    raise VehicleError(f"{fail.split(':')[0]}: link lost")
                left = end - time.monotonic()
                if left <= 0:
                    raise VehicleError(fail)
                self._cond.wait(min(left, 0.1))

    def _wait_vehicle(self, pred: Callable[[], bool], timeout_s: float, what: str) -> bool:
        """Wait until ``pred()`` or ``timeout_s`` of vehicle time pass; runs the listeners."""
        with self._cond:
            t0 = self._t
        while True:
            self._notify()
            with self._cond:
                if pred():
                    return True
                if self.lost:
                    raise VehicleError(f"{what}: link lost (no heartbeat from vehicle {self.target_system})")
                if self._crashed:
                    return False
                if self._t - t0 >= timeout_s:
                    return False
                if time.monotonic() - self._last_telemetry > self.link_timeout_s:
                    raise VehicleError(f"{what}: no telemetry from vehicle {self.target_system} for "
                                       f"{self.link_timeout_s:g} s")
                self._cond.wait(0.05)

    def arm(self) -> None:
        self._check("arm")
        if self._armed:
            return
        if self.autopilot != "px4":
            self._set_mode("GUIDED")
        self._command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, [1], "arm")
        self._wait_wall(lambda: self._armed, 3.0, "arm: the vehicle's heartbeat does not show it armed")

    def _ground_z(self) -> float:
        return float(self._home_enu[2]) if self._home_enu is not None else 0.0

    def takeoff(self, altitude_m: float, timeout_s: float = 30.0) -> bool:
        """Climb to ``altitude_m`` above home and hover there."""
        self._check("take off")
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            raise VehicleError(f"take-off altitude must be > 0 m, got {altitude_m}")
        z = self._ground_z() + float(altitude_m)
        if self.autopilot == "px4":
            p = self.state().position
            self._start_setpoint(np.array([p[0], p[1], z]), None)
            self._set_mode("OFFBOARD")
        else:
            self._set_mode("GUIDED")
            self._command(mav2.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, 0, 0, float(altitude_m)], "take-off")
        return self._wait_vehicle(lambda: abs(self._position()[2] - z) < 0.3 and float(np.linalg.norm(self._vel)) < 0.5,
                                  timeout_s, "take-off")

    def _ned_target(self, p: np.ndarray) -> np.ndarray:
        o = self._origin_enu if self._origin_enu is not None else np.zeros(3)
        return fr.enu_to_ned(np.asarray(p, dtype=float) - o)

    def _send_position_target(self, p: np.ndarray, yaw: float | None) -> None:
        yaw_ned = fr.yaw_enu_to_ned(yaw) if yaw is not None else 0.0
        mask = POS_ONLY if yaw is None else POS_YAW
        if self._origin_enu is not None or self.geo is None:
            n = self._ned_target(p)
            self._send("set_position_target_local_ned_send", 0, self.target_system, self.target_component,
                       mav2.MAV_FRAME_LOCAL_NED, mask, *n, 0, 0, 0, 0, 0, 0, yaw_ned, 0)
        else:
            lon, lat = self.geo.to_lonlat(float(p[0]), float(p[1]))
            self._send("set_position_target_global_int_send", 0, self.target_system, self.target_component,
                       mav2.MAV_FRAME_GLOBAL_INT, mask, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                       float(p[2]) + self.geo.alt, 0, 0, 0, 0, 0, 0, yaw_ned, 0)

    def _send_setpoint(self, kind: str, a: np.ndarray, yaw: float | None) -> None:
        if kind == "pos":
            self._send_position_target(a, yaw)
        else:
            v = fr.enu_to_ned(a)
            self._send("set_position_target_local_ned_send", 0, self.target_system, self.target_component,
                       mav2.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, *v, 0, 0, 0, 0, -(yaw or 0.0))

    def _start_setpoint(self, p: np.ndarray, yaw: float | None) -> None:
        self._setpoint = ("pos", np.asarray(p, dtype=float), yaw)
        for _ in range(3):
            self._send_setpoint(*self._setpoint)

    def _target(self, p: np.ndarray, yaw: float | None, what: str) -> None:
        """Send a new position target and wait for the vehicle to echo it (or refuse it)."""
        if self.autopilot == "px4":
            self._setpoint = ("pos", p.copy(), yaw)
            if self.mode != "OFFBOARD":
                self._start_setpoint(p, yaw)
                self._set_mode("OFFBOARD")
        t_first = time.monotonic()
        for k in range(self.retries):
            t_sent = time.monotonic()
            self._send_position_target(p, yaw)
            end = t_sent + self.ack_timeout_s
            with self._cond:
                while True:
                    if self._echo is not None and self._echo[0] >= t_sent and np.linalg.norm(self._echo[1] - p) < 0.05:
                        self._target_sent, self._yaw_sent = p.copy(), yaw
                        return
                    for t, sev, text in self._texts:
                        if t >= t_sent and sev <= mav2.MAV_SEVERITY_WARNING and (
                                text.lower().startswith(("fence", "guided")) or "reject" in text.lower()):
                            raise VehicleError(f"{what} to ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) refused by vehicle "
                                               f"{self.target_system}: {text}")
                    if self.lost:
                        raise VehicleError(f"{what}: link lost")
                    left = end - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(left)
        raise VehicleError(f"{what} to ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}): vehicle {self.target_system} did not "
                           f"acknowledge the position target after {self.retries} tries "
                           f"({time.monotonic() - t_first:.1f} s; mode {self.mode})")

    def goto(self, position: Sequence[float], speed_m_s: float | None = None, yaw: float | None = None,
             tolerance_m: float = 0.3, timeout_s: float = 120.0) -> bool:
        """Fly a straight line to the ENU ``position`` at ``speed_m_s`` (default cruise); True when
        within ``tolerance_m`` before ``timeout_s`` of vehicle time."""
        self._check("fly")
        p = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise VehicleError(f"goto target must be finite, got {list(p)}")
        sp = float(speed_m_s or self.cruise_speed)
        if not (math.isfinite(sp) and sp > 0):
            raise VehicleError(f"speed must be > 0 m/s, got {speed_m_s}")
        if self._speed_sent is None or abs(sp - self._speed_sent) > 1e-6:
            self._command(mav2.MAV_CMD_DO_CHANGE_SPEED, [1, sp, -1, 0], f"speed {sp:g} m/s")
            self._speed_sent = sp
        if self.autopilot != "px4" and self.mode != "GUIDED":
            self._set_mode("GUIDED")
        same = (self._target_sent is not None and np.array_equal(self._target_sent, p) and self._yaw_sent == yaw)
        if not same:
            self._target(p, yaw, "goto")
        return self._wait_vehicle(lambda: float(np.linalg.norm(self._position() - p)) < tolerance_m, timeout_s, "goto")

    def goto_cell(self, cell: Sequence[int], speed_m_s: float | None = None, timeout_s: float = 120.0,
                  tolerance_m: float = 0.3) -> bool:
        if self.grid is None:
            raise VehicleError("this vehicle has no grid: give MavlinkVehicle(grid=...) to fly to cells")
        c = tuple(int(v) for v in cell)
        if not all(0 <= c[i] < self.grid.shape[i] for i in range(3)):
            raise VehicleError(f"cell {c} lies outside the grid {self.grid.shape}")
        return self.goto(self.grid.cell_centre_local(c), speed_m_s, None, tolerance_m, timeout_s)

    def hold(self) -> None:
        """Hold the current position (a position target where the vehicle is)."""
        self._check("hold")
        p = self.state().position
        self._target(np.asarray(p, dtype=float), None, "hold")

    def set_velocity(self, velocity: Sequence[float], yaw_rate: float = 0.0, duration_s: float = 0.0) -> None:
        """Track an ENU velocity (m/s) and yaw rate (rad/s, CCW); with ``duration_s`` > 0, for that
        long (resent at 10 Hz), else once (ArduPilot stops after 3 s without an update)."""
        self._check("set a velocity")
        v = np.asarray(velocity, dtype=float).reshape(3)
        if not (np.all(np.isfinite(v)) and math.isfinite(yaw_rate)):
            raise VehicleError(f"velocity must be finite, got {list(v)}, {yaw_rate}")
        if self.autopilot != "px4" and self.mode != "GUIDED":
            self._set_mode("GUIDED")
        self._target_sent = None
        sp = ("vel", v, float(yaw_rate))
        self._send_setpoint(*sp)
        if self.autopilot == "px4":
            self._setpoint = sp
        if duration_s > 0:
            end = self.state().t + duration_s
            while self.state().t < end:
                self._wait_vehicle(lambda: False, min(0.1, duration_s), "set a velocity")
                self._send_setpoint(*sp)

    def _gimbal_limits_deg(self) -> tuple[float, float, float, float]:
        if self._gimbal_limits is not None:
            return self._gimbal_limits
        from ..sim.airframe import load_airframe

        g = load_airframe().gimbal
        return (float(g.pitch_min_deg), float(g.pitch_max_deg), float(g.yaw_min_deg), float(g.yaw_max_deg))

    def set_gimbal(self, pitch_deg: float, yaw_deg: float = 0.0, wait: bool = True) -> bool:
        """Point the gimbal (pitch up positive, yaw left positive, degrees); False when the
        vehicle's limits saturate the command (a ``limit`` event); ``wait``: until it gets there."""
        self._check("point the gimbal")
        if not (math.isfinite(pitch_deg) and math.isfinite(yaw_deg)):
            raise VehicleError(f"gimbal angles must be finite, got {pitch_deg}, {yaw_deg}")
        lo_p, hi_p, lo_y, hi_y = self._gimbal_limits_deg()
        p = min(max(float(pitch_deg), lo_p), hi_p)
        y = min(max(float(yaw_deg), lo_y), hi_y)
        ok = (p == pitch_deg) and (y == yaw_deg)
        if not ok:
            with self._cond:
                self._event("limit", f"gimbal command ({pitch_deg:g}, {yaw_deg:g}) deg saturated to ({p:g}, {y:g})")
        if self._gimbal_v2:
            self._send("gimbal_manager_set_pitchyaw_send", self.target_system, self.target_component,
                       mav2.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | mav2.GIMBAL_MANAGER_FLAGS_PITCH_LOCK, 0,
                       math.radians(p), -math.radians(y), math.nan, math.nan)
        else:
            self._command(mav2.MAV_CMD_DO_MOUNT_CONTROL, [p, 0.0, -y, 0, 0, 0, mav2.MAV_MOUNT_MODE_MAVLINK_TARGETING],
                          "gimbal (DO_MOUNT_CONTROL)")
        if wait:
            reach = max(abs(p - math.degrees(self._gimbal[0])), abs(y - math.degrees(self._gimbal[1]))) / 60.0 + 2.0
            got = self._wait_vehicle(lambda: abs(math.degrees(self._gimbal[0]) - p) < 1.0
                                     and abs(math.degrees(self._gimbal[1]) - y) < 1.0, reach, "gimbal")
            if not got:
                raise VehicleError(f"gimbal: did not reach ({p:g}, {y:g}) deg within {reach:.1f} s (at "
                                   f"{math.degrees(self._gimbal[0]):.1f}, {math.degrees(self._gimbal[1]):.1f})")
        return ok

    def set_camera_mode(self, mode: str) -> None:
        """A planner camera mode (assets/m100/params.toml [camera_modes]) as gimbal set-points."""
        from ..vehicle.camera_modes import load_camera_modes

        modes = load_camera_modes()
        if mode not in modes:
            raise VehicleError(f"unknown camera mode {mode!r}; known: {', '.join(modes)}")
        m = modes[mode]
        self._hfov = m.hfov_deg
        self.set_gimbal(m.pitch_deg, m.yaw_deg, wait=False)

    def land(self, timeout_s: float | None = None) -> bool:
        """Land where the vehicle is; True once it is on the ground (and disarmed)."""
        self._check("land")
        if timeout_s is None:
            timeout_s = max(self.state().position[2] - self._ground_z(), 0.0) / 0.5 + 30.0
        self._setpoint = None
        self._target_sent = None
        self._command(mav2.MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan], "land")
        return self._wait_vehicle(lambda: not self._airborne() and not self._armed, timeout_s, "land")

    def rtl(self, timeout_s: float = 300.0) -> bool:
        """Return to launch and land there; True once on the ground."""
        self._check("return to launch")
        self._setpoint = None
        self._target_sent = None
        self._command(mav2.MAV_CMD_NAV_RETURN_TO_LAUNCH, [], "return to launch")
        return self._wait_vehicle(lambda: not self._airborne() and not self._armed, timeout_s, "return to launch")

    def disarm(self, force: bool = False) -> None:
        self._check("disarm")
        self._command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, [0, 21196 if force else 0], "disarm")

    # --- camera -------------------------------------------------------------------------------
    def vehicle_time_at(self, local: float) -> float:
        """Vehicle time (s) at local monotonic time ``local``, from the telemetry clock samples."""
        with self._cond:
            c = list(self._clock)
        if not c:
            return self._t
        ts = [a for a, _ in c]
        i = bisect_left(ts, local)
        if i <= 0:
            a, b = c[0], c[min(1, len(c) - 1)]
        elif i >= len(c):
            a, b = c[max(0, len(c) - 20)], c[-1]
        else:
            a, b = c[i - 1], c[i]
        if b[0] - a[0] <= 1e-9:
            return b[1] + (local - b[0])
        rate = (b[1] - a[1]) / (b[0] - a[0])
        return a[1] + rate * (local - a[0])

    def pose_at(self, t: float) -> _Pose:
        """The pose history interpolated at vehicle time ``t`` (clamped to the history's ends)."""
        with self._cond:
            h = list(self._poses)
        if not h:
            st = self.state()
            return _Pose(st.t, st.position, st.attitude, st.gimbal_pitch, st.gimbal_yaw)
        ts = [p.t for p in h]
        i = bisect_left(ts, t)
        if i <= 0:
            return h[0]
        if i >= len(h):
            return h[-1]
        a, b = h[i - 1], h[i]
        w = (t - a.t) / (b.t - a.t) if b.t > a.t else 1.0
        qb = b.attitude if float(np.dot(a.attitude, b.attitude)) >= 0 else -b.attitude
        q = (1 - w) * a.attitude + w * qb
        return _Pose(t, (1 - w) * a.position + w * b.position, q / np.linalg.norm(q),
                     (1 - w) * a.gimbal_pitch + w * b.gimbal_pitch, (1 - w) * a.gimbal_yaw + w * b.gimbal_yaw)

    def capture(self) -> CameraFrame:
        """The next video frame, with the camera pose at its time (see the module docstring)."""
        if self._video is None:
            raise VehicleError("this vehicle has no video source: give --video URL (or MavlinkVehicle(video=...))")
        self._notify()
        f = self._video.next_frame(time.monotonic(), timeout_s=5.0)
        t = self.vehicle_time_at(f.t_local - self.video_latency_s)
        pose = self.pose_at(t)
        from ..sim.airframe import load_airframe
        from ..sim.camera import camera_intrinsics
        from ..sim.gimbal import gimbal_rotation

        af = _airframe(load_airframe)
        rb = fr.quat_xyzw_to_matrix(pose.attitude)
        pos = pose.position + rb @ np.asarray(af.gimbal.mount_offset_m, dtype=float)
        rot = rb @ gimbal_rotation(pose.gimbal_pitch, pose.gimbal_yaw)
        h, w = f.rgb.shape[:2]
        k = camera_intrinsics(af, (w, h), hfov_deg=self._hfov)
        return CameraFrame(float(t), f.rgb, None, None, pos, rot, k, renderer="video")

    # --- listeners, closing -------------------------------------------------------------------
    def add_listener(self, callback: Callable[[VehicleState], None], hz: float) -> None:
        """Call ``callback(state)`` about every 1/hz vehicle seconds while commands run (in the
        caller's thread, never the receive thread)."""
        if not (hz > 0 and math.isfinite(hz)):
            raise VehicleError(f"listener rate must be > 0 Hz, got {hz!r}")
        self._listeners.append([callback, 1.0 / float(hz), self._t])

    def remove_listener(self, callback: Callable[[VehicleState], None]) -> None:
        self._listeners = [l for l in self._listeners if l[0] is not callback]

    def _notify(self) -> None:
        if not self._listeners:
            return
        t = self._t
        due = [l for l in self._listeners if t + 1e-9 >= l[2]]
        if not due:
            return
        st = self.state()
        for l in due:
            l[2] += l[1] * max(1, math.floor((t + 1e-9 - l[2]) / l[1]) + 1)
            l[0](st)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._video is not None:
            self._video.close()
        for th in (getattr(self, "_rx", None), getattr(self, "_hb", None)):
            if th is not None and th.is_alive():
                th.join(2.0)
        try:
            self.conn.close()
        except Exception:
            pass

    def __enter__(self) -> "MavlinkVehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_AIRFRAME = []


def _airframe(loader):
    if not _AIRFRAME:
        _AIRFRAME.append(loader())
    return _AIRFRAME[0]
