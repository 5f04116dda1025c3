"""
RISoUAV bridge: the vehicle side of the project, one subpackage per concept.

- `mavlink`: the MAVLink link, PX4 protocol facts, the offboard sequence, the bridge node.
- `sim`: the simulated PX4-style vehicle (risouav_sim).
- `log`: MCAP writing and reading, decoding, the recorder node, replay, log tools, reproduce.
- `run`: the YAML launcher and the UDP fault proxy for the MAVLink link.
- `mission`: the end-to-end mission runner and its figures.
- `cli`: the `risouav` command, one module per verb.

Core modules (link, px4, offboard, telemetry, sim, mcap_io, mcap_schema, decode) import no
rclpy; nodes and the command line sit on top of them.
"""
