"""
The simulated vehicle on its MAVLink link: commander, airframe and telemetry in real time.

`SimVehicle` is the `Commander` (PX4's rules over the airframe) with the telemetry streams
of PX4 SITL on a `MavlinkLink`. Drive it with `step(t)` and `telemetry(t)` (sim time, s) at
the physics rate and feed received messages to `handle(msg, t)`; `run()` does all three in
real time (times the speed factor). No rclpy.
"""

import time

from risouav_bridge.sim.commander import Commander
from risouav_bridge.sim.telemetry import TelemetryStreams


class SimVehicle(Commander):
    """The vehicle: dynamics, PX4-like commander/navigator logic and the MAVLink endpoint."""

    def __init__(self, link, config=None, power_fn=None, log=print):
        super().__init__(link, config, power_fn, log)
        self.streams = TelemetryStreams(self, link)

    def telemetry(self, t):
        """Send every stream that is due at sim time t."""
        self.streams.send_due(t)

    def run(self, should_stop=lambda: False, duration=None):
        """Run physics, telemetry and reception in (scaled) real time until told to stop."""
        wall_dt = self.dt / self.config.speed_factor
        k = 0
        base = time.monotonic()
        while not should_stop():
            t = k * self.dt
            if duration is not None and t > duration:
                break
            self.step(t)
            self.telemetry(t)
            k += 1
            deadline = base + k * wall_dt
            now = time.monotonic()
            if now - deadline > 0.5:  # far behind (machine stalled): drop the backlog
                base = now - k * wall_dt
                deadline = now
            while True:
                remaining = deadline - time.monotonic()
                for msg in self.link.recv(max(0.0, remaining)):
                    self.handle(msg, self.t)
                if remaining <= 0:
                    break
