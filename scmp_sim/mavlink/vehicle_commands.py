"""How :class:`~.vehicle.MavlinkVehicle` commands the aircraft: COMMAND_LONG with COMMAND_ACK and
retries, flight modes (ArduPilot or PX4), and position / velocity setpoints (a position target
counts as accepted when the vehicle echoes it, refused when a STATUSTEXT says so).
"""

from __future__ import annotations

import threading
import time
from typing import Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..vehicle import VehicleError
from . import frames as fr
from .modes import APM_MODES, PX4_MODES

RESULTS = {getattr(mav2, n): n[len("MAV_RESULT_"):] for n in dir(mav2)
           if n.startswith("MAV_RESULT_") and n != "MAV_RESULT_ENUM_END"}
POS_ONLY = 0b0000101111111000          # x, y, z used; velocity, acceleration, yaw rate ignored; yaw ignored
POS_YAW = 0b0000100111111000           # ... and yaw used
VEL_ONLY = 0b0000011111000111          # vx, vy, vz and yaw rate used


class VehicleCommands:
    """The commanding half of :class:`~.vehicle.MavlinkVehicle` (a mixin: it uses the vehicle's
    ``conn``, the telemetry of :class:`~.vehicle_telemetry.VehicleTelemetry` and its waits)."""

    def _init_commands(self) -> None:
        self._send_lock = threading.Lock()
        self._speed_sent: float | None = None
        self._target_sent: np.ndarray | None = None
        self._yaw_sent: float | None = None
        self._setpoint: tuple | None = None          # PX4 stream: (kind, ENU position or velocity, yaw)

    def _send(self, fn: str, *args) -> None:
        with self._send_lock:
            getattr(self.conn.mav, fn)(*args)

    def _check(self, what: str) -> None:
        if self._closed:
            raise VehicleError(f"cannot {what}: the link is closed")
        if self.lost:
            raise VehicleError(f"cannot {what}: link lost (no heartbeat from vehicle {self.target_system} "
                               f"for > {self.link_timeout_s:g} s)")
        if self._crashed:
            raise VehicleError(f"cannot {what}: the vehicle crashed ({self._crash_detail})")

    # --- COMMAND_LONG -------------------------------------------------------------------------
    def _command(self, cmd: int, params: Sequence[float], what: str, tries: int | None = None) -> None:
        """COMMAND_LONG with retries; raises VehicleError unless ACCEPTED."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        n = tries or self.retries
        t_first = time.monotonic()
        for k in range(n):
            t_sent = time.monotonic()
            self._send("command_long_send", self.target_system, self.target_component, cmd, k, *p)
            while (ack := self._wait_until(lambda: self._take_ack(cmd, t_sent), self.ack_timeout_s, what)) is not None:
                if ack[2] == mav2.MAV_RESULT_IN_PROGRESS:
                    continue                       # the vehicle works on it: another ack_timeout_s
                if ack[2] == mav2.MAV_RESULT_ACCEPTED:
                    return
                time.sleep(0.05)                   # the STATUSTEXT that says why follows the ACK
                with self._cond:
                    why = self._last_text(t_first - 0.05, mav2.MAV_SEVERITY_INFO)
                raise VehicleError(f"{what} refused by vehicle {self.target_system}: "
                                   f"{RESULTS.get(ack[2], ack[2])}" + (f" ({why})" if why else ""))
        raise VehicleError(f"{what}: no COMMAND_ACK from vehicle {self.target_system} after {n} tries "
                           f"({time.monotonic() - t_first:.1f} s)")

    def _take_ack(self, cmd: int, since: float) -> tuple | None:
        """The first COMMAND_ACK for ``cmd`` received since ``since``, taken off the list (hold ``_cond``)."""
        ack = next((a for a in self._acks if a[0] >= since and a[1] == cmd), None)
        if ack is not None:
            self._acks.remove(ack)
        return ack

    def _command_quiet(self, cmd: int, *p: float) -> bool:
        try:
            self._command(cmd, list(p), "request", tries=1)
            return True
        except VehicleError:
            return False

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
        self._wait_until(lambda: self.mode == name, 3.0, f"mode {name}",
                         f"mode {name}: the vehicle's heartbeat does not show it")

    # --- setpoints ----------------------------------------------------------------------------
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
            if self._wait_until(lambda: self._target_answered(p, t_sent, what), self.ack_timeout_s, what):
                self._target_sent, self._yaw_sent = p.copy(), yaw
                return
        raise VehicleError(f"{what} to {_xyz(p)}: vehicle {self.target_system} did not acknowledge the position "
                           f"target after {self.retries} tries ({time.monotonic() - t_first:.1f} s; mode {self.mode})")

    def _target_answered(self, p: np.ndarray, since: float, what: str) -> bool:
        """Whether the vehicle echoed target ``p`` since ``since``; raises when a STATUSTEXT since
        then refused it (hold ``_cond``)."""
        if self._echo is not None and self._echo[0] >= since and np.linalg.norm(self._echo[1] - p) < 0.05:
            return True
        for t, sev, text in self._texts:
            if t >= since and sev <= mav2.MAV_SEVERITY_WARNING and (
                    text.lower().startswith(("fence", "guided")) or "reject" in text.lower()):
                raise VehicleError(f"{what} to {_xyz(p)} refused by vehicle {self.target_system}: {text}")
        return False


def _xyz(p) -> str:
    return f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f})"
