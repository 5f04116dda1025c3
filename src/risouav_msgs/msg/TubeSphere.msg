# One sphere S[k, q_k] of the Stage 1 tube path (Table I row 4).

# Route point index k of the sphere (0 = the UAV's start pose).
uint32 k

# Sphere centre Q[k, q_k]: the sampled UAV position. ENU, m.
geometry_msgs/Point center

# Sphere radius r. m.
float64 radius

# Heading theta[k, q_k] of the sample, from the x (east) axis. rad.
float64 yaw

# Identifier of the base station serving this sample (best SNR with LoS).
string bs_id

# SNR at the sphere centre with the optimal phase shifts, eq. (8)/(18). dB.
float64 snr_db
