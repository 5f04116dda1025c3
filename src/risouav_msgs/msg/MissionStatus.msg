# Status of the mission as a node sees it.

uint8 IDLE=0
uint8 PLANNING=1
uint8 READY=2
uint8 TAKEOFF=3
uint8 FOLLOWING=4
uint8 HOLDING=5
uint8 LANDING=6
uint8 LANDED=7
uint8 FAILSAFE=8
uint8 ERROR=9

std_msgs/Header header

uint8 state
string state_name

# Reporting node and a human-readable message (the last error, if any).
string node
string message

# Route and plan in force (the last good ones).
string route_id
uint32 segment
uint32 slot
float64 route_time
