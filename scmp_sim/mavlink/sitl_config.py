"""The SITL endpoint's options, counters and tables: :class:`SitlConfig` (what ``scmp-sim sitl``
sets), :class:`SitlStats` (what the endpoint received and did), :class:`Truth` (the simulation
as of the last tick), the ArduCopter mode sets and the telemetry streams with their default rates.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav2  # MAVLink 2 codec, always

from .modes import APM_MODES

MODES = APM_MODES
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
#: Message id -> name of everything the endpoint sends: the streams and the one-off messages.
MSG_BY_ID = {getattr(mav2, f"MAVLINK_MSG_ID_{n}"): n for n in list(DEFAULT_RATES) + [
    "GIMBAL_MANAGER_INFORMATION", "GIMBAL_DEVICE_INFORMATION", "AUTOPILOT_VERSION"]}
REQUESTABLE = set(MSG_BY_ID.values())
SENSORS = (mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav2.MAV_SYS_STATUS_SENSOR_3D_MAG
           | mav2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav2.MAV_SYS_STATUS_SENSOR_GPS
           | mav2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav2.MAV_SYS_STATUS_AHRS
           | mav2.MAV_SYS_STATUS_SENSOR_BATTERY | mav2.MAV_SYS_STATUS_GEOFENCE)


@dataclass
class SitlConfig:
    """Options of the endpoint (see :mod:`.sitl`); times in seconds, distances in metres."""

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


class Reject(Exception):
    """A command refused: result code and the reason (sent as STATUSTEXT too)."""

    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result
        self.text = text
