"""
Stage 1 of the paper (Table I): the energy-efficient, LoS-secured tube path.

- sampling: candidate poses Q[k, q] around each route point (rows 3-5), checked by
  risouav_planner.feasibility (eq. (11)).
- chains: the layered graph, the exact minimum-energy chain of (15) by DP and the exact count
  of valid chains (rows 6-12); counting: the exact count modulo primes; enumeration: the
  paper's brute-force enumeration, the reference the tests hold the DP against.
- planner: plan_tube on a scenario, which returns the tube path (risouav_planner.tube.TubePlan).
"""

from risouav_planner.stage1.chains import (chain_energy, ChainProblem, ChainSolution,
                                           edge_masks, EnergyModel, solve_chains, step_inputs)
from risouav_planner.stage1.enumeration import brute_force_chains, valid_chain_energies
from risouav_planner.stage1.planner import energy_model, plan_tube
from risouav_planner.stage1.sampling import CandidateSet, sample_point
from risouav_planner.tube import TubePlan

__all__ = [
    'brute_force_chains', 'CandidateSet', 'chain_energy', 'ChainProblem', 'ChainSolution',
    'edge_masks', 'energy_model', 'EnergyModel', 'plan_tube', 'sample_point', 'solve_chains',
    'step_inputs', 'TubePlan', 'valid_chain_energies',
]
