# The planning half of the graph (no vehicle): the ambulance shares its route, the listener
# validates it, Stage 1 plans the tube, Stage 2 publishes setpoints from vehicle_state.
launch:
- arg: {name: scenario, default: "$(env RISOUAV_ROOT)/maps/dense_urban"}
- arg: {name: seed, default: "0"}
- arg: {name: autostart, default: "false"}
- node:
    pkg: risouav_planner
    exec: ambulance
    name: ambulance
    param:
    - {name: scenario, value: "$(var scenario)"}
    - {name: autostart, value: "$(var autostart)"}
- node:
    pkg: risouav_planner
    exec: route_listener
    name: route_listener
    param:
    - {name: scenario, value: "$(var scenario)"}
    remap:
    - {from: route_in, to: /ambulance/route}
- node:
    pkg: risouav_planner
    exec: tube_planner
    name: tube_planner
    param:
    - {name: scenario, value: "$(var scenario)"}
    - {name: seed, value: "$(var seed)"}
- node:
    pkg: risouav_planner
    exec: receding_horizon
    name: receding_horizon
    param:
    - {name: scenario, value: "$(var scenario)"}
    - {name: seed, value: "$(var seed)"}
