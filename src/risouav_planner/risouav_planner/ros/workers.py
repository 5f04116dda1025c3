"""Worker threads for node jobs that take seconds (off the executor, newest job wins)."""

import threading


class LatestJobWorker:
    """
    Runs fn(job) on a daemon thread for the newest job submitted; older waiting jobs are dropped.

    For work that takes seconds (Stage 1, Stage 2's slot sampling): off the executor, so the
    node keeps handling messages, and only the newest request is worth doing.
    """

    def __init__(self, fn):
        self._fn = fn
        self._lock = threading.Lock()
        self._waiting = None
        self._running = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def submit(self, job):
        """Queue job in place of any job still waiting."""
        with self._lock:
            self._waiting = job
        self._wake.set()

    def jobs(self):
        """Return the jobs waiting or running (None where there is none)."""
        with self._lock:
            return self._waiting, self._running

    def _loop(self):
        while not self._stop.is_set():
            if not self._wake.wait(0.2):
                continue
            self._wake.clear()
            with self._lock:
                job, self._waiting = self._waiting, None
                self._running = job
            if job is None:
                continue
            try:
                self._fn(job)
            finally:
                with self._lock:
                    self._running = None

    def stop(self, timeout=2.0):
        """Stop the thread (a running job is left to finish on its daemon thread)."""
        self._stop.set()
        self._thread.join(timeout)
