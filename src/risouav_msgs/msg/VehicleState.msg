# The vehicle state as the autopilot reports it over MAVLink, converted to ENU.

std_msgs/Header header

# Link to the autopilot alive (HEARTBEAT seen within the link timeout).
bool link_alive

# Armed (HEARTBEAT base_mode SAFETY_ARMED).
bool armed

# PX4 flight mode name (e.g. OFFBOARD, AUTO.LOITER, AUTO.LAND) and the raw custom_mode word.
string mode
uint32 custom_mode

# MAV_LANDED_STATE from EXTENDED_SYS_STATE.
uint8 LANDED_STATE_UNDEFINED=0
uint8 LANDED_STATE_ON_GROUND=1
uint8 LANDED_STATE_IN_AIR=2
uint8 LANDED_STATE_TAKEOFF=3
uint8 LANDED_STATE_LANDING=4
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
