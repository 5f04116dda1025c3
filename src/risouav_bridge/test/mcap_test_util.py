"""Process helpers for the recorder, replay and bridge tests (launch_testing's shape)."""

import os
import signal
import subprocess
import sys

from risouav_bridge.run.launcher import ProcessSpec, RunningProcess

HERE = os.path.dirname(os.path.abspath(__file__))


class Proc(RunningProcess):
    """
    A child process with the tests' API on the launcher's RunningProcess.

    wait_for raises (assertWaitFor) instead of returning None; stop escalates like
    launch_testing's shutdown (sig, then SIGTERM, then SIGKILL) and returns the exit code.
    """

    def __init__(self, args, env=None):
        args = [str(a) for a in args]
        super().__init__(ProcessSpec(os.path.basename(args[0]), args, env=env), False, None)
        self.args = args

    @property
    def proc(self):
        """Return the subprocess.Popen."""
        return self.popen

    def wait_for(self, text, timeout):
        """Wait until a line containing text appears; return it; raise on timeout."""
        line = self.wait_for_output(text, timeout)
        if line is None:
            raise AssertionError(f'{text!r} not seen from {self.args}:\n{self.output}')
        return line

    def stop(self, sig=signal.SIGINT, timeout=20):
        """Send sig, then SIGTERM after timeout s, then SIGKILL; return the exit code."""
        for s, wait in ((sig, timeout), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
            if self.popen.poll() is not None:
                break
            self.popen.send_signal(s)
            try:
                self.popen.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self.join_output(5)
        return self.popen.returncode


def start_recorder(output, **params):
    """Start mcap_recorder on output with ROS parameters; wait for its 'ready' line."""
    args = ['mcap_recorder', '--ros-args', '-p', f'output:={output}']
    for key, value in params.items():
        args += ['-p', f'{key}:={value}']
    proc = Proc(args)
    try:
        proc.wait_for('ready', 30)
    except BaseException:
        proc.stop(signal.SIGKILL)
        raise
    return proc


def start_publisher(count):
    """Start the known-count publisher (mcap_test_publisher.py)."""
    return Proc([sys.executable, '-u', os.path.join(HERE, 'mcap_test_publisher.py'),
                 str(count)])
