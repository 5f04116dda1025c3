"""
Closed-loop benchmark (issue 6 "What it must show"): the planner flown by the simulated vehicle.

`python bench/run.py closed_loop`. bench/closed_loop.py's fly() over seeds 0-4, on time and
with the ambulance 20 % late and stopping 5 s at R[3]; the flown LoS fraction (both links, 10 Hz
samples) and the motion maxima against the limits of (1) and (14).
"""

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

SEEDS = [0, 1, 2, 3, 4]
CASES = (('on time', 1.0, {}), ('20% late + 5 s stop at R[3]', 1.2, {3: 5.0}))


def run():
    """Return the benchmark rows."""
    import closed_loop
    from risouav_planner.scenario import load_scenario
    scenario = load_scenario(closed_loop.MAP)
    lim = scenario.limits
    rows = []
    for name, late, stops in CASES:
        flights = [closed_loop.fly(scenario, s, late, stops) for s in SEEDS]
        fr = [f.los_fraction for f in flights]
        settings = {'seeds': SEEDS, 'late_factor': late, 'stops': stops,
                    'fractions': fr, 'los_margin': scenario.planner.los_margin,
                    'smoothness': scenario.planner.smoothness}
        rows.append({'figure': f'flown LoS fraction min ({name})', 'value': min(fr),
                     'unit': '', 'target': '>= 0.99', 'settings': settings})
        rows.append({'figure': f'flown LoS fraction mean ({name})', 'value': float(np.mean(fr)),
                     'unit': '', 'target': '>= 0.99', 'settings': settings})
        rows.append({'figure': f'flown min SNR ({name})',
                     'value': min(float(np.min(f.snr_db)) for f in flights), 'unit': 'dB',
                     'target': f'>= {scenario.channel.snr_min_db:g}',
                     'settings': {'seeds': SEEDS}})
        for key, limit, label in (('v_h', lim.v_max, 'horizontal speed'),
                                  ('u', lim.u_max, 'vertical speed'),
                                  ('a_h', lim.v_dot_max, 'horizontal accel'),
                                  ('a_v', lim.u_dot_max, 'vertical accel')):
            # to 1e-4: the vehicle saturates exactly at the limit, and the finite differences
            # of motion_maxima read that as e.g. 5.0000013
            rows.append({'figure': f'flown max {label} ({name})',
                         'value': round(max(f.maxima[key] for f in flights), 4), 'unit': 'SI',
                         'target': f'<= {limit:g}', 'settings': {'seeds': SEEDS}})
    return rows
