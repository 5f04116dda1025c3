"""rclpy node plumbing shared by every RISoUAV node: run loop, QoS, background node, parameters."""

import sys
import threading
import time

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
import rclpy.parameter
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from risouav_planner.errors import RisouavError
from risouav_planner.ros.clock import ClockReceiver
from risouav_planner.scenario import load_scenario

# Latched topics (route, tube path, markers): late joiners get the last message.
LATCHED_QOS = QoSProfile(
    depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)


# rclpy's signal handler wakes the executors before it shuts the context down: an executor
# woken by it can raise (a pybind11 cast error, seen at a mission's end) while ok() still holds
SHUTDOWN_RACE_S = 1.0


def _shut_down_within(seconds):
    """Say whether the default context is, or within `seconds` becomes, shut down."""
    deadline = time.monotonic() + seconds
    while rclpy.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def run_node(node_factory, args=None, threads=1):
    """
    Init rclpy, spin the node, and shut down quietly on SIGINT/SIGTERM (Jazzy main()).

    One thread by default: no node's callback blocks (planning runs on worker threads), and
    rclpy's MultiThreadedExecutor costs a core's worth of CPU at 100 Hz of /clock.
    """
    rclpy.init(args=args)
    node = clock = None
    code = 0
    try:
        node = node_factory()
        clock = ClockReceiver(node)
        executor = (SingleThreadedExecutor() if threads == 1
                    else MultiThreadedExecutor(num_threads=threads))
        executor.add_node(node)
        node.get_logger().info('ready')
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a node that cannot start says why, once, and exits non-zero
        if not _shut_down_within(SHUTDOWN_RACE_S):  # else a SIGINT/SIGTERM stopped us: clean
            print(f'fatal: {exc}', file=sys.stderr, flush=True)
            code = 1
    finally:
        if clock is not None:
            clock.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def scenario_parameters(node, seed_description):
    """
    Declare the read-only `scenario` and `seed` parameters every planning node takes.

    Returns (Scenario, seed). A missing or bad scenario raises RisouavError, which run_node
    reports as the node's fatal start-up error.
    """
    node.declare_parameter('scenario', '', ParameterDescriptor(
        description='scenario directory (maps/<name>)', read_only=True))
    node.declare_parameter('seed', 0, ParameterDescriptor(description=seed_description,
                                                          read_only=True))
    path = node.get_parameter('scenario').value
    if not path:
        raise RisouavError('parameter `scenario` is required (a scenario directory)',
                           node.get_name())
    return load_scenario(path), int(node.get_parameter('seed').value)


class BackgroundNode:
    """An rclpy node in a given context, spun by its own executor in a daemon thread."""

    def __init__(self, context, name, use_sim_time=False):
        overrides = [rclpy.parameter.Parameter('use_sim_time', value=True)] \
            if use_sim_time else []
        self.node = rclpy.create_node(name, context=context, parameter_overrides=overrides)
        self._clock = ClockReceiver(self.node)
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

    def on_executor(self, call):
        """
        Run call() on the node's executor thread; return a Future of what it returns.

        For rclpy's ActionClient requests (send_goal_async, cancel_goal_async,
        get_result_async): it stores a request's future only after the request is out, with no
        lock, so from another thread a fast answer taken by the executor in between is dropped
        ("Ignoring unexpected goal response", seen in a full run). On the executor's own thread
        nothing comes in between.
        """
        return self._executor.create_task(call)

    def destroy(self):
        """Stop spinning and destroy the node."""
        self._stop.set()
        self._thread.join(timeout=2)
        self._clock.close()
        self.node.destroy_node()
