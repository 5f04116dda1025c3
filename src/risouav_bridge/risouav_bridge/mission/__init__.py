"""
The whole mission end to end (`risouav mission`): run the graph, fly, land, report.

- `runner`: MissionMonitor (the outside observer node), run_mission, evaluate_flight.
- `figures`: the paper's Fig. 6(d) and Fig. 7(b) drawn from a flown mission or a log.
"""
