"""Flight-mode tables: the custom modes of a HEARTBEAT, by autopilot.

One table per autopilot, shared by the SITL endpoint (which behaves as an ArduCopter) and
:class:`~.vehicle.MavlinkVehicle` (which reads and sets either autopilot's modes).
"""

from __future__ import annotations

#: ArduPilot Copter custom modes (ArduCopter/mode.h)
APM_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
             "POSHOLD": 16, "BRAKE": 17}
#: PX4 custom modes: (main << 16) | (sub << 24) (px4_custom_mode.h)
PX4_MODES = {"OFFBOARD": 6 << 16, "POSCTL": 3 << 16, "AUTO.LOITER": (4 << 16) | (3 << 24),
             "AUTO.RTL": (4 << 16) | (5 << 24), "AUTO.LAND": (4 << 16) | (6 << 24),
             "AUTO.TAKEOFF": (4 << 16) | (2 << 24)}
