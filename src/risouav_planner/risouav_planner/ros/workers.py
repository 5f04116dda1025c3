"""Worker threads for node jobs that take seconds (off the executor, newest job wins)."""

import threading


class LatestJobWorker:
    """
    Runs fn(job) on a daemon thread for the newest job submitted; older waiting jobs are dropped.

    For work that takes seconds (Stage 1, Stage 2's slot sampling): off the executor, so the
    node keeps handling messages, and only the newest request is worth doing. Any exception
    of fn(job) goes to on_error(job, exc) (the node reports it and keeps its last good
    result) and the thread serves the next job: an uncaught one would end the thread and no
    job would ever run again. Without on_error the exception is kept in `last_error`.
    """

    def __init__(self, fn, on_error=None):
        self._fn = fn
        self._on_error = on_error
        self.errors = 0
        self.last_error = None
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
            except Exception as exc:  # any failure of one job, not of the thread
                self._failed(job, exc)
            finally:
                with self._lock:
                    self._running = None

    def _failed(self, job, exc):
        self.errors += 1
        self.last_error = exc
        if self._on_error is not None:
            try:
                self._on_error(job, exc)
            except Exception:  # a failing report must not end the thread
                pass

    def stop(self, timeout=2.0):
        """Stop the thread (a running job is left to finish on its daemon thread)."""
        self._stop.set()
        self._thread.join(timeout)
