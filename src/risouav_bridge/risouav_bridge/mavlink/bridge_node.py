"""
mavlink_bridge: the link between the ROS graph and a PX4-style autopilot over MAVLink.

A thin node around pure cores: `link` (the MAVLink 2 endpoint that counts and drops
garbage), `px4` (mode words, masks, ENU <-> NED), `telemetry` (what the received messages say
of the vehicle), `offboard` (the offboard sequence and setpoint guard), `safety` (the
setpoint safety filter) and `stream_rates` (the ATTITUDE and GLOBAL_POSITION_INT rates it asks
the autopilot for on every link and boot). ENU in ROS, NED only in the MAVLink messages built
here.

Fault policy: every fault ends in a safe state the bridge reports honestly on mission_status
and /diagnostics, and the mission resumes when it can. "Resumes" means: with
`resume_after_failsafe` (default true) and the mission still running (the failsafe
interrupted STREAMING .. FOLLOWING), once the link is up and a finite position received after
the interruption is fresh, straight back to FOLLOWING if the vehicle is still in OFFBOARD and
armed, else the offboard sequence runs again from where the vehicle is (stream, OFFBOARD,
arm, no take-off in the air). The rule that tells a link failsafe from a pilot: a vehicle
that leaves OFFBOARD within 5 s (`fault_window`) of a telemetry silence (no message for 0.5 s)
or of a gap in the bridge's own setpoint stream (0.5 s: it stalled, or had no fresh position)
did its offboard-loss failsafe; one that leaves OFFBOARD with a healthy link and stream was
switched by a pilot or GCS, and is never fought.

=============================  ==========================================  ===================
fault                          what the vehicle does                       the mission
=============================  ==========================================  ===================
link glitch < COM_OF_LOSS_T    stays in OFFBOARD, flies on to the last     goes on
                               setpoint
link glitch > COM_OF_LOSS_T,   AUTO.LOITER (PX4 offboard-loss failsafe):   FAILSAFE, resumes
< link_timeout (3 s)           holds where it was                          when link is back
link lost (> link_timeout)     AUTO.LOITER; bridge reports link lost       FAILSAFE, resumes
                                                                           when link is back
vehicle reboot                 new boot, on the ground or in the air;      sequence re-run
                               nothing of the old boot is streamed         from the new boot
estimator NaN / frozen         estimates rejected (counted, warned); no    FAILSAFE, resumes
(> 0.5 s)                      fresh position: the bridge streams nothing  on fresh estimates
                               -> AUTO.LOITER after COM_OF_LOSS_T
planner silent (> 1 s)         held in OFFBOARD at the last safe position  HOLDING, follows
                                                                           new setpoints
planner dead                   held, then lands after hold_land_timeout    LANDING -> LANDED
                               (30 s; 0 = hold until told)                 (no resume)
bad setpoint (non-finite)      dropped, counted; the last good one stays   goes on
setpoint outside the fence /   nearest safe point sent, feed-forward       goes on
band, or within a building's   dropped, counted (setpoints_filtered); no
clearance                      safe point near: dropped (setpoints_unsafe)
pilot/GCS mode change          the pilot's mode                            FAILSAFE 'pilot/GCS
(healthy link)                                                             took over', final
planner worker exception       tube_planner / receding_horizon report      goes on with the
                               ERROR, keep the last good tube / plan       last good tube
non-finite target at the wire  refused, counted (targets_refused)          goes on
=============================  ==========================================  ===================

With `resume_after_failsafe` false every FAILSAFE is final (restart with ~/start_mission).

Where the scenario has an `origin`, the node also publishes sensor_msgs/NavSatFix on
`uav/fix` (each GLOBAL_POSITION_INT, stamped on receipt, frame `uav`) and `ambulance/fix`
(each ambulance/state through the origin, its stamp, frame `ambulance`); see mavlink.navsat.

Every period and timeout above is on the node's time (ros.clock.NodeTime): sim time on /clock
with `use_sim_time`, else the steady clock; nothing is taken from the vehicle before /clock ticks.
"""

import math
import threading
import time

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.qos import qos_profile_sensor_data
from risouav_msgs.msg import (AmbulanceState, GroundCommand, MavlinkPacket, MissionStatus,
                              Setpoint, VehicleState)
from risouav_planner.auth import CommandVerifier, load_key, Verifier
from risouav_planner.errors import RisouavError
from risouav_planner.geo import EnuFrame
from risouav_planner.ros import LATCHED_QOS, ManagedNode, PublisherGuard, run_managed
from risouav_planner.ros.clock import NodeTime
from risouav_planner.scenario import load_scenario
from sensor_msgs.msg import NavSatFix
from std_srvs.srv import Trigger

from risouav_bridge.mavlink import navsat, offboard, px4, stream_rates, telemetry
from risouav_bridge.mavlink.link import MavlinkLink
from risouav_bridge.mavlink.lockstep import PlannerLockstep
from risouav_bridge.mavlink.safety import finite_target, SafetyFilter
from risouav_bridge.mavlink.telemetry import TelemetryObserver

PARAMETERS = [
    # name, default, description, read_only, float range
    ('connection', 'udpin:0.0.0.0:14540', 'pymavlink connection URL (udpin/udpout/serial)',
     True, None),
    ('target_system', 1, 'MAVLink system id of the autopilot', True, None),
    ('target_component', 1, 'MAVLink component id of the autopilot', True, None),
    ('source_system', 1, 'MAVLink system id of this bridge', True, None),
    ('source_component', 191, 'MAVLink component id of this bridge (onboard computer)', True,
     None),
    ('setpoint_rate', 20.0, 'Hz at which setpoints are streamed to the autopilot', True,
     (1.0, 50.0)),
    ('attitude_rate', 30.0, 'Hz of ATTITUDE asked of the autopilot on every link and boot '
     '(SET_MESSAGE_INTERVAL; its yaw goes with each LOCAL_POSITION_NED); 0 = the '
     "autopilot's own rate", True, (0.0, 500.0)),
    ('global_position_rate', 10.0, 'Hz of GLOBAL_POSITION_INT (uav/fix) asked of the autopilot '
     "on every link and boot; 0 = the autopilot's own rate", True, (0.0, 500.0)),
    ('link_timeout', 3.0, 's without HEARTBEAT before the link counts as lost (and no other '
     'message for 1 s: a lossy link that drops a few HEARTBEATs is not lost)', False,
     (0.5, 60.0)),
    ('setpoint_timeout', 1.0, 's without a planner setpoint before holding position', False,
     (0.1, 60.0)),
    ('takeoff_altitude', 10.0, 'ENU z (m) to take off to when no setpoint has arrived yet',
     False, (0.5, 500.0)),
    ('takeoff_tolerance', 0.5, 'm from the takeoff altitude that counts as reached', False,
     (0.05, 5.0)),
    ('geofence_min_xy', [-1000.0, -1000.0], 'geofence box lower corner [x, y], ENU m', True,
     None),
    ('geofence_max_xy', [1000.0, 1000.0], 'geofence box upper corner [x, y], ENU m', True,
     None),
    ('altitude_min', 2.0, 'altitude band lower limit (ENU z, m)', True, None),
    ('altitude_max', 120.0, 'altitude band upper limit (ENU z, m)', True, None),
    ('auto_start', False, 'run the start sequence as soon as the vehicle is seen', True, None),
    ('command_timeout', 0.5, 's to wait for a COMMAND_ACK before resending', True, (0.05, 10.0)),
    ('command_attempts', 5, 'attempts per command (exponential backoff)', True, None),
    ('signing_key_file', '', 'MAVLink 2 signing key file (32 bytes or 64 hex chars); '
     'empty = signing off', True, None),
    ('publish_raw', True, 'publish every MAVLink packet on mavlink/raw', True, None),
    ('scenario', '', 'scenario directory: when set, the geofence box is the map bounds, the '
     'altitude band tops out at Z_max, and no target within the clearance of a building is '
     'sent (the nearest clear point is)', True, None),
    ('resume_after_failsafe', True, 'after a failsafe caused by the link or the setpoint '
     'stream (lost link, glitch, reboot, estimator loss), re-engage OFFBOARD and resume the '
     'mission when the link and fresh positions are back; never after a pilot/GCS mode change',
     False, None),
    ('hold_land_timeout', 30.0, 's of planner silence while following before the held vehicle '
     'lands (0 = hold until told)', False, (0.0, 3600.0)),
    ('expected_setpoint_publisher', 'receding_horizon', 'the only node whose setpoints are '
     "taken (relative names are in this node's namespace); empty = anyone's (unprotected)",
     True, None),
    ('command_key_file', '', 'HMAC key file (mode 0600) ground stations sign /ground/command '
     'with; empty = no ground command is taken', True, None),
    ('geoid_separation', 0.0, 'geoid height N (m) at the site: uav/fix altitude (WGS84 '
     "ellipsoidal) = GLOBAL_POSITION_INT's AMSL alt + N; risouav_sim reports N = 0", True,
     None),
]
# Parameters that weaken safety: refused while the vehicle flies a mission (issue 14).
LOCKED_IN_FLIGHT = ('link_timeout', 'setpoint_timeout', 'hold_land_timeout',
                    'resume_after_failsafe')
# The offboard step a MissionStatus reports, as the message's state constant.
STATE_OF_STEP = {
    offboard.IDLE: MissionStatus.IDLE, offboard.WAIT_VEHICLE: MissionStatus.READY,
    offboard.STREAMING: MissionStatus.READY, offboard.SET_OFFBOARD: MissionStatus.READY,
    offboard.ARMING: MissionStatus.READY, offboard.TAKEOFF: MissionStatus.TAKEOFF,
    offboard.FOLLOWING: MissionStatus.FOLLOWING, offboard.HOLDING: MissionStatus.HOLDING,
    offboard.LANDING: MissionStatus.LANDING, offboard.LANDED: MissionStatus.LANDED,
    offboard.FAILSAFE: MissionStatus.FAILSAFE, offboard.ERROR: MissionStatus.ERROR}


class MavlinkBridge(ManagedNode):
    """
    Bridges ROS setpoints and services to PX4 offboard control over MAVLink (a managed node).

    configure: parameters, the scenario, the offboard and telemetry cores, the publishers, the
    MAVLink link and its receiver (the vehicle's state is known, TIMESYNC answered; nothing
    of it is published while inactive). activate: the setpoint stream and HEARTBEAT, the
    services, the subscriptions and the diagnostics timer. deactivate stops them; cleanup
    closes the link. Deactivate, cleanup and shutdown are refused while the vehicle flies a
    mission, is armed or is in the air (refuse_deactivate): this is the node that lands it.
    With `autostart` (default) the node configures and activates itself at start, as before
    lifecycle nodes.
    """

    def __init__(self):
        super().__init__('mavlink_bridge')
        self._t0 = time.monotonic()  # the companion's boot clock (time_boot_ms): wall, not sim
        self._time = NodeTime(self)  # the mission's time: /clock with use_sim_time
        self._diag = self._health    # one /diagnostics status per node, in every state
        self._seq = self._link = self._rx = self._tx = self._vehicle = None
        self._running = False        # the receiver runs (configured)
        self._streaming = False      # the setpoint/HEARTBEAT stream runs (active)
        self._on_set = None

    # ---- lifecycle -------------------------------------------------------------------------

    def configure(self):
        """Parameters, scenario, cores, publishers; open the link and start receiving."""
        for name, default, text, read_only, rng in PARAMETERS:
            desc = ParameterDescriptor(description=text, read_only=read_only)
            if rng is not None:
                desc.floating_point_range = [FloatingPointRange(from_value=rng[0],
                                                                to_value=rng[1])]
            self.declare_parameter(name, default, desc)
        p = {name: self.get_parameter(name).value for name, *_ in PARAMETERS}
        self._p = p
        box_min = list(p['geofence_min_xy']) + [p['altitude_min']]
        box_max = list(p['geofence_max_xy']) + [p['altitude_max']]
        world, clearance, origin = None, 0.0, None
        if p['scenario']:
            sc = load_scenario(p['scenario'])
            origin = sc.origin
            lo, hi = sc.world.bounds
            box_min = [float(lo[0]), float(lo[1]), p['altitude_min']]
            box_max = [float(hi[0]), float(hi[1]), float(sc.limits.z_max)]
            world, clearance = sc.world, sc.limits.clearance
        if len(box_min) != 3 or len(box_max) != 3:
            raise ValueError('geofence_min_xy and geofence_max_xy take two values [x, y]')
        self._cfg = offboard.Config(
            takeoff_altitude=p['takeoff_altitude'], takeoff_tolerance=p['takeoff_tolerance'],
            ack_timeout=p['command_timeout'], max_attempts=p['command_attempts'],
            setpoint_timeout=p['setpoint_timeout'], box_min=box_min, box_max=box_max,
            resume_after_failsafe=p['resume_after_failsafe'],
            hold_land_timeout=p['hold_land_timeout'])
        self._seq = offboard.OffboardSequence(
            self._cfg, SafetyFilter(box_min, box_max, world, clearance))
        self._telemetry = TelemetryObserver(p['target_system'], p['target_component'])
        # with sim time the sim's lockstep waits for the planner too (mavlink.lockstep)
        self._lockstep = PlannerLockstep() if self._time.simulated else None
        self._rates = stream_rates.StreamRates(
            {stream_rates.ATTITUDE: p['attitude_rate'],
             stream_rates.GLOBAL_POSITION_INT: p['global_position_rate']},
            p['command_timeout'], p['command_attempts'])
        self._rates_link = None  # link_up_time the rates were asked on
        self._vehicle = self._telemetry.vehicle
        self._lock = threading.RLock()
        self._counters = {'link_losses': 0, 'handler_errors': 0, 'raw_not_published': 0,
                          'targets_refused': 0}
        if self._time.simulated:
            self._counters['before_clock'] = 0  # vehicle messages, setpoints, requests ignored
        self._started = False
        self._last_status = None
        self._transitions_published = 0
        self._commands = CommandVerifier(Verifier([load_key(p['command_key_file'])])) \
            if p['command_key_file'] else None

        # lifecycle publishers: what the receiver sees while inactive is not published
        pub = self.create_lifecycle_publisher
        self._raw_pub = pub(MavlinkPacket, 'mavlink/raw', 100) if p['publish_raw'] else None
        self._state_pub = pub(VehicleState, 'vehicle_state', 10)
        self._pose_pub = pub(PoseStamped, 'vehicle_pose', qos_profile_sensor_data)
        self._status_pub = pub(MissionStatus, 'mission_status', LATCHED_QOS)
        self._fix_pub = self._frame = None
        if origin is not None:
            self._frame = EnuFrame(origin)
            self._fix_pub = pub(NavSatFix, navsat.UAV_TOPIC, 10)
            self._amb_fix_pub = pub(NavSatFix, navsat.AMBULANCE_TOPIC, 10)
            self._counters['fixes_invalid'] = 0
            self.get_logger().info(
                f'scenario origin {origin.lat:.7f}, {origin.lon:.7f}, {origin.alt:g} m: '
                f'NavSatFix on {self._fix_pub.topic_name} and {self._amb_fix_pub.topic_name}')
        else:
            self.get_logger().info('no scenario origin: no NavSatFix published (uav/fix, '
                                   'ambulance/fix need `origin` in the scenario)')
        self._on_set = self._on_set_parameters   # removed again at cleanup
        self.add_on_set_parameters_callback(self._on_set)

        self._link = MavlinkLink(
            p['connection'], p['source_system'], p['source_component'],
            signing_key_file=p['signing_key_file'] or None,
            peer_filter=lambda m: m.get_srcSystem() == p['target_system'],
            on_packet=self._on_packet if self._raw_pub is not None else None)
        self._running = True
        self._rx = threading.Thread(target=self._receive_loop, daemon=True)
        self._rx.start()
        self.get_logger().info(
            f"MAVLink on {p['connection']} (port {self._link.local_port}), setpoints at "
            f"{p['setpoint_rate']:.0f} Hz, signing {'on' if self._link.signing else 'off'}")

    def activate(self):
        """Services, subscriptions, the diagnostics timer; start the setpoint stream."""
        p = self._p
        self._setpoint_guard = PublisherGuard(self, Setpoint, 'setpoint', self._on_setpoint, 10,
                                              p['expected_setpoint_publisher'])
        if self._commands is not None:
            self.create_subscription(GroundCommand, '/ground/command', self._on_ground_command,
                                     10)
        if self._frame is not None:
            self.create_subscription(AmbulanceState, 'ambulance/state', self._on_ambulance, 10)
        self.create_service(Trigger, '~/start_mission', self._srv(self._seq.start))
        self.create_service(Trigger, '~/hold', self._srv(self._seq.hold))
        self.create_service(Trigger, '~/land', self._srv(self._seq.land))
        self.create_timer(1.0, self._on_diagnostics)
        self._streaming = True
        self._tx = threading.Thread(target=self._stream_loop, daemon=True)
        self._tx.start()

    def deactivate(self):
        """Stop the setpoint stream and HEARTBEAT (never while flying: refuse_deactivate)."""
        self._stop_stream()
        self.get_logger().info('setpoint stream and HEARTBEAT stopped (inactive)')

    def cleanup(self):
        """Stop both threads and close the link."""
        self._stop_stream()
        self._running = False
        if self._rx is not None:
            self._rx.join(timeout=2.0)
            self._rx = None
        if self._on_set is not None:
            self.remove_on_set_parameters_callback(self._on_set)
            self._on_set = None
        if self._link is not None:
            self._link.close()
            self._link = None

    def refuse_deactivate(self):
        """Refuse to stop while the vehicle flies or is armed: this node lands it."""
        step = self._seq.step if self._seq is not None else None
        v = self._vehicle
        # a FAILSAFE in the air (loitering, waiting to resume) counts: telemetry says so
        airborne = v is not None and (v.armed or v.landed_state in (
            px4.MAV_LANDED_STATE_IN_AIR, px4.MAV_LANDED_STATE_TAKEOFF,
            px4.MAV_LANDED_STATE_LANDING))
        if step in offboard.RUNNING + offboard.FLYING + (offboard.LANDING,) or airborne:
            return (f'the vehicle is flying ({step}): the bridge is the node that lands it; '
                    'land it (~/land) and stop the bridge once LANDED')
        return None

    def _stop_stream(self):
        self._streaming = False
        if self._tx is not None:
            self._tx.join(timeout=2.0)
            self._tx = None

    # ---- parameters and services -----------------------------------------------------------

    def _on_set_parameters(self, params):
        flying = self._seq.step in offboard.RUNNING + offboard.FLYING + (offboard.LANDING,)
        for prm in params:
            if flying and prm.name in LOCKED_IN_FLIGHT and prm.value != self._p.get(prm.name):
                return SetParametersResult(
                    successful=False, reason=f'{prm.name} cannot change while flying '
                    f'({self._seq.step}): it is a safety limit of the mission in progress')
            if prm.name in ('link_timeout', 'setpoint_timeout', 'takeoff_altitude',
                            'takeoff_tolerance'):
                if not (isinstance(prm.value, float) and math.isfinite(prm.value)
                        and prm.value > 0):
                    return SetParametersResult(successful=False, reason=f'{prm.name} must be > 0')
            if prm.name == 'hold_land_timeout' and not (
                    isinstance(prm.value, float) and math.isfinite(prm.value) and prm.value >= 0):
                return SetParametersResult(successful=False,
                                           reason='hold_land_timeout must be >= 0 (0: never)')
            if prm.name == 'resume_after_failsafe' and not isinstance(prm.value, bool):
                return SetParametersResult(successful=False,
                                           reason='resume_after_failsafe must be a bool')
        with self._lock:
            for prm in params:
                if prm.name in ('setpoint_timeout', 'takeoff_altitude', 'takeoff_tolerance',
                                'hold_land_timeout'):
                    setattr(self._cfg, prm.name, float(prm.value))
                elif prm.name == 'resume_after_failsafe':
                    self._cfg.resume_after_failsafe = prm.value
                self._p[prm.name] = prm.value
        return SetParametersResult(successful=True)

    def _request(self, method, source=''):
        """Run a sequence request (start, hold, land) now; log it, publish the status."""
        if not self._time.started():
            self._counters['before_clock'] += 1
            ok, message = False, 'no /clock yet (use_sim_time): try again when the sim runs'
            self.get_logger().warn(f'{source}{method.__name__}: {message}')
            return ok, message
        with self._lock:
            ok, message = method(self._time.now(), self._vehicle)
        self.get_logger().info(f'{source}{method.__name__}: {message}')
        self._publish_status(force=True)
        return ok, message

    def _srv(self, method):
        def handler(request, response):
            response.success, response.message = self._request(method)
            return response
        return handler

    # ---- MAVLink out -----------------------------------------------------------------------

    def _on_packet(self, direction, msgid, data):
        msg = MavlinkPacket(direction=MavlinkPacket.TX if direction == 'tx' else MavlinkPacket.RX,
                            msgid=int(msgid), data=bytes(data))
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._raw_pub.publish(msg)
        except Exception:  # context gone at shutdown: the packet is not recorded, no more
            self._counters['raw_not_published'] += 1

    def _send_target(self, now, target):
        """Encode and send one setpoint; refuse (count, log) anything non-finite."""
        pos = px4.enu_to_ned(target.position)
        has_vel = target.velocity is not None
        vel = px4.enu_to_ned(target.velocity) if has_vel else (0.0, 0.0, 0.0)
        has_yaw = target.yaw is not None
        yaw = px4.yaw_enu_to_ned(target.yaw) if has_yaw else 0.0
        if not finite_target(pos, vel, yaw):  # the last line: nothing non-finite on the wire
            self._counters['targets_refused'] += 1
            self.get_logger().error(f'refused to send a non-finite target {list(pos)}',
                                    throttle_duration_sec=5.0)
            return
        mask = px4.position_target_mask(has_vel, has_yaw)
        boot = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
        self._link.send(self._link.mav.set_position_target_local_ned_encode(
            boot, self._p['target_system'], self._p['target_component'],
            px4.MAV_FRAME_LOCAL_NED, mask, float(pos[0]), float(pos[1]), float(pos[2]),
            float(vel[0]), float(vel[1]), float(vel[2]), 0.0, 0.0, 0.0, yaw, 0.0))
        self._seq.on_streamed(now)

    def _send_command(self, command, params):
        self._link.send(self._link.mav.command_long_encode(
            self._p['target_system'], self._p['target_component'], command, 0, *params))
        self.get_logger().info(f'sent command {command} params {params[:3]}')

    def _is_streaming(self):
        return self._streaming

    def _stream_loop(self):
        """Setpoint timer: absolute deadlines at setpoint_rate on the node's time; HEARTBEAT."""
        period = 1.0 / self._p['setpoint_rate']
        if not self._time.wait_started(self._is_streaming):
            return  # stopped before /clock ticked
        next_tick = self._time.now()
        next_heartbeat = next_tick
        while self._streaming:
            now = self._time.now()
            if now >= next_heartbeat:
                self._link.send(self._link.mav.heartbeat_encode(
                    px4.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, px4.MAV_STATE_ACTIVE))
                next_heartbeat += 1.0
            try:
                with self._lock:
                    self._tick(now)
            except Exception as exc:
                if self._shutting_down() or not self._streaming:
                    return
                self._counters['handler_errors'] += 1
                self.get_logger().error(f'stream tick failed: {exc}', throttle_duration_sec=5.0)
            next_tick += period
            delay = next_tick - self._time.now()
            if delay < -period:  # fell far behind: do not burst to catch up
                next_tick = self._time.now()
            elif delay > 0:
                self._time.sleep_until(next_tick, self._is_streaming)

    def _tick(self, now):
        v = self._vehicle
        alive = self._telemetry.link_alive(now, self._p['link_timeout'])
        lost = v.connected and not alive
        if lost:
            v.connected = False
            self._counters['link_losses'] += 1
            self.get_logger().warn(f'link to the vehicle lost (no HEARTBEAT for '
                                   f'{now - v.heartbeat_time:.1f} s)')
        if alive and v.link_up_time != self._rates_link:  # a new link: ask for the rates
            self._rates_link = v.link_up_time
            self._rates.restart()
        for command, params in self._rates.update(now):
            self._send_command(command, params)
        if self._p['auto_start'] and not self._started and alive and v.position is not None:
            self._started = True
            self._seq.start(now, v)
        for command, params in self._seq.update(now, v):
            self._send_command(command, params)
        target = self._seq.stream_target(now, v)  # None without a fresh position
        if target is not None:
            self._send_target(now, target)
        self._publish_status()
        if lost:
            self._on_diagnostics()  # link_alive false and the diagnostic now, not in 1 s

    # ---- ROS in ----------------------------------------------------------------------------

    def _on_setpoint(self, msg):
        if not self._time.started():  # no time to stamp it with: it would be stale at once
            self._counters['before_clock'] += 1
            return
        now = self._time.now()
        vel = [msg.velocity.x, msg.velocity.y, msg.velocity.z]
        with self._lock:
            pos = [msg.position.x, msg.position.y, msg.position.z]
            ok = self._seq.on_setpoint(now, pos, vel, msg.yaw)
            if not ok:
                self.get_logger().warn(f'dropped setpoint {pos}: non-finite, or no safe point '
                                       'near it', throttle_duration_sec=5.0)
                return
            if self._seq.step == offboard.FOLLOWING:
                self._seq.update(now, self._vehicle)
                target = self._seq.stream_target(now, self._vehicle)
                if target is not None and target is self._seq.setpoint:
                    self._send_target(now, target)  # on the wire now, not at the next tick
            held = self._lockstep.on_setpoint(now) if self._lockstep is not None else None
            if held is not None:  # after the setpoint: the sim goes on with it
                self._answer_timesync(held)

    def _answer_timesync(self, ts1):
        self._link.send(self._link.mav.timesync_encode(time.monotonic_ns(), ts1))

    # ---- MAVLink in ------------------------------------------------------------------------

    def _receive_loop(self):
        while self._running:
            try:
                msgs = self._link.recv(0.1)
            except Exception as exc:
                if self._shutting_down():
                    return
                self.get_logger().warn(f'MAVLink receive failed ({exc}); retrying',
                                       throttle_duration_sec=5.0)
                time.sleep(0.5)
                continue
            for msg in msgs:
                try:
                    self._handle(msg)
                except Exception as exc:  # a bad field must not kill the receiver
                    if self._shutting_down():
                        return
                    self._counters['handler_errors'] += 1
                    self.get_logger().warn(f'dropped {msg.get_type()}: {exc}',
                                           throttle_duration_sec=5.0)

    def _shutting_down(self):
        return not self._running or not self.context.ok()

    def _handle(self, msg):
        if not self._time.started():  # its times (0) would read as ages of decades at the tick
            self._counters['before_clock'] += 1
            return
        now = self._time.now()
        with self._lock:
            events = self._telemetry.observe(msg, now)
            for kind, value in events:
                if kind == telemetry.INFO:
                    self.get_logger().info(value)
                elif kind == telemetry.WARN:
                    self.get_logger().warn(value)
                elif kind == telemetry.REBOOT:
                    self._seq.on_reboot(now, self._vehicle)
                    self._rates.restart()  # a new boot streams its defaults
                elif kind == telemetry.ACK:
                    self._seq.on_ack(*value, now)
                    self._rates.on_ack(*value, now)
                elif kind == telemetry.TIMESYNC:
                    if self._lockstep is not None:
                        value = self._lockstep.on_request(
                            value, now, self._seq.step == offboard.FOLLOWING)
                    if value is not None:
                        self._answer_timesync(value)
        if (telemetry.POSITION, None) in events:
            self._publish_state()  # outside the lock: a setpoint arriving meanwhile goes out
        elif self._fix_pub is not None and msg.get_type() == 'GLOBAL_POSITION_INT' and \
                msg.get_srcSystem() == self._p['target_system']:
            self._publish_fix(self._fix_pub, navsat.UAV_FRAME, self.get_clock().now().to_msg(),
                              navsat.fix_from_global_position_int(
                                  msg.lat, msg.lon, msg.alt, self._p['geoid_separation']))

    # ---- ROS out ---------------------------------------------------------------------------

    def _publish_state(self):
        v, tm = self._vehicle, self._telemetry
        stamp = self.get_clock().now().to_msg()
        s = VehicleState(link_alive=v.connected, armed=v.armed, mode=px4.mode_name(v.custom_mode),
                         custom_mode=int(v.custom_mode), landed_state=int(v.landed_state),
                         yaw=float(v.yaw), battery_voltage=float(tm.battery[0]),
                         battery_remaining=float(tm.battery[1]),
                         energy_consumed=float(tm.energy),
                         time_boot=float(tm.time_boot or 0.0))
        s.header.stamp = stamp
        s.header.frame_id = 'map'
        if v.position is not None:
            s.position.x, s.position.y, s.position.z = (float(c) for c in v.position)
            s.velocity.x, s.velocity.y, s.velocity.z = (float(c) for c in tm.velocity)
        self._state_pub.publish(s)
        if v.position is not None:
            pose = PoseStamped()
            pose.header = s.header
            pose.pose.position = s.position
            pose.pose.orientation.z = math.sin(v.yaw / 2.0)
            pose.pose.orientation.w = math.cos(v.yaw / 2.0)
            self._pose_pub.publish(pose)

    def _publish_fix(self, pub, frame_id, stamp, fix):
        if fix is None:
            self._counters['fixes_invalid'] += 1
            return
        msg = NavSatFix(latitude=fix.latitude, longitude=fix.longitude, altitude=fix.altitude,
                        position_covariance=list(fix.position_covariance),
                        position_covariance_type=fix.position_covariance_type)
        msg.status.status, msg.status.service = fix.status, fix.service
        msg.header.stamp = stamp
        msg.header.frame_id = frame_id
        pub.publish(msg)

    def _on_ambulance(self, msg):
        p = msg.position
        self._publish_fix(self._amb_fix_pub, navsat.AMBULANCE_FRAME, msg.header.stamp,
                          navsat.fix_from_enu(self._frame, (p.x, p.y, p.z)))

    def _on_ground_command(self, msg):
        """Run a ground station's command only when its signature verifies (issue 14)."""
        try:
            command = self._commands.check(msg, time.time_ns())
        except RisouavError as exc:
            self.get_logger().error(f'ground command refused: {exc}')
            self._diag.report('error', f'ground command refused: {exc}',
                              **self._commands.verifier.counters)
            return
        self._request({GroundCommand.START: self._seq.start, GroundCommand.HOLD: self._seq.hold,
                       GroundCommand.LAND: self._seq.land}[command], 'ground command ')

    def _publish_status(self, force=False):
        # every step taken since the last status (a FAILSAFE resumed within one tick too)
        new = self._seq.transitions[self._transitions_published:]
        self._transitions_published = len(self._seq.transitions)
        for _, step, message in new[:-1]:
            msg = MissionStatus(state=STATE_OF_STEP[step], state_name=step,
                                node=self.get_fully_qualified_name(), message=message)
            msg.header.stamp = self.get_clock().now().to_msg()
            self._status_pub.publish(msg)
            self.get_logger().info(f'mission {step}: {message}')
        shown, step, message = self._seq.status
        state = STATE_OF_STEP[shown]
        key = (state, step, message)
        if key == self._last_status and not force:
            return
        if key != self._last_status:
            self.get_logger().info(f'mission {step}: {message}')
        self._last_status = key
        msg = MissionStatus(state=state, state_name=step, node=self.get_fully_qualified_name(),
                            message=message)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(msg)

    def _on_diagnostics(self):
        with self._lock:
            v = self._vehicle
            if not v.connected:
                self._publish_state()
            values = dict(self._link.counters(), **self._seq.counters,
                          **self._telemetry.counters, **self._counters,
                          **(self._lockstep.counters if self._lockstep is not None else {}),
                          **self._rates.counters,
                          **{f'rate_{k}': s for k, s in self._rates.status().items()},
                          **{f'setpoints_{k}': n for k, n in
                             self._setpoint_guard.counters.items()})
            if self._commands is not None:
                values.update({f'commands_{k}': n for k, n in
                               self._commands.verifier.counters.items()})
            values.update(step=self._seq.step, mode=px4.mode_name(v.custom_mode),
                          armed=v.armed, peer=self._link.peer)
            self._publish_status(force=True)
        level = 'ok' if v.connected else 'warn'
        if self._seq.step in (offboard.ERROR, offboard.FAILSAFE):
            level = 'error'
        filtered = values['setpoints_filtered'] + values['targets_filtered']
        self._diag.report(level, f'link {"alive" if v.connected else "lost"}, '
                          f'{self._seq.step}: {self._seq.message}' +
                          (f' ({filtered} targets moved to safety)' if filtered else ''),
                          **values)

    def destroy_node(self):
        """Drop the /clock callback; the base stops the threads and closes the link (cleanup)."""
        self._time.close()
        super().destroy_node()


def main(args=None):
    """Entry point of the mavlink_bridge executable."""
    return run_managed(MavlinkBridge, args)
