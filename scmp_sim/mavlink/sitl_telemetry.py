"""What the SITL endpoint sends: every telemetry message from the simulation's state, the stream
schedule (rates in :data:`~.sitl_config.DEFAULT_RATES`, settable by MAV_CMD_SET_MESSAGE_INTERVAL),
STATUSTEXT, and the gimbal camera's frames to the MJPEG server.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2

from . import frames as fr
from .sitl_config import MODES, SENSORS


class SitlTelemetry:
    """The sending half of :class:`~.sitl.SitlEndpoint` (a mixin: it uses the endpoint's codec
    ``mav``, simulation ``v``, its last state ``_st``, ``mode``, ``home``, ``geo``, the targets
    and the stream tables ``_rates`` / ``_next_send``)."""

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

    def status_texts(self) -> list[tuple[int, str]]:
        """STATUSTEXTs sent so far (severity, text), the last 32."""
        return list(self._status_queue)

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
            m.gimbal_manager_information_send(self._boot_ms(), mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
                                              | mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
                                              | mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_ROLL_LOCK
                                              | mav2.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK, 1, 0.0, 0.0,
                                              *_gimbal_limits_rad(v.gimbal))
        elif name == "GIMBAL_DEVICE_INFORMATION":
            m.gimbal_device_information_send(self._boot_ms(), b"scmp-sim", b"Zenmuse Z3 (sim)", b"", 0, 0, 1,
                                             mav2.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS
                                             | mav2.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_AXIS, 0, 0.0, 0.0,
                                             *_gimbal_limits_rad(v.gimbal), 1)
        elif name == "AUTOPILOT_VERSION":
            caps = (mav2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | mav2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | mav2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | mav2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | mav2.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
            m.autopilot_version_send(caps, (4 << 24) | (5 << 16) | (0 << 8) | 255, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                     0, 0, 0x5C3D5153 + self.cfg.sysid)
        else:
            raise KeyError(name)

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

    def _telemetry(self, now: float) -> None:
        """Send every stream that is due (wall clock ``now``)."""
        for name, hz in self._rates.items():
            if hz <= 0:
                continue
            due = self._next_send.get(name, 0.0)
            if now >= due:
                self._next_send[name] = max(due + 1.0 / hz, now) if due else now + 1.0 / hz
                self._send(name)

    def _camera(self, now: float) -> None:
        """Render and publish a camera frame when one is due and a client watches."""
        if self.video is None or self.video.clients <= 0 or now < self._next_frame:
            return
        self._next_frame = max(self._next_frame + 1.0 / self.cfg.video_fps, now)
        f = self.v.capture()
        self.camera_log.append((float(f.t), np.asarray(f.position, dtype=float).copy()))
        self.video.publish_rgb(f.rgb, float(f.t))


def _gimbal_limits_rad(g) -> tuple[float, float, float, float]:
    """The gimbal's (pitch min, pitch max, yaw min, yaw max) in MAVLink's sense (rad, yaw right
    positive) from the simulator's limits (deg, yaw left positive)."""
    return (math.radians(g.pitch_min_deg), math.radians(g.pitch_max_deg),
            -math.radians(g.yaw_max_deg), -math.radians(g.yaw_min_deg))
