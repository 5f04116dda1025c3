# Quality of the BS-RIS-MT link actually achieved at the flown position.

std_msgs/Header header

# SNR at the MT, eq. (8). dB.
float64 snr_db

# Achievable rate, eq. (9). bit/s/Hz.
float64 rate

# SNR_min of the scenario, eq. (11), for reference. dB.
float64 snr_min_db

# LoS flags of eq. (4): BS-RIS (LoS_BSRU), RIS-MT (LoS_RUMT), BS-MT (LoS_BSMT).
bool los_bsru
bool los_rumt
bool los_bsmt

# Serving base station.
string bs_id
