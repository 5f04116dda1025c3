"""
The simulated vehicle on its MAVLink links: commander, airframe and telemetry in real time.

`SimVehicle` is the `Commander` (PX4's rules over the airframe) with the telemetry streams
of PX4 SITL on a `MavlinkLink`, the onboard link, and optionally a second one for a ground
station (PX4 SITL's GCS link, UDP 14550), each with its own stream rates. Drive it with
`step(t)` and `telemetry(t)` (sim time, s) at the physics rate and feed received messages to
`handle(msg, t, link)`; `run()` does all three in real time (times the speed factor).
No rclpy.
"""

import time

from risouav_bridge.mavlink import px4
from risouav_bridge.sim.commander import Commander, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
from risouav_bridge.sim.services import autopilot_version
from risouav_bridge.sim.telemetry import GCS_RATES, TelemetryStreams

# Lockstep with the companion (--clock): TIMESYNC requests at LOCKSTEP_TIMESYNC_HZ (PX4: 10)
# and the physics held while the newest one the companion answered is more than LOCKSTEP_LAG
# s of sim time old (a request period of it), for at most LOCKSTEP_HOLD_MAX s of wall time per
# hold, and only while answers keep coming (a cut link or a dead bridge is never waited for:
# their failsafes must run on time). 0.25 s let the UAV fly on telemetry 3 m old at 12 m/s,
# and LoS in dense_urban fell to 24-60 % in full-suite runs at --speed 4.
LOCKSTEP_TIMESYNC_HZ = 50.0
LOCKSTEP_LAG = 0.08
LOCKSTEP_HOLD_MAX = 0.5
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_VERSION_ID = 148
MESSAGE_INTERVAL_ID = 244


class SimVehicle(Commander):
    """The vehicle: dynamics, PX4-like commander/navigator logic and the MAVLink endpoints."""

    def __init__(self, link, config=None, power_fn=None, log=print, gcs_link=None):
        super().__init__(link, config, power_fn, log)
        self._answer_heard = -1e9  # time.monotonic() of the companion's last TIMESYNC answer
        self.lockstep_held_s = 0.0
        self.streams = TelemetryStreams(self, link)
        self._streams_of = {id(link): self.streams}
        if gcs_link is not None:
            self.links.append(gcs_link)
            self.gcs_streams = TelemetryStreams(self, gcs_link, GCS_RATES)
            self._streams_of[id(gcs_link)] = self.gcs_streams

    def fail_estimate(self, kind, t, duration):
        """Fail the estimator (TelemetryStreams.fail_estimate) on every link."""
        for streams in self._streams_of.values():
            streams.fail_estimate(kind, t, duration)

    def local_position_valid(self, t):
        """Tell whether the local position estimate is valid (no NaN estimate fault now)."""
        fault = self.streams.estimate_fault
        return fault is None or fault[0] != 'nan' or t >= fault[1]

    def telemetry(self, t):
        """Send every stream that is due at sim time t, and pending parameter values."""
        for streams in self._streams_of.values():
            streams.send_due(t)
        self.param_protocol.send_due()

    def stream_command(self, msg, t):
        """
        Message requests and stream rates, as PX4's mavlink_receiver.cpp answers them.

        REQUEST_MESSAGE of AUTOPILOT_VERSION or of a stream message sends it now (ACCEPTED),
        of another message UNSUPPORTED (handle_request_message_command); SET_MESSAGE_INTERVAL
        of a stream the sim cannot send FAILED; GET_MESSAGE_INTERVAL answers MESSAGE_INTERVAL.
        """
        link = self._rx_link
        streams = self._streams_of[id(link)]
        cmd = msg.command
        if cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or \
                (cmd == MAV_CMD_REQUEST_MESSAGE and round(msg.param1) == AUTOPILOT_VERSION_ID):
            link.send(autopilot_version(link, self.system_id))
            return px4.MAV_RESULT_ACCEPTED
        if cmd == MAV_CMD_REQUEST_MESSAGE:
            if round(msg.param1) == MESSAGE_INTERVAL_ID:
                cmd, msg_id = MAV_CMD_GET_MESSAGE_INTERVAL, msg.param2
            else:
                return px4.MAV_RESULT_ACCEPTED if streams.request(msg.param1, t) else \
                    px4.MAV_RESULT_UNSUPPORTED
        else:
            msg_id = msg.param1
        if cmd == MAV_CMD_GET_MESSAGE_INTERVAL:
            link.send(link.mav.message_interval_encode(int(msg_id),
                                                       streams.interval_us(msg_id)))
            return px4.MAV_RESULT_ACCEPTED
        return px4.MAV_RESULT_ACCEPTED if streams.set_interval(msg_id, msg.param2, t) else \
            px4.MAV_RESULT_FAILED

    def run(self, should_stop=lambda: False, duration=None, on_time=None, lockstep=False):
        """
        Run physics, telemetry and reception in (scaled) real time until told to stop.

        on_time(t), if given, is called after each physics step with the sim time (the /clock
        of --clock); behind by more than 0.5 s, the sim drops the backlog and its time runs
        slower than speed_factor, which on_time then shows to everyone alike.

        lockstep (with --clock): PX4 SITL steps in lockstep with its simulator; here the
        physics also waits for the companion computer, whose TIMESYNC answers (requested at
        LOCKSTEP_TIMESYNC_HZ) say how far behind the vehicle's telemetry it is (kept within
        LOCKSTEP_LAG). A graph that cannot keep speed_factor on a loaded machine then slows
        the sim time for everyone, instead of flying on telemetry a second old. Only with sim
        time: a real vehicle never waits.
        """
        wall_dt = self.dt / self.config.speed_factor
        others = self.links[1:]
        if lockstep:
            self.streams.default_rates['TIMESYNC'] = LOCKSTEP_TIMESYNC_HZ
            self.streams.rates['TIMESYNC'] = LOCKSTEP_TIMESYNC_HZ
        k = 0
        base = time.monotonic()
        while not should_stop():
            t = k * self.dt
            if duration is not None and t > duration:
                break
            self.step(t)
            if on_time is not None:  # before the telemetry of t: its receipt is stamped >= t
                on_time(t)
            self.telemetry(t)
            k += 1
            deadline = base + k * wall_dt
            now = time.monotonic()
            if now - deadline > 0.5:  # far behind (machine stalled): drop the backlog
                base = now - k * wall_dt
                deadline = now
            while True:
                self._receive(others, deadline - time.monotonic())
                if deadline - time.monotonic() <= 0:
                    break
            if lockstep and self._companion_behind():
                held = time.monotonic()
                while self._companion_behind() and not should_stop() and \
                        time.monotonic() - held < LOCKSTEP_HOLD_MAX:
                    self._receive(others, 0.002)
                base += time.monotonic() - held   # the time held is not made up after
                self.counters['lockstep_holds'] = self.counters.get('lockstep_holds', 0) + 1
                self.lockstep_held_s += time.monotonic() - held

    def _receive(self, others, timeout):
        """Take what the ground station links and (up to timeout s) the onboard link sent."""
        for link in others:  # the ground station link, polled each step
            for msg in link.recv(0.0):
                self.handle(msg, self.t, link)
        replies = self.counters.get('timesync_replies', 0)
        for msg in self.link.recv(max(0.0, timeout)):
            self.handle(msg, self.t, self.link)
        if self.counters.get('timesync_replies', 0) != replies:
            self._answer_heard = time.monotonic()

    def _companion_behind(self):
        """Whether the companion answers TIMESYNC, lately, but more than LOCKSTEP_LAG late."""
        return self.companion_answered is not None and \
            self.t - self.companion_answered > LOCKSTEP_LAG and \
            time.monotonic() - self._answer_heard < LOCKSTEP_HOLD_MAX
