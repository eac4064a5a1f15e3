"""What the SITL endpoint does with a message it received: HEARTBEAT (the GCS failsafe's clock),
COMMAND_LONG / COMMAND_INT (each answered by COMMAND_ACK; a refusal also by STATUSTEXT), SET_MODE,
the guided targets (handed to :class:`~.sitl_flight.SitlFlight`), the gimbal, PARAM_*, TIMESYNC and
MISSION_REQUEST_LIST (no mission).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..vehicle import VehicleError
from .sitl_config import ARMABLE_MODES, DEFAULT_RATES, FORCE_DISARM, MIN_FLIGHT_ALT_M, MODE_NAMES, MSG_BY_ID, \
    REQUESTABLE, Reject


class SitlCommands:
    """The receiving half of :class:`~.sitl.SitlEndpoint` (a mixin: it uses the endpoint's codec
    ``mav``, simulation ``v``, last state ``_st``, ``mode``, ``stats``, the parameter table and
    the flight methods of :class:`~.sitl_flight.SitlFlight`)."""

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
            except Reject as r:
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

    # --- parameters -------------------------------------------------------------------------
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
        except Reject as r:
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
            self._send(MSG_BY_ID[int(p[0])])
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
                    raise Reject(mav2.MAV_RESULT_DENIED, "Disarm: vehicle is flying (force with 21196)")
                self.v.disarm()
                self._target = None
                self.statustext(mav2.MAV_SEVERITY_INFO, "Disarming motors")
                return A
            raise Reject(mav2.MAV_RESULT_DENIED, f"Arm: param1 must be 0 or 1, got {p[0]}")
        if cmd == mav2.MAV_CMD_DO_SET_MODE:
            if not (int(p[0]) & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) or not math.isfinite(p[1]):
                raise Reject(mav2.MAV_RESULT_DENIED, "Mode change needs a custom mode (base mode flag 1)")
            self._set_mode_custom(int(p[1]))
            return A
        if cmd == mav2.MAV_CMD_NAV_TAKEOFF:
            alt = float(p[6])
            if self.mode != "GUIDED":
                raise Reject(mav2.MAV_RESULT_DENIED, f"Takeoff: needs GUIDED mode, in {self.mode}")
            if not st.armed:
                raise Reject(mav2.MAV_RESULT_DENIED, "Takeoff: not armed")
            if st.airborne:
                raise Reject(mav2.MAV_RESULT_DENIED, "Takeoff: already flying")
            if not (math.isfinite(alt) and alt >= MIN_FLIGHT_ALT_M):
                raise Reject(mav2.MAV_RESULT_DENIED, f"Takeoff: altitude {alt} m must be >= {MIN_FLIGHT_ALT_M} m")
            if frame == mav2.MAV_FRAME_GLOBAL or frame == mav2.MAV_FRAME_GLOBAL_INT:
                alt -= self.geo.alt + self.home[2]
            tgt = np.array([st.position[0], st.position[1], self.home[2] + alt])
            self._check_fence(tgt, "Takeoff")
            self.v.start_takeoff(alt)
            self._target = tgt
            self._target_yaw = None
            return A
        if cmd in (mav2.MAV_CMD_NAV_LAND, mav2.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            what, mode = ("Land", "LAND") if cmd == mav2.MAV_CMD_NAV_LAND else ("RTL", "RTL")
            if not st.armed:
                raise Reject(mav2.MAV_RESULT_DENIED, f"{what}: not armed")
            self._enter(mode)
            return A
        if cmd == mav2.MAV_CMD_DO_CHANGE_SPEED:
            sp = float(p[1])
            if not (math.isfinite(sp) and sp > 0):
                raise Reject(mav2.MAV_RESULT_DENIED, f"Change speed: {p[1]} m/s must be > 0")
            self._cruise = sp
            self._params["WPNAV_SPEED"] = sp * 100.0
            if self.mode == "GUIDED" and self._target is not None and st.airborne and self.v.mode == "position":
                self.v.start_goto(self._target, self._cruise, self._target_yaw)
            return A
        if cmd == mav2.MAV_CMD_DO_REPOSITION:
            if self.mode != "GUIDED" or not st.airborne:
                raise Reject(mav2.MAV_RESULT_DENIED, f"Reposition: needs GUIDED and flying, in {self.mode}")
            if not xy_int:
                raise Reject(mav2.MAV_RESULT_COMMAND_INT_ONLY, "Reposition: send it as COMMAND_INT")
            tgt = self._global_to_enu(p[4] / 1e7, p[5] / 1e7, float(p[6]), frame)
            if math.isfinite(p[0]) and p[0] > 0:
                self._cruise = float(p[0])
            self._goto(tgt, None, "Reposition")
            return A
        if cmd in (mav2.MAV_CMD_DO_MOUNT_CONTROL, mav2.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW):
            yaw = p[2] if cmd == mav2.MAV_CMD_DO_MOUNT_CONTROL else p[1]   # mount: param3; manager: param2
            self._gimbal(float(p[0]) if math.isfinite(p[0]) else None, -float(yaw) if math.isfinite(yaw) else None)
            return A
        if cmd == mav2.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = MSG_BY_ID.get(int(p[0])) if finite else None
            if name is None or name not in self._rates:
                raise Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Message interval: message {p[0]} not streamed")
            us = float(p[1])
            if us == -1:
                self._rates[name] = 0.0
            elif us == 0:
                self._rates[name] = DEFAULT_RATES[name]
            elif us > 0:
                self._rates[name] = min(50.0, 1e6 / us)
            else:
                raise Reject(mav2.MAV_RESULT_DENIED, f"Message interval: {us} us")
            return A
        if cmd == mav2.MAV_CMD_REQUEST_MESSAGE:
            name = MSG_BY_ID.get(int(p[0])) if finite else None
            if name is None or name not in REQUESTABLE:
                raise Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Request message: {p[0]} not available")
            return A
        if cmd in (mav2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mav2.MAV_CMD_GET_HOME_POSITION):
            return A
        raise Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Command {cmd} not supported")

    def _arm(self) -> int:
        st = self._st
        if st.crashed:
            raise Reject(mav2.MAV_RESULT_FAILED, "PreArm: vehicle crashed")
        if st.armed:
            return mav2.MAV_RESULT_ACCEPTED
        if self.mode not in ARMABLE_MODES:
            raise Reject(mav2.MAV_RESULT_DENIED, f"Arm: mode {self.mode} not armable")
        if st.airborne:
            raise Reject(mav2.MAV_RESULT_DENIED, "Arm: not on the ground")
        if not self.inside_fence(st.position):
            raise Reject(mav2.MAV_RESULT_DENIED, "PreArm: vehicle outside the fence")
        self.v.arm()
        self.statustext(mav2.MAV_SEVERITY_INFO, "Arming motors")
        return mav2.MAV_RESULT_ACCEPTED

    def _set_mode_custom(self, custom: int) -> None:
        name = MODE_NAMES.get(custom)
        if name is None:
            raise Reject(mav2.MAV_RESULT_DENIED, f"Mode change to {custom} failed: unknown mode")
        if name == "AUTO":
            raise Reject(mav2.MAV_RESULT_DENIED, "Mode change to AUTO failed: no mission")
        self._enter(name)

    def _gimbal(self, pitch_deg: float | None, yaw_deg: float | None) -> None:
        """Point the gimbal (deg, yaw left positive; None: keep that axis's target)."""
        g = self.v.gimbal
        tp, ty = g.target_deg
        p = tp if pitch_deg is None else pitch_deg
        y = ty if yaw_deg is None else yaw_deg
        if not self.v.set_gimbal(p, y, wait=False):
            self.statustext(mav2.MAV_SEVERITY_INFO, f"Gimbal: ({p:g}, {y:g}) deg limited")


def _param_id(raw) -> str:
    s = raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return s.split("\x00")[0].strip()
