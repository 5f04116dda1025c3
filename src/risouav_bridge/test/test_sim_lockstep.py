"""
risouav_sim --clock steps in lockstep with its companion (issue 17, sim.vehicle.run).

The companion here is the test's own pymavlink endpoint, which answers the sim's TIMESYNC
requests promptly, then 0.3 s (wall) late, then not at all. The sim's speed is read from the
vehicle's own ATTITUDE time_boot_ms against the test's steady clock:
- answered promptly, the sim runs at about its speed factor;
- answered late, it holds its physics: far slower;
- not answered (a cut link, a dead bridge), it never waits: the speed factor again.
"""

import os
import subprocess
import time

from pymavlink import mavutil
import pytest
from risouav_bridge.run.launcher import free_udp_port
from risouav_fixtures import worker_domain

pytestmark = pytest.mark.e2e
SPEED = 4.0
PHASE_S = 4.0


def _phase(conn, seconds, answer_delay):
    """Run one phase; return the sim's speed (sim s per wall s) over it."""
    pending = []   # (wall time to answer, ts1)
    first = last = None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.01)
        now = time.monotonic()
        if msg is not None:
            kind = msg.get_type()
            if kind == 'ATTITUDE':
                sample = (now, msg.time_boot_ms * 1e-3)
                first = first or sample
                last = sample
            elif kind == 'TIMESYNC' and msg.tc1 == 0 and answer_delay is not None:
                pending.append((now + answer_delay, msg.ts1))
        while pending and pending[0][0] <= now:
            _, ts1 = pending.pop(0)
            conn.mav.timesync_send(time.monotonic_ns(), ts1)
    assert first is not None and last[0] > first[0] + 1.0, 'no ATTITUDE from the sim'
    return (last[1] - first[1]) / (last[0] - first[0])


def test_the_sim_waits_for_a_late_companion_and_never_for_a_silent_one(tmp_path):
    port = free_udp_port()
    env = dict(os.environ, ROS_DOMAIN_ID=str(worker_domain(200, 30, os.getpid())),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    conn = mavutil.mavlink_connection(f'udpin:127.0.0.1:{port}', source_system=1,
                                      source_component=191, dialect='common')
    sim = subprocess.Popen(['risouav_sim', '--connection', f'udpout:127.0.0.1:{port}',
                            '--gcs-connection', '', '--speed-factor', str(SPEED), '--clock'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    try:
        assert conn.wait_heartbeat(timeout=30) is not None, 'no HEARTBEAT from the sim'
        prompt = _phase(conn, PHASE_S, 0.0)
        late = _phase(conn, PHASE_S, 0.3)
        silent = _phase(conn, PHASE_S, None)
    finally:
        sim.terminate()
        out, _ = sim.communicate(timeout=20)
        conn.close()
    print(f'sim speed: answered at once {prompt:.2f}x, 0.3 s late {late:.2f}x, '
          f'not answered {silent:.2f}x')
    assert prompt > 0.6 * SPEED, out[-2000:]     # a loaded machine may not keep all of it
    assert late < 0.5 * prompt, out[-2000:]
    assert silent > 0.75 * prompt, out[-2000:]
    assert 'lockstep_held_s=' in out
