"""The MAVLink link: MavlinkVehicle (a real or simulated aircraft over MAVLink 2) and the SITL endpoint."""
