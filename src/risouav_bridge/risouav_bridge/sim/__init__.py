"""
The simulated PX4-style vehicle (risouav_sim), pure Python/numpy, no rclpy.

- `config`: SimConfig (what the vehicle is, where it starts) and `sim_limits`, the eq. (1)/(14)
  limits as the scenario's UavLimits.
- `airframe`: Dynamics (eq. (1) with eq. (14)), Target, PositionController, GaussMarkov,
  Battery.
- `commander`: Commander, PX4's commander/navigator rules as an offboard client meets them.
- `telemetry`: TelemetryStreams, PX4 SITL's onboard stream set.
- `vehicle`: SimVehicle, all of it on a MAVLink link in (scaled) real time.
- `main`: the risouav_sim command line.
"""
