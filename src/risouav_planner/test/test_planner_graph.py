"""The planning nodes as processes: route in, tube out, setpoints follow the ambulance."""

import pathlib

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
import numpy as np
from risouav_msgs.msg import MapRoute, Setpoint, TubePath, VehicleState
from risouav_planner.ros import LATCHED_QOS
from risouav_planner.scenario import load_scenario
from std_srvs.srv import Trigger

from launch_testing_risouav import assert_exit_codes, wait_until

LAUNCH = pathlib.Path(__file__).resolve().parents[1] / 'launch' / 'planner.launch.yaml'


def test_route_to_tube_to_setpoints_and_bad_routes_are_survived(maps_dir, launch, test_node):
    scenario = str(maps_dir / 'dense_urban')
    sc = load_scenario(scenario)
    graph = launch(str(LAUNCH), scenario=scenario)
    for name in ('ambulance', 'route_listener', 'tube_planner', 'receding_horizon'):
        graph.assert_wait_for('ready', name, timeout=60)
    tube = test_node.wait_for_message(TubePath, 'tube_path', timeout=60, qos=LATCHED_QOS)
    assert len(tube.spheres) == len(sc.route.route_points)
    assert int(tube.valid_chains) >= 1 and tube.energy > 0
    # the vehicle at the start pose: Stage 2 holds the start pose until the ambulance leaves
    node = test_node.node
    vs_pub = node.create_publisher(VehicleState, 'vehicle_state', 10)
    start = tube.spheres[0].center
    state = VehicleState(link_alive=True, armed=True, mode='OFFBOARD',
                         landed_state=VehicleState.LANDED_STATE_IN_AIR)
    state.position = Point(x=start.x, y=start.y, z=start.z)
    setpoints = test_node.collect(Setpoint, 'setpoint')

    def publish_and_check():
        vs_pub.publish(state)
        return setpoints
    wait_until(publish_and_check, 30, 'no setpoint')
    assert setpoints[-1].segment == 0
    np.testing.assert_allclose([setpoints[-1].position.x, setpoints[-1].position.y],
                               [start.x, start.y])
    # ambulance starts: setpoints move on to segment 1
    client = node.create_client(Trigger, '/ambulance/start')
    assert client.wait_for_service(timeout_sec=10)
    client.call_async(Trigger.Request())
    wait_until(lambda: publish_and_check() and setpoints[-1].segment >= 1, 30,
               'setpoints did not follow the ambulance')
    sp = setpoints[-1]
    assert np.isfinite([sp.position.x, sp.position.y, sp.position.z, sp.yaw]).all()
    assert sc.limits.z_min - 1e-6 <= sp.position.z <= sc.limits.z_max + 1e-6
    # bad routes: each is rejected with a diagnostic; the tube in force stays
    diags = test_node.collect(DiagnosticArray, '/diagnostics')
    route_pub = node.create_publisher(MapRoute, '/ambulance/route', LATCHED_QOS)
    bad = [
        MapRoute(route_id='empty'),
        MapRoute(route_id='one', route_points=[Point()], segment_times=[]),
        MapRoute(route_id='nan', route_points=[Point(x=float('nan')), Point(x=50.0)],
                 segment_times=[5.0]),
        MapRoute(route_id='neg', route_points=[Point(), Point(x=50.0)], segment_times=[-1.0]),
        MapRoute(route_id='mismatch', route_points=[Point(), Point(x=50.0)],
                 segment_times=[5.0, 5.0]),
        MapRoute(route_id='outside', route_points=[Point(), Point(x=5000.0)],
                 segment_times=[500.0]),
        MapRoute(route_id='too_fast', route_points=[Point(), Point(x=280.0, y=140.0)],
                 segment_times=[5.0]),
        # passes the listener's necessary check; Stage 1 then finds no valid chain
        MapRoute(route_id='no_chain', route_points=[Point(), Point(x=70.0),
                                                    Point(x=70.0, y=70.0)],
                 segment_times=[0.5, 8.0]),
    ]
    for msg in bad:
        route_pub.publish(msg)
        wait_until(lambda: any(msg.route_id in s.message and s.level == s.ERROR
                               for d in diags for s in d.status), 20,
                   f'no error diagnostic for route {msg.route_id!r}')
    n = len(setpoints)
    wait_until(lambda: publish_and_check() and len(setpoints) > n + 5, 20, 'graph stopped')
    assert all(p.returncode is None for p in graph.processes.values())
    assert_exit_codes(graph.shutdown())
