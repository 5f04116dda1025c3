"""
The telemetry rates the bridge asks the autopilot for (MAV_CMD_SET_MESSAGE_INTERVAL).

PX4's onboard link streams ATTITUDE at 100 Hz and GLOBAL_POSITION_INT at 50 Hz. The bridge
reads the attitude's yaw with each LOCAL_POSITION_NED (30 Hz) and publishes one NavSatFix per
GLOBAL_POSITION_INT, so it asks for the rates it uses, as MAVSDK's set_rate_* calls do. That
takes a third of the vehicle's frames off the link, with their parsing, signature checks and
/mavlink/raw records. One command at a time, each until its COMMAND_ACK (PX4 answers
ACCEPTED, or FAILED for a message it does not stream), resent after `ack_timeout` s, at most
`attempts` times. The rates are asked again on every new link and after every reboot, since a
rebooted autopilot streams its defaults. Pure Python: the caller sends the commands it returns
and feeds in the ACKs.
"""

from risouav_bridge.mavlink import px4

MAV_CMD_SET_MESSAGE_INTERVAL = 511
ATTITUDE = 30
GLOBAL_POSITION_INT = 33
NAMES = {ATTITUDE: 'ATTITUDE', GLOBAL_POSITION_INT: 'GLOBAL_POSITION_INT'}


def interval_us(hz):
    """Return SET_MESSAGE_INTERVAL's param2 (us between messages) for a rate in Hz."""
    return 1e6 / float(hz)


class StreamRates:
    """Ask for each stream's rate in turn; status() says which the autopilot took."""

    def __init__(self, rates, ack_timeout=0.5, attempts=5):
        # rates: {msgid: Hz}; a rate <= 0 leaves that stream at the autopilot's own rate
        self.rates = {int(m): float(hz) for m, hz in rates.items() if float(hz) > 0}
        self.ack_timeout = float(ack_timeout)
        self.attempts = int(attempts)
        self._status = {}
        self._pending = []
        self._sent_at = None
        self._tries = 0
        self.counters = {'stream_rates_set': 0, 'stream_rates_refused': 0,
                         'stream_rates_unanswered': 0}

    def restart(self):
        """Ask for every rate again (a new link, or the autopilot rebooted)."""
        self._pending = sorted(self.rates)
        self._status = {m: 'asked' for m in self._pending}
        self._sent_at = None
        self._tries = 0

    def update(self, now):
        """Return the (command, params) to send now: the next request, or a resend."""
        if not self._pending:
            return []
        if self._sent_at is not None and now - self._sent_at < self.ack_timeout:
            return []
        msgid = self._pending[0]
        if self._tries >= self.attempts:  # no answer: leave it at the autopilot's rate
            self._finish('unanswered')
            return self.update(now)
        self._tries += 1
        self._sent_at = now
        return [(MAV_CMD_SET_MESSAGE_INTERVAL,
                 (float(msgid), interval_us(self.rates[msgid]), 0.0, 0.0, 0.0, 0.0, 0.0))]

    def on_ack(self, command, result, now):
        """Take a COMMAND_ACK; one for another command is not ours."""
        if command != MAV_CMD_SET_MESSAGE_INTERVAL or not self._pending or \
                self._sent_at is None or result == px4.MAV_RESULT_IN_PROGRESS:
            return
        if result == px4.MAV_RESULT_TEMPORARILY_REJECTED:
            self._sent_at = now  # resent after ack_timeout, within the attempts
            return
        self._finish('set' if result == px4.MAV_RESULT_ACCEPTED else 'refused')

    def _finish(self, outcome):
        self._status[self._pending.pop(0)] = outcome
        self.counters[f'stream_rates_{outcome}'] += 1
        self._sent_at = None
        self._tries = 0

    def status(self):
        """Return {stream name: 'asked' | 'set' | 'refused' | 'unanswered'} (the last asking)."""
        return {NAMES.get(m, str(m)): s for m, s in sorted(self._status.items())}
