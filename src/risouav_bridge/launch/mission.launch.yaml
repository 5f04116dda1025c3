# The whole onboard graph with the simulated vehicle: what `risouav mission` starts.
#   risouav launch $(ros2 pkg prefix ...)/share/risouav_bridge/launch/mission.launch.yaml \
#       scenario:=maps/dense_urban
# Works unchanged with `ros2 launch` on a ROS 2 installed from apt.
launch:
- arg: {name: scenario, default: "$(env RISOUAV_ROOT)/maps/dense_urban"}
- arg: {name: mavlink_port, default: "14540"}
- arg: {name: vehicle_connection, default: "udpout:127.0.0.1:$(var mavlink_port)"}
- arg: {name: bridge_connection, default: "udpin:127.0.0.1:$(var mavlink_port)"}
- arg: {name: record, default: ""}
- arg: {name: late_factor, default: "1.0"}
- arg: {name: ambulance_delay, default: "0.0"}
- arg: {name: stop_at, default: "-1"}
- arg: {name: stop_duration, default: "0.0"}
- arg: {name: speed_noise, default: "0.0"}
- arg: {name: seed, default: "0"}
- arg: {name: sim_args, default: ""}
# The simulated airframe (risouav_sim --airframe): heading (eq. (1)) or multicopter.
- arg: {name: airframe, default: "heading"}
# RIS phases the beamformer applies: exact (per-element path lengths) or far_field (eq. (17)).
- arg: {name: phase_mode, default: "exact"}
# MAVLink 2 signing key file shared by the bridge and the vehicle (mode 0600); "" = off.
- arg: {name: signing_key, default: ""}
# HMAC keys (mode 0600) of what comes from off board: the dispatcher's route (ambulance signs,
# route_listener verifies) and ground-station commands (/ground/command); "" = unsigned taken.
- arg: {name: route_key_file, default: ""}
- arg: {name: command_key_file, default: ""}
# Optional UDP fault proxy on the MAVLink link (vehicle -> proxy_port -> mavlink_port).
- arg: {name: fault_proxy, default: "false"}
- arg: {name: proxy_port, default: "14541"}
- arg: {name: link_loss, default: "0.0"}
- arg: {name: link_latency, default: "0.0"}
- arg: {name: link_jitter, default: "0.0"}
- arg: {name: proxy_args, default: ""}
- arg: {name: record_args, default: ""}
# Onboard nodes that can pick up again after a crash (they re-read the latched /route and
# /tube_path; a respawned bridge is engaged again by `risouav mission`) are respawned after
# respawn_delay s. The simulated vehicle, the ambulance, the fault proxy and the recorder are not.
- arg: {name: respawn, default: "true"}
- arg: {name: respawn_delay, default: "1.0"}
# managed:=true (issue 17): mavlink_bridge, route_listener, tube_planner, receding_horizon and
# beamformer start unconfigured (autostart false); lifecycle_manager configures them in that
# order, activates the four planner/beamformer nodes in that order and the bridge last (the
# vehicle hears the companion only once the chain feeding it is up), and bonds with them
# (get_state every 0.5 s); a managed node that dies is not respawned: the manager makes the
# bridge hold, then land, and deactivates the others, never the bridge (it refuses while the
# vehicle flies); a dead bridge leaves the vehicle to its offboard-loss failsafe. Default
# false: the nodes activate themselves and respawn as above.
- arg: {name: managed, default: "false"}
- arg: {name: bond_timeout, default: "4.0"}
- arg: {name: hold_before_land, default: "5.0"}
# Sim time (issue 17): use_sim_time:=true puts every node on /clock, which risouav_sim
# publishes from its physics time, run speed times faster than real time; every period and
# timeout of the graph is then sim time. Default: real time, no /clock.
- arg: {name: use_sim_time, default: "false"}
- arg: {name: speed, default: "1.0"}
# /clock messages per s of sim time (the resolution of every sim-time timer); each node pays
# for each message it takes, so fewer at high speed.
- arg: {name: clock_rate, default: "25.0"}

- executable:
    name: fault_proxy
    if: "$(var fault_proxy)"
    cmd: "risouav_fault_proxy --listen 127.0.0.1:$(var proxy_port) --forward 127.0.0.1:$(var mavlink_port) --loss $(var link_loss) --latency $(var link_latency) --jitter $(var link_jitter) --seed $(var seed) $(var proxy_args)"

- executable:
    name: risouav_sim
    cmd: "risouav_sim --connection $(var vehicle_connection) --scenario $(var scenario) --seed $(var seed) --signing-key-file '$(var signing_key)' --airframe $(var airframe) --speed-factor $(var speed) --clock $(var use_sim_time) --clock-rate $(var clock_rate) $(var sim_args)"

- node:
    pkg: risouav_bridge
    exec: mavlink_bridge
    name: mavlink_bridge
    respawn: "$(and $(var respawn) $(not $(var managed)))"
    respawn_delay: "$(var respawn_delay)"
    param:
    - {from: "$(find-pkg-share risouav_bridge)/config/bridge.yaml"}
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: autostart, value: "$(not $(var managed))"}
    - {name: connection, value: "$(var bridge_connection)"}
    - {name: signing_key_file, value: "'$(var signing_key)'"}
    - {name: command_key_file, value: "'$(var command_key_file)'"}
    - {name: scenario, value: "$(var scenario)"}
    - {name: resume_after_failsafe, value: true}

# The mission executive: serves the FlyMission action on /fly_mission (what `risouav mission`
# sends its goal to). Not respawned: a goal in progress does not survive it.
- node:
    pkg: risouav_bridge
    exec: mission_executive
    name: mission_executive
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: scenario, value: "$(var scenario)"}

- node:
    pkg: risouav_planner
    exec: ambulance
    name: ambulance
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: scenario, value: "$(var scenario)"}
    - {name: route_key_file, value: "'$(var route_key_file)'"}
    - {name: late_factor, value: "$(var late_factor)"}
    - {name: delay, value: "$(var ambulance_delay)"}
    - {name: stop_at, value: "$(var stop_at)"}
    - {name: stop_duration, value: "$(var stop_duration)"}
    - {name: speed_noise, value: "$(var speed_noise)"}
    - {name: seed, value: "$(var seed)"}

- node:
    pkg: risouav_planner
    exec: route_listener
    name: route_listener
    respawn: "$(and $(var respawn) $(not $(var managed)))"
    respawn_delay: "$(var respawn_delay)"
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: autostart, value: "$(not $(var managed))"}
    - {name: scenario, value: "$(var scenario)"}
    - {name: route_key_file, value: "'$(var route_key_file)'"}
    remap:
    - {from: route_in, to: /ambulance/route}

- node:
    pkg: risouav_planner
    exec: tube_planner
    name: tube_planner
    respawn: "$(and $(var respawn) $(not $(var managed)))"
    respawn_delay: "$(var respawn_delay)"
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: autostart, value: "$(not $(var managed))"}
    - {name: scenario, value: "$(var scenario)"}
    - {name: seed, value: "$(var seed)"}

- node:
    pkg: risouav_planner
    exec: receding_horizon
    name: receding_horizon
    respawn: "$(and $(var respawn) $(not $(var managed)))"
    respawn_delay: "$(var respawn_delay)"
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: autostart, value: "$(not $(var managed))"}
    - {name: scenario, value: "$(var scenario)"}
    - {name: seed, value: "$(var seed)"}

- node:
    pkg: risouav_beamformer
    exec: beamformer
    name: beamformer
    respawn: "$(and $(var respawn) $(not $(var managed)))"
    respawn_delay: "$(var respawn_delay)"
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: autostart, value: "$(not $(var managed))"}
    - {name: scenario, value: "$(var scenario)"}
    - {name: seed, value: "$(var seed)"}
    - {name: phase_mode, value: "$(var phase_mode)"}

# The lifecycle manager of managed:=true (it manages the bridge too, but never deactivates
# it: the bridge lands the vehicle).
- node:
    pkg: risouav_bridge
    exec: lifecycle_manager
    name: lifecycle_manager
    if: "$(var managed)"
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: bond_timeout, value: "$(var bond_timeout)"}
    - {name: hold_before_land, value: "$(var hold_before_land)"}

# The 3-D scene and map positions for Foxglove/Lichtblick (/scene/static, /scene,
# /location/*), recorded with the rest; scene:=false leaves it out. foxglove_port > 0: also
# a live foxglove-sdk WebSocket server on that port.
- arg: {name: scene, default: "true"}
- arg: {name: foxglove_port, default: "0"}
- node:
    pkg: risouav_bridge
    exec: scene_publisher
    name: scene_publisher
    if: "$(var scene)"
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: scenario, value: "$(var scenario)"}
    - {name: foxglove_port, value: "$(var foxglove_port)"}

- node:
    pkg: risouav_bridge
    exec: mcap_recorder
    name: mcap_recorder
    param:
    - {name: use_sim_time, value: "$(var use_sim_time)"}
    - {name: output, value: "$(var record)"}
    ros_args: "$(var record_args)"
