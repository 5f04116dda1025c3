"""Table I rows 3-5: candidate poses Q[k, q] drawn around each route point R[k]."""

from dataclasses import dataclass
from typing import List

import numpy as np

from risouav_planner.feasibility import check_poses, REASONS


@dataclass
class CandidateSet:
    """All draws at one route point R[k]: pose, why each rejected one was rejected, BS, SNR."""

    k: int
    positions: np.ndarray       # (D, 3) every drawn position
    yaws: np.ndarray            # (D,)
    reasons: List[str]          # (D,) 'accepted' or the first failed check
    bs_ids: List[str]           # (D,) serving station ('' when none)
    snr: np.ndarray             # (D,) linear
    accepted: np.ndarray        # indices into the draws, in acceptance order (the Q[k, q])

    def counts(self):
        """Count the draws per reason."""
        out = {}
        for r in self.reasons:
            out[r] = out.get(r, 0) + 1
        return out


def sample_point(scenario, rng, k, mt, q_target, radius, max_draws, accepted_spheres,
                 overlap):
    """Table I rows 3-5 at route point R[k]: draw until Q_k are accepted or max_draws spent."""
    pl, lim = scenario.planner, scenario.limits
    centre = scenario.route.route_points[k]
    pos_all, yaw_all, reasons, bs_ids, snr_all, accepted = [], [], [], [], [], []
    mine = []
    draws = 0
    batch = max(4 * q_target, 32)
    while len(accepted) < q_target and draws < max_draws:
        n = min(batch, max_draws - draws)
        ang = rng.uniform(-np.pi, np.pi, n)
        rad = pl.max_offset * np.sqrt(rng.random(n))
        z = rng.uniform(lim.z_min, lim.z_max, n)
        yaw = rng.uniform(-np.pi, np.pi, n)
        p = np.column_stack([centre[0] + rad * np.cos(ang), centre[1] + rad * np.sin(ang), z])
        chk = check_poses(scenario, p, mt)
        if pl.los_margin > 0:  # few poses pass (11) with the margin: check more per call
            batch = min(2 * batch, 512)
        for i in range(n):
            code = int(chk.reason[i])
            if code == 0 and overlap != 'none':
                others = mine if overlap == 'point' else accepted_spheres + mine
                if others and np.min(np.linalg.norm(np.array(others) - p[i], axis=1)) \
                        < 2 * radius:
                    code = REASONS.index('overlap')
            pos_all.append(p[i])
            yaw_all.append(yaw[i])
            reasons.append(REASONS[code])
            b = int(chk.bs_index[i])
            bs_ids.append(scenario.base_stations[b].id if b >= 0 else '')
            snr_all.append(float(chk.snr[i]))
            draws += 1
            if code == 0:
                accepted.append(len(pos_all) - 1)
                mine.append(p[i])
                if len(accepted) == q_target:
                    break
    return CandidateSet(k, np.array(pos_all).reshape(-1, 3), np.array(yaw_all), reasons,
                        bs_ids, np.array(snr_all), np.array(accepted, dtype=int))
