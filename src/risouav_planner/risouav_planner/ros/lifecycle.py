"""
Managed (lifecycle) nodes the RISoUAV way: one pattern for the planners and the beamformer.

A node subclasses ManagedNode and fills these hooks:

- `configure()`: parameters, the scenario, its lifecycle publishers (`create_lifecycle_publisher`)
  and worker threads. Any exception is the transition's FAILURE: the reason is logged, reported
  on /diagnostics (ERROR, `lifecycle: unconfigured`) and kept in `failure`; what the hook had
  created is destroyed again, and the node stays unconfigured.
- `activate()`: subscriptions and timers (created here so that a latched topic is delivered
  afresh on activation, not dropped while inactive) and anything published at start.
- `deactivate()` (optional): the lifecycle publishers stop publishing and every subscription,
  timer, service, client or plain publisher created during activation is destroyed.
- `cleanup()` (optional): release what configure made beyond ROS entities (worker threads);
  the entities configure created are destroyed by the base.
- `refuse_deactivate()` (optional): a reason the node must not stop now, or None (the
  default). While it gives one, deactivate, cleanup and shutdown asked over lifecycle_msgs
  ChangeState answer false before anything is stopped, and so does an in-process
  deactivate: the node stays where it is, the reason is logged, reported on /diagnostics
  (ERROR) and kept in `failure`. The MAVLink bridge refuses while the vehicle flies: it is the
  node that lands it. (rcl's state machine ends a failed shutdown in finalized, so shutdown is
  refused at the service, before the state machine sees it.) A process stopped by a signal is
  not asked.

/diagnostics is the node's health in every state, so it stays an ordinary publisher. The
read-only parameter `autostart` (default true) keeps the node's old behaviour: `run_managed`
configures and activates it before it spins, and a failed configure is the process's fatal
start-up error (exit 1) as before. With autostart false (`managed:=true` in the mission launch
file) the node waits unconfigured for a lifecycle manager or any lifecycle_msgs client.
"""

from lifecycle_msgs.msg import Transition
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.lifecycle import LifecycleNode, LifecyclePublisher, TransitionCallbackReturn

from risouav_planner.errors import RisouavError
from risouav_planner.ros.diagnostics import Diagnostics
from risouav_planner.ros.node import run_node

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
RCLError = rclpy_implementation.RCLError
_KINDS = (('subscriptions', 'destroy_subscription'), ('timers', 'destroy_timer'),
          ('services', 'destroy_service'), ('clients', 'destroy_client'),
          ('publishers', 'destroy_publisher'))
# Transitions that stop a configured node (refuse_deactivate is asked first), by id and label.
_STOPPING = {Transition.TRANSITION_DEACTIVATE: 'deactivate',
             Transition.TRANSITION_CLEANUP: 'cleanup',
             Transition.TRANSITION_INACTIVE_SHUTDOWN: 'shutdown',
             Transition.TRANSITION_ACTIVE_SHUTDOWN: 'shutdown'}


def _reason(exc):
    """One line saying what went wrong (a RisouavError already says where)."""
    return str(exc) if isinstance(exc, RisouavError) else f'{type(exc).__name__}: {exc}'


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions run the subclass's configure/activate hooks."""

    def __init__(self, name):
        super().__init__(name)
        super().declare_parameter('autostart', True, ParameterDescriptor(
            description='configure and activate at start (false: wait for a lifecycle '
                        'manager)', read_only=True))
        self.autostart = bool(self.get_parameter('autostart').value)
        # rclpy 7.1.6 raises out of the change_state service on a transition the state machine
        # does not allow from the current state, which ends the process: answer false instead
        service = self._service_change_state
        handler = service.callback

        def change_state(request, response):
            label = request.transition.label or _STOPPING.get(request.transition.id, '')
            if label in _STOPPING.values() and \
                    self._refused(label, self._state_machine.current_state[1]):
                response.success = False
                return response
            try:
                return handler(request, response)
            except RCLError as exc:
                self.get_logger().warn(f'transition {request.transition.id} '
                                       f'{request.transition.label!r} refused: {exc}')
                response.success = False
                return response
        service.callback = change_state
        self._health = Diagnostics(self)
        self.failure = ''              # reason of the last failed transition
        self._configured = None        # entities that existed before configure
        self._activated = None         # entities that existed before activate

    # ---- hooks -------------------------------------------------------------------------------

    def configure(self):
        """Load parameters and the scenario, create publishers (subclass)."""
        raise NotImplementedError

    def activate(self):
        """Create subscriptions and timers (subclass)."""

    def deactivate(self):
        """Stop anything beyond subscriptions, timers and publishers (subclass)."""

    def cleanup(self):
        """Release what configure made beyond ROS entities, e.g. worker threads (subclass)."""

    def refuse_deactivate(self):
        """Return why the node must not be stopped now, or None (subclass; default None)."""
        return None

    # ---- helpers -----------------------------------------------------------------------------

    def declare_parameter(self, name, value=None, descriptor=None, ignore_override=False):
        """Declare once: a second configure (after cleanup) finds the parameter declared."""
        if self.has_parameter(name):
            return self.get_parameter(name)
        return super().declare_parameter(name, value, descriptor, ignore_override)

    def _snapshot(self):
        return {kind: {id(e) for e in getattr(self, kind)} for kind, _ in _KINDS}

    def _destroy_since(self, before):
        """Destroy every entity created since the snapshot `before` (newest kinds first)."""
        for kind, destroy in _KINDS:
            for entity in [e for e in getattr(self, kind) if id(e) not in before[kind]]:
                if isinstance(entity, LifecyclePublisher):
                    self.destroy_lifecycle_publisher(entity)
                else:
                    getattr(self, destroy)(entity)

    def _failed(self, transition, exc, back_in):
        self.failure = f'{transition} failed: {_reason(exc)}'
        self.get_logger().error(self.failure)
        self._health.report('error', self.failure, lifecycle=back_in)
        return FAILURE

    def _refused(self, transition, state):
        """Ask refuse_deactivate (a configured node in `state`); log and report a refusal."""
        if self._configured is None:
            return False
        reason = self.refuse_deactivate()
        if not reason:
            return False
        self.failure = f'{transition} refused: {reason}'
        self.get_logger().error(self.failure)
        self._health.report('error', self.failure, lifecycle=state)
        return True

    def _release(self):
        if self._configured is None:
            return
        try:
            self.cleanup()
        except Exception as exc:  # releasing must not stop the rest of the release
            self.get_logger().error(f'cleanup: {_reason(exc)}')
        self._destroy_since(self._configured)
        self._configured = None

    # ---- transitions -------------------------------------------------------------------------

    def on_configure(self, state):
        """Run configure(); on an exception destroy what it made and fail with the reason."""
        self._configured = self._snapshot()
        try:
            self.configure()
        except Exception as exc:
            result = self._failed('configure', exc, 'unconfigured')
            self._release()
            return result
        self.failure = ''
        self._health.report('ok', 'configured (inactive)', lifecycle='inactive')
        return SUCCESS

    def on_activate(self, state):
        """Enable the lifecycle publishers, then run activate()."""
        result = super().on_activate(state)
        if result != SUCCESS:
            return result
        self._activated = self._snapshot()
        try:
            self.activate()
        except Exception as exc:
            self._destroy_since(self._activated)
            self._activated = None
            super().on_deactivate(state)
            return self._failed('activate', exc, 'inactive')
        self._health.report('ok', 'active', lifecycle='active')
        return SUCCESS

    def _stop(self, state):
        if self._activated is None:
            return
        try:
            self.deactivate()
        except Exception as exc:
            self.get_logger().error(f'deactivate: {_reason(exc)}')
        self._destroy_since(self._activated)
        self._activated = None
        super().on_deactivate(state)

    def on_deactivate(self, state):
        """
        Stop publishing; destroy the subscriptions and timers of the activation.

        FAILURE, with nothing stopped, while refuse_deactivate gives a reason: rclpy keeps
        the node active.
        """
        if self._refused('deactivate', 'active'):
            return FAILURE
        self._stop(state)
        self._health.report('ok', 'deactivated (inactive)', lifecycle='inactive')
        return SUCCESS

    def on_cleanup(self, state):
        """Release everything configure made."""
        self._release()
        self._health.report('ok', 'cleaned up (unconfigured)', lifecycle='unconfigured')
        return SUCCESS

    def on_shutdown(self, state):
        """Deactivate and release from whichever state the node is in."""
        self._stop(state)
        self._release()
        return SUCCESS

    def on_error(self, state):
        """Release everything; the node goes back to unconfigured."""
        self._stop(state)
        self._release()
        return SUCCESS

    def start(self):
        """Configure and activate now; raise RisouavError with the reason if either fails."""
        for trigger in (self.trigger_configure, self.trigger_activate):
            if trigger() != SUCCESS:
                raise RisouavError(self.failure.split(' failed: ', 1)[-1] or
                                   f'{self.get_name()}: lifecycle transition failed')

    def destroy_node(self):
        """Stop worker threads (cleanup), then destroy the node."""
        self._activated = None
        try:
            if self._configured is not None:
                self.cleanup()
        finally:
            self._configured = None
            super().destroy_node()


def run_managed(node_class, args=None):
    """Run a ManagedNode with run_node; with `autostart` it is configured and active first."""
    def factory():
        node = node_class()
        if node.autostart:
            try:
                node.start()
            except Exception:
                node.destroy_node()
                raise
        return node
    return run_node(factory, args)
