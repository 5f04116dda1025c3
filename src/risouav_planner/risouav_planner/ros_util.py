"""Shared rclpy plumbing for the RISoUAV nodes: run loop, QoS, diagnostics, conversions."""

import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
import rclpy
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Latched topics (route, tube path, markers): late joiners get the last message.
LATCHED_QOS = QoSProfile(
    depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)

LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


def run_node(node_factory, args=None, threads=1):
    """
    Init rclpy, spin the node, and shut down quietly on SIGINT/SIGTERM (Jazzy main()).

    One thread by default: no node's callback blocks (planning runs on worker threads), and
    rclpy's MultiThreadedExecutor costs a core's worth of CPU at 100 Hz of /clock.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = node_factory()
        executor = (SingleThreadedExecutor() if threads == 1
                    else MultiThreadedExecutor(num_threads=threads))
        executor.add_node(node)
        node.get_logger().info('ready')
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a node that cannot start says why, once, and exits non-zero
        print(f'fatal: {exc}', file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


class Diagnostics:
    """Publishes one DiagnosticStatus for a node on /diagnostics."""

    def __init__(self, node, name=None):
        self._node = node
        self._name = name or node.get_fully_qualified_name()
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)

    def report(self, level, message, **values):
        """Publish a status: level is 'ok', 'warn', 'error' or 'stale'."""
        status = DiagnosticStatus(
            level=LEVELS[level], name=self._name, message=str(message),
            hardware_id='risouav',
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)


def to_point(xyz):
    """Numpy/sequence [x, y(, z)] to geometry_msgs/Point."""
    z = float(xyz[2]) if len(xyz) > 2 else 0.0
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=z)


def from_point(p):
    """geometry_msgs/Point to a [x, y, z] list."""
    return [p.x, p.y, p.z]


def scenario_parameters(node, seed_description):
    """
    Declare the read-only `scenario` and `seed` parameters every planning node takes.

    Returns (Scenario, seed). A missing or bad scenario raises RisouavError, which run_node
    reports as the node's fatal start-up error.
    """
    from rcl_interfaces.msg import ParameterDescriptor
    from risouav_planner.scenario import load_scenario
    node.declare_parameter('scenario', '', ParameterDescriptor(
        description='scenario directory (maps/<name>)', read_only=True))
    node.declare_parameter('seed', 0, ParameterDescriptor(description=seed_description,
                                                          read_only=True))
    path = node.get_parameter('scenario').value
    if not path:
        from risouav_planner.errors import RisouavError
        raise RisouavError('parameter `scenario` is required (a scenario directory)',
                           node.get_name())
    return load_scenario(path), int(node.get_parameter('seed').value)


class BackgroundNode:
    """An rclpy node in a given context, spun by its own executor in a daemon thread."""

    def __init__(self, context, name):
        from rclpy.executors import SingleThreadedExecutor
        import threading
        self.node = rclpy.create_node(name, context=context)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self._stop.is_set():
                    return
                raise

    def destroy(self):
        """Stop spinning and destroy the node."""
        self._stop.set()
        self._thread.join(timeout=2)
        self.node.destroy_node()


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
