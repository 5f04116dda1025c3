# The ambulance (MT) as it reports itself while driving its route.

std_msgs/Header header

# Route the ambulance is driving (MapRoute.route_id).
string route_id

# Position p^MT on the street. ENU, m (z = 0).
geometry_msgs/Point position

# Progress along the route expressed on the route's schedule: the time at which the planned
# ambulance would be where this one is. s, 0 at R[0], sum of T[k] at R[K].
float64 route_time

# Current segment k (1..K) and fraction travelled along it (0..1).
uint32 segment
float64 segment_fraction

# Ground speed. m/s.
float64 speed

# True once R[K] is reached.
bool finished
