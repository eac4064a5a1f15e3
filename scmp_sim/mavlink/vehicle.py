"""``MavlinkVehicle``: the :class:`scmp_sim.vehicle.Vehicle` protocol over MAVLink 2 (pymavlink).

The same mission code flies the simulator and a MAVLink aircraft (ArduPilot Copter in GUIDED, or
PX4 in OFFBOARD with a setpoint stream); :func:`scmp_sim.links.open_vehicle` picks one.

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
gimbal angles linearly), through the M100's gimbal geometry (assets/m100/params.toml). Without
``video`` the vehicle has no camera images (``has_camera`` False, :meth:`capture` raises) and
:meth:`pose_frame` gives the camera's pose from the latest telemetry in a frame without pixels:
enough for the oracle perception, which reads only the pose (checking a link before a camera
stream is set up is what one does first with a real aircraft).

**Modules.** This one holds :class:`MavlinkVehicle`: the connection, the Vehicle protocol's verbs
and the listeners; the rest comes from three mixins: :mod:`.vehicle_telemetry` (the receive thread,
state, events, and every wait), :mod:`.vehicle_commands` (COMMAND_LONG / ACK, modes, setpoints)
and :mod:`.vehicle_camera` (frame times and camera poses).
"""

from __future__ import annotations

import math
import os
import threading
import time
from typing import Callable, Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2

from ..vehicle import Listeners, VehicleError, VehicleState, fly_to_cell
from ..vehicle.camera_modes import body_relative_yaw_deg, camera_mode
from .link import LinkError, open_connection, parse_connection
from .signing import load_key, setup_signing
from .vehicle_camera import VehicleCamera, m100_airframe
from .vehicle_commands import VehicleCommands
from .vehicle_telemetry import VehicleTelemetry
from .video import VideoSource

SETPOINT_HZ = 10.0                     # PX4 offboard stream (PX4 wants > 2 Hz)


class MavlinkVehicle(VehicleTelemetry, VehicleCommands, VehicleCamera):
    """A MAVLink 2 aircraft as a :class:`scmp_sim.vehicle.Vehicle` (see the module docstring).

    connect: connection string; geo: the world's GeoFrame (None: the vehicle's own origin is the
    world origin); grid: the world's GridMap for :meth:`goto_cell`; video: camera source (None:
    no images, ``has_camera`` False, :meth:`capture` raises, :meth:`pose_frame` works); signing_key: 32 bytes or a key file path (MAVLink 2 signing);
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
        self._init_telemetry()
        self._init_commands()
        self._listeners = Listeners()
        self._closed = False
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
        if not self._wait_until(lambda: self.target_system, timeout, None, poll_s=0.2):
            hint = " (signing: is the key the vehicle's?)" if self.conn.mav.signing.secret_key else ""
            raise LinkError(f"no heartbeat from a vehicle on {self.spec} within {timeout:g} s{hint}")
        # best effort: the streams and one-off messages this class reads (a vehicle may refuse some)
        for msg_id, hz in ((mav2.MAVLINK_MSG_ID_ATTITUDE, 20), (mav2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20),
                           (mav2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20), (mav2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 4),
                           (mav2.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS, 10),
                           (mav2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 4)):
            self._command_quiet(mav2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        for msg_id in (mav2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mav2.MAVLINK_MSG_ID_HOME_POSITION,
                       mav2.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION):
            self._command_quiet(mav2.MAV_CMD_REQUEST_MESSAGE, msg_id)
        self._wait_until(lambda: self._origin_enu is not None and self._has_position(), min(5.0, timeout), None)
        if not self._has_position():
            raise LinkError(f"vehicle {self.target_system} on {self.spec} sends no position telemetry")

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

    def resume(self) -> None:
        """Accept commands again after a link loss (once heartbeats are back)."""
        if time.monotonic() - self._last_hb > self.link_timeout_s:
            raise VehicleError("cannot resume: still no heartbeat from the vehicle")
        with self._cond:
            self.lost = False
            self._event("link", "link resumed by the operator")

    # --- flying -------------------------------------------------------------------------------
    def arm(self) -> None:
        self._check("arm")
        if self._armed:
            return
        if self.autopilot != "px4":
            self._set_mode("GUIDED")
        self._command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, [1], "arm")
        self._wait_until(lambda: self._armed, 3.0, "arm", "arm: the vehicle's heartbeat does not show it armed")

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
        """Fly to the centre of a grid cell of the world (:func:`scmp_sim.vehicle.fly_to_cell`)."""
        return fly_to_cell(self, cell, speed_m_s, timeout_s, tolerance_m)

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
        g = m100_airframe().gimbal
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
        m = camera_mode(mode, error=VehicleError)
        self._hfov = m.hfov_deg
        # the mode's yaw is world-fixed (ENU): the gimbal pans against the airframe's heading
        self.set_gimbal(m.pitch_deg, body_relative_yaw_deg(m.yaw_deg, self.state().yaw), wait=False)

    def land(self, timeout_s: float | None = None) -> bool:
        """Land where the vehicle is; True once it is on the ground (and disarmed)."""
        self._check("land")
        if timeout_s is None:
            timeout_s = max(self.state().position[2] - self._ground_z(), 0.0) / 0.5 + 30.0
        return self._come_down(mav2.MAV_CMD_NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, math.nan], "land",
                               timeout_s)

    def rtl(self, timeout_s: float = 300.0) -> bool:
        """Return to launch and land there; True once on the ground."""
        self._check("return to launch")
        return self._come_down(mav2.MAV_CMD_NAV_RETURN_TO_LAUNCH, [], "return to launch", timeout_s)

    def _come_down(self, cmd: int, params: Sequence[float], what: str, timeout_s: float) -> bool:
        """Stop commanding positions, send ``cmd`` and wait until the vehicle is down and disarmed."""
        self._setpoint = None
        self._target_sent = None
        self._command(cmd, params, what)
        return self._wait_vehicle(lambda: not self._airborne() and not self._armed, timeout_s, what)

    def disarm(self, force: bool = False) -> None:
        self._check("disarm")
        self._command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, [0, 21196 if force else 0], "disarm")

    # --- listeners, closing -------------------------------------------------------------------
    def add_listener(self, callback: Callable[[VehicleState], None], hz: float) -> None:
        """Call ``callback(state)`` about every 1/hz vehicle seconds while commands run (in the
        caller's thread, never the receive thread)."""
        self._listeners.add(callback, hz, self._t)

    def remove_listener(self, callback: Callable[[VehicleState], None]) -> None:
        self._listeners.remove(callback)

    def _notify(self) -> None:
        if self._listeners:
            self._listeners.notify(self._t, self.state)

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
