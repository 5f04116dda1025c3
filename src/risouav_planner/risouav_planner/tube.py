"""
The tube path Phi that Stage 1 plans and Stage 2 flies through (Table I row 13).

Its own module because both stages use it: Stage 1 builds it, Stage 2 and the nodes read it,
and Stage 2 must not import Stage 1.
"""

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np


@dataclass
class TubePlan:
    """
    The tube path Phi of Table I row 13, with what Stage 2 and the nodes need.

    Layer 0 is the UAV's start pose; layers 1..K are the chosen spheres S[k, q_k]. centres
    (K+1, 3), yaws (K+1,), bs_ids (K+1,), snr (K+1,) linear, inputs U[k] (K, 4), times (K+1,)
    on the route's schedule, energy (15) in the paper's units, energy_joules from the propulsion
    model, valid_chains (aleph, exact), candidates per route point (stage1.CandidateSet),
    runtime_s; problem and model: Stage 1's ChainProblem and EnergyModel, kept for the
    diagnosis (None on a tube rebuilt from a message). slot_cache holds Stage 2's samples.
    """

    scenario_name: str
    seed: Optional[int]
    route: object
    times: np.ndarray
    centres: np.ndarray
    radius: float
    yaws: np.ndarray
    bs_ids: List[str]
    snr: np.ndarray
    inputs: np.ndarray
    energy: float
    energy_joules: float
    valid_chains: int
    chain: np.ndarray
    candidates: list
    runtime_s: float
    attempts: List[dict]
    problem: object = None
    model: object = None
    slot_cache: dict = field(default_factory=dict)

    @property
    def num_segments(self):
        """K."""
        return len(self.centres) - 1
