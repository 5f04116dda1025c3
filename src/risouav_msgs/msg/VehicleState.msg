# The vehicle state as the autopilot reports it over MAVLink, converted to ENU.

std_msgs/Header header

# Link to the autopilot alive (HEARTBEAT seen within the link timeout).
bool link_alive

# Armed (HEARTBEAT base_mode SAFETY_ARMED).
bool armed

# PX4 flight mode name (e.g. OFFBOARD, AUTO.LOITER, AUTO.LAND) and the raw custom_mode word.
string mode
uint32 custom_mode

# MAV_LANDED_STATE from EXTENDED_SYS_STATE (0 undefined, 1 on ground, 2 in air, 3 takeoff,
# 4 landing).
uint8 landed_state

# Position and velocity. ENU, m and m/s.
geometry_msgs/Point position
geometry_msgs/Vector3 velocity

# Heading from the x (east) axis. rad.
float64 yaw

# Battery: voltage (V), remaining fraction (0..1, NaN if unknown), energy consumed (J).
float32 battery_voltage
float32 battery_remaining
float64 energy_consumed

# Autopilot time since boot (s); a decrease means the vehicle rebooted.
float64 time_boot
