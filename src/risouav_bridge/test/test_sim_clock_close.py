"""risouav_sim's /clock close: a teardown that hangs ends the process (code 1, stacks shown)."""

import subprocess
import sys
import textwrap
import time

CHILD = textwrap.dedent('''
    import sys, time
    from risouav_bridge.sim.main import close_clock

    class Clock:
        closed = False

        def close(self):
            if sys.argv[1] == 'hang':
                time.sleep(600)
            Clock.closed = True

    close_clock(Clock(), timeout=0.5)
    print('closed' if Clock.closed else 'not closed', flush=True)
''')


def run_child(mode):
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, '-c', CHILD, mode], capture_output=True, text=True,
                       timeout=60)
    return p, time.monotonic() - t0


def test_a_close_that_returns_goes_on():
    p, _ = run_child('ok')
    assert p.returncode == 0 and p.stdout.strip() == 'closed', (p.returncode, p.stderr)


def test_a_close_that_hangs_ends_the_process_with_its_stack():
    p, wall = run_child('hang')
    assert p.returncode == 1, (p.returncode, p.stdout, p.stderr)
    assert 'closed' not in p.stdout, p.stdout  # neither 'closed' nor 'not closed'
    assert 'Timeout' in p.stderr and 'in close' in p.stderr, p.stderr
    assert wall < 30, wall
