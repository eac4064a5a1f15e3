"""How the SITL endpoint flies: ArduCopter flight modes over the simulator's own ones, the
geofence (the world's grid), guided position and velocity targets, RTL's climb / return / land
legs, and the ground-station failsafe.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2

from . import frames as fr
from .sitl_config import HOLD_MODES, Reject


class SitlFlight:
    """The flight half of :class:`~.sitl.SitlEndpoint` (a mixin: it uses the endpoint's
    simulation ``v``, last state ``_st``, ``mode``, ``home``, ``geo``, ``cfg``, ``stats``, the
    target ``_target`` / ``_target_yaw`` and ``statustext``)."""

    # --- geofence and RTL altitude ----------------------------------------------------------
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

    def _check_fence(self, tgt, what: str) -> None:
        if not self.inside_fence(tgt):
            self.stats.fence_rejected += 1
            e0, n0, e1, n1, top = self._fence
            raise Reject(mav2.MAV_RESULT_DENIED,
                         f"Fence: {what} target ({tgt[0]:.1f}, {tgt[1]:.1f}, {tgt[2]:.1f}) outside "
                         f"[{e0:.0f}..{e1:.0f}] x [{n0:.0f}..{n1:.0f}] x [0..{top:.0f}] m")

    # --- modes and targets ------------------------------------------------------------------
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

    def _goto(self, tgt: np.ndarray, yaw: float | None, what: str) -> None:
        if not np.all(np.isfinite(tgt)):
            raise Reject(mav2.MAV_RESULT_DENIED, f"{what}: target not finite")
        self._check_fence(tgt, what)
        self.v.start_goto(tgt, self._cruise, yaw)
        self._target = tgt
        self._target_yaw = yaw
        self._send("POSITION_TARGET_LOCAL_NED")
        self._send("POSITION_TARGET_GLOBAL_INT")

    def _global_to_enu(self, lat: float, lon: float, alt: float, frame: int) -> np.ndarray:
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
                and -90 <= lat <= 90 and -180 <= lon <= 180):
            raise Reject(mav2.MAV_RESULT_DENIED, "Target: latitude/longitude out of range")
        e, n = self.geo.to_local(lon, lat)
        if frame in (mav2.MAV_FRAME_GLOBAL, mav2.MAV_FRAME_GLOBAL_INT):
            z = alt - self.geo.alt
        else:                           # relative to home (terrain frames: the ground is flat, at home)
            z = alt + self.home[2]
        return np.array([float(e), float(n), float(z)])

    def _position_target(self, t: str, m) -> None:
        """SET_POSITION_TARGET_LOCAL_NED / GLOBAL_INT: a position or a velocity, GUIDED and flying
        only; a refusal is a STATUSTEXT (the message has no ACK)."""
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
        body = t == "SET_POSITION_TARGET_LOCAL_NED" and int(m.coordinate_frame) in (mav2.MAV_FRAME_BODY_NED,
                                                                                  mav2.MAV_FRAME_BODY_OFFSET_NED)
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
                    elif body:
                        tgt = st.position + _body_frd_to_enu(st.yaw, off)
                    else:
                        raise Reject(mav2.MAV_RESULT_UNSUPPORTED, f"Guided: frame {f} not supported")
                else:
                    tgt = self._global_to_enu(m.lat_int / 1e7, m.lon_int / 1e7, float(m.alt), int(m.coordinate_frame))
                self._goto(tgt, yaw, "Guided")
            elif vel_ok:
                vn = np.array([m.vx, m.vy, m.vz], dtype=float)
                if not np.all(np.isfinite(vn)):
                    raise Reject(mav2.MAV_RESULT_DENIED, "Guided: velocity not finite")
                ve = _body_frd_to_enu(st.yaw, vn) if body else fr.ned_to_enu(vn)
                rate = 0.0 if (mask & 0b100000000000) or not math.isfinite(m.yaw_rate) else -float(m.yaw_rate)
                self.v.set_velocity(ve, rate)
                self._target = None
                self._vel_until = self.v.t + self.cfg.velocity_timeout_s
            else:
                self.stats.targets_ignored += 1
        except Reject as r:
            self.statustext(mav2.MAV_SEVERITY_WARNING, r.text)

    # --- each tick: landing, RTL, velocity expiry, failsafe ---------------------------------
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


def _body_frd_to_enu(yaw: float, v) -> np.ndarray:
    """A body-frame (forward, right, down) vector in ENU, for a vehicle at ENU ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    fwd, right, down = v
    return np.array([c * fwd + s * right, s * fwd - c * right, -down])
