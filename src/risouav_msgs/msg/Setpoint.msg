# A Stage 2 setpoint p[k, epsilon] for the autopilot (Table II rows 8-9).
# header.stamp is the time the setpoint is for; header.frame_id is the ENU map frame.

std_msgs/Header header

# Stamp of the ambulance report (AmbulanceState.header.stamp) this setpoint was computed
# from: Stage 2 runs once per report, so the same reports, vehicle states and seed give the
# same setpoint (`risouav log reproduce`).
builtin_interfaces/Time source_stamp

# Position to reach at header.stamp. ENU, m.
geometry_msgs/Point position

# Velocity feed-forward towards the next slot. ENU, m/s.
geometry_msgs/Vector3 velocity

# Heading theta[k, epsilon] from consecutive positions, from the x (east) axis. rad.
float64 yaw

# Route segment k (1..K) and slot epsilon (1..E) the setpoint belongs to.
uint32 segment
uint32 slot

# Time along the ambulance's route schedule that the setpoint is for. s.
float64 route_time

# Base station serving this slot.
string bs_id
