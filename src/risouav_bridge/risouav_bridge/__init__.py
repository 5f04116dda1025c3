"""RISoUAV bridge: MAVLink bridge, simulated vehicle, MCAP recorder and the risouav command."""
