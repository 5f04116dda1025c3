# One raw MAVLink packet seen at the bridge, for recording the autopilot boundary.

uint8 TX=0
uint8 RX=1

std_msgs/Header header

# TX: bridge to vehicle; RX: vehicle to bridge.
uint8 direction

# MAVLink message id (-1 = could not be parsed) and the raw bytes as on the wire.
int32 msgid
uint8[] data
