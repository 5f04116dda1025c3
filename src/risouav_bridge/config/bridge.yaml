# Parameters of mavlink_bridge (risouav_bridge/mavlink/bridge_node.py). ENU metres, seconds.
mavlink_bridge:
  ros__parameters:
    connection: "udpin:0.0.0.0:14540"   # where PX4 SITL's offboard link sends
    target_system: 1
    target_component: 1
    source_system: 1
    source_component: 191               # MAV_COMP_ID_ONBOARD_COMPUTER
    setpoint_rate: 20.0                 # Hz, 1..50
    link_timeout: 3.0
    setpoint_timeout: 1.0
    takeoff_altitude: 10.0
    takeoff_tolerance: 0.5
    geofence_min_xy: [-1000.0, -1000.0]
    geofence_max_xy: [1000.0, 1000.0]
    altitude_min: 2.0
    altitude_max: 120.0
    auto_start: false
    command_timeout: 0.5
    command_attempts: 5
    signing_key_file: ""
    publish_raw: true
    resume_after_failsafe: true         # resume after a link/stream failsafe, never a pilot's
    hold_land_timeout: 30.0             # s of planner silence before landing; 0 = never
    geoid_separation: 0.0               # m, N: uav/fix altitude = AMSL + N (sim: 0)
