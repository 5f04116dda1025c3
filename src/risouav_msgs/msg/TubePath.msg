# The Stage 1 energy-efficient, LoS-secured tube path Phi (Table I row 13).

std_msgs/Header header

# The route this tube was planned for (MapRoute.route_id).
string route_id

# Chosen spheres S[k, q_k], k = 0..K, in route order.
TubeSphere[] spheres

# Per-segment inputs U[k] (eq. (13)), k = 1..K, one less than spheres:
# linear.x = v_x (m/s), linear.y = v_y (m/s), linear.z = u (m/s), angular.z = omega (rad/s).
geometry_msgs/Twist[] inputs

# Segment travel times T[k] the inputs were computed with. s.
float64[] segment_times

# Energy of the chosen chain, eq. (15), in the paper's units (weighted sum of speeds and
# accelerations, alpha_1 and alpha_2 applied).
float64 energy

# The same chain's propulsion energy from the rotary-wing power model (Zeng et al. 2019). J.
float64 energy_joules

# Exact number of valid chains (the paper's aleph), as a decimal integer: it can exceed 2^64.
string valid_chains

# Random seed the plan was drawn with (a plan is reproducible from seed and inputs).
uint64 seed
