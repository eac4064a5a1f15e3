"""What :class:`~.vehicle.MavlinkVehicle` knows of the aircraft: the receive thread, the latest
telemetry in world ENU, events, the link-loss watchdog, and the waits on all of it.

Every wait of the vehicle goes through :meth:`VehicleTelemetry._wait_until` (wall time) or
:meth:`VehicleTelemetry._wait_vehicle` (vehicle time, built on it).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Callable, TypeVar

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..vehicle import VehicleError, VehicleEvent, VehicleState
from . import frames as fr
from .modes import APM_MODES, PX4_MODES
from .vehicle_camera import Pose

T = TypeVar("T")
AIRBORNE_STATES = (mav2.MAV_LANDED_STATE_IN_AIR, mav2.MAV_LANDED_STATE_TAKEOFF, mav2.MAV_LANDED_STATE_LANDING)


class VehicleTelemetry:
    """The receiving half of :class:`~.vehicle.MavlinkVehicle` (a mixin: it uses the vehicle's
    ``conn``, ``geo``, ``link_timeout_s``, ``_listeners`` via ``_notify`` and ``_closed``)."""

    def _init_telemetry(self) -> None:
        """The state the receive thread keeps (all guarded by ``_cond``)."""
        self._cond = threading.Condition()
        self._events: list[VehicleEvent] = []
        self._acks: list = []
        self._texts: deque[tuple[float, int, str]] = deque(maxlen=64)   # (local time, severity, text)
        self._poses: deque[Pose] = deque(maxlen=600)
        self._clock: deque[tuple[float, float]] = deque(maxlen=600)      # (local monotonic, vehicle t)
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

    # --- the receive thread -------------------------------------------------------------------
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
                air = self._landed_state in AIRBORNE_STATES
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

    # --- the state ----------------------------------------------------------------------------
    def _event(self, kind: str, detail: str) -> None:
        pos = self._position() if self._has_position() else np.zeros(3)
        self._events.append(VehicleEvent(self._t, kind, detail, pos))

    def _origin_from(self, lat: float, lon: float, alt_m: float) -> np.ndarray:
        if self.geo is None:
            return np.zeros(3)
        e, n = self.geo.to_local(lon, lat)
        return np.array([float(e), float(n), alt_m - self.geo.alt])

    def _has_position(self) -> bool:
        return self._pos_local is not None or self._pos_global is not None

    def _position(self) -> np.ndarray:
        if self._pos_local is not None and (self._origin_enu is not None or self.geo is None):
            o = self._origin_enu if self._origin_enu is not None else np.zeros(3)
            return o + self._pos_local
        if self._pos_global is not None:
            return self._pos_global.copy()
        return self._pos_local.copy() if self._pos_local is not None else np.zeros(3)

    def _record_pose(self) -> None:
        if not self._has_position():
            return
        p = Pose(self._t, self._position(), self._att.copy(), self._gimbal[0], self._gimbal[1])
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
            return self._landed_state in AIRBORNE_STATES
        return bool(self._position()[2] - self._ground_z() > 0.5)

    def _ground_z(self) -> float:
        return float(self._home_enu[2]) if self._home_enu is not None else 0.0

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

    def _last_text(self, since: float, max_severity: int = mav2.MAV_SEVERITY_WARNING) -> str:
        for t, sev, text in reversed(self._texts):
            if t >= since and sev <= max_severity:
                return text
        return ""

    # --- waiting ------------------------------------------------------------------------------
    def _wait_until(self, check: Callable[[], T], timeout_s: float, what: str | None, fail: str | None = None, *,
                    poll_s: float = 0.1, each: Callable[[], None] | None = None) -> T | None:
        """Wait on the receive thread until ``check()`` (called holding ``_cond``) returns
        something true, and return that; ``check`` may raise to end the wait. After ``timeout_s``
        wall seconds: ``VehicleError(fail)`` when ``fail`` is given, else None. With ``what``, a
        link loss raises ``VehicleError(f"{what}: link lost")``. ``each`` runs before every check,
        outside the lock."""
        end = time.monotonic() + timeout_s
        while True:
            if each is not None:
                each()
            with self._cond:
                got = check()
                if got:
                    return got
                if what is not None and self.lost:
                    raise VehicleError(f"{what}: link lost")
                left = end - time.monotonic()
                if left <= 0:
                    if fail is not None:
                        raise VehicleError(fail)
                    return None
                self._cond.wait(min(left, poll_s))

    def _wait_vehicle(self, pred: Callable[[], bool], timeout_s: float, what: str) -> bool:
        """Wait until ``pred()`` (True) or ``timeout_s`` of vehicle time pass or the vehicle
        crashes (False); runs the listeners meanwhile. A lost link or telemetry silence raises."""
        with self._cond:
            t0 = self._t

        def outcome() -> str | None:
            if pred():
                return "reached"
            if self.lost:
                raise VehicleError(f"{what}: link lost (no heartbeat from vehicle {self.target_system})")
            if self._crashed or self._t - t0 >= timeout_s:
                return "ended"
            if time.monotonic() - self._last_telemetry > self.link_timeout_s:
                raise VehicleError(f"{what}: no telemetry from vehicle {self.target_system} for "
                                   f"{self.link_timeout_s:g} s")
            return None

        return self._wait_until(outcome, math.inf, None, poll_s=0.05, each=self._notify) == "reached"
