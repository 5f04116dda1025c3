# The planner nodes alone, on recorded time, with a recorder of what they publish: what
# `risouav log reproduce` starts before replaying a flight's planner inputs into them.
launch:
- arg: {name: scenario, default: "$(env RISOUAV_ROOT)/maps/dense_urban"}
- arg: {name: seed, default: "0"}
- arg: {name: record}

- node:
    pkg: risouav_planner
    exec: route_listener
    name: route_listener
    param:
    - {name: scenario, value: "$(var scenario)"}
    - {name: use_sim_time, value: true}
    remap:
    - {from: route_in, to: /ambulance/route}

- node:
    pkg: risouav_planner
    exec: tube_planner
    name: tube_planner
    param:
    - {name: scenario, value: "$(var scenario)"}
    - {name: seed, value: "$(var seed)"}
    - {name: use_sim_time, value: true}

- node:
    pkg: risouav_planner
    exec: receding_horizon
    name: receding_horizon
    param:
    - {name: scenario, value: "$(var scenario)"}
    - {name: seed, value: "$(var seed)"}
    - {name: use_sim_time, value: true}

- node:
    pkg: risouav_bridge
    exec: mcap_recorder
    name: mcap_recorder
    param:
    - {name: output, value: "$(var record)"}
    - {name: include, value: "^/(route|tube_path|setpoint|diagnostics)$"}
