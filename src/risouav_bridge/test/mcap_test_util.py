"""Process helpers for the recorder/replay tests (launch_testing's shape, without launch)."""

import os
import signal
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))


class Proc:
    """A child process whose merged output is collected by a thread, with waits on lines."""

    def __init__(self, args):
        self.args = args
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1)
        self.lines = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def output(self):
        """Everything the process printed so far."""
        return ''.join(self.lines)

    def wait_for(self, text, timeout):
        """Wait until a line containing text appears (assertWaitFor); raise on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in ln for ln in self.lines):
                return
            if self.proc.poll() is not None and not self._thread.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f'{text!r} not seen from {self.args}:\n{self.output}')

    def stop(self, sig=signal.SIGINT, timeout=20):
        """Send sig, escalate like launch_testing (SIGTERM, then SIGKILL); return the code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
        self._thread.join(timeout=5)
        return self.proc.returncode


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
