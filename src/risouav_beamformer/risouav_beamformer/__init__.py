"""RISoUAV passive beamforming: per-element RIS phase shifts, eq. (17), and achieved SNR."""
