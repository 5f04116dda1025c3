# The ambulance's (MT's) map route as it shares it before the trip, eq. (13) / Table I rows 1-2.
# Frame: header.frame_id is the scenario's local ENU frame ("map"), metres.

std_msgs/Header header

# Identifier chosen by the sender; a new id (or new content) means a new route to plan.
string route_id

# Route points R[k], k = 0..K, on the street (z is ignored and should be 0). ENU, m.
geometry_msgs/Point[] route_points

# Segment travel times T[k] from R[k-1] to R[k], k = 1..K. s. Length = len(route_points) - 1.
float64[] segment_times

# The sender's signature over the whole message (Authentication.msg); empty = unsigned. Set by
# the dispatcher on ambulance/route; the onboard /route that route_listener republishes
# carries none (it is trusted by its publisher, not by a signature).
Authentication auth
