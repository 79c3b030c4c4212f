"""Iterative learning control: lifted operators, the algorithms behind one interface, the trial
runner, the exact fast paths and the gradient-iterative (GI) Lyapunov solver.

Modules
-------
lifted      Markov parameters, lifted (supervector) operators and free responses
            (eqs. (33)-(37)).
algorithms  ILC algorithms behind one interface (``update(e, u) -> u_next``) and
            :func:`run_trials`: classical and adaptive POILC (eqs. (44)-(56)) and the peers
            (Arimoto, gradient, norm-optimal, model inverse, Q-filtered, constrained).
fast        Exact fast paths of the POILC updates (Toeplitz, SVD): same mathematics, less
            arithmetic.
gi          The GI solver of ``A X + X^T B = F`` (Section 3.2, eq. (54)).
problems    Standard ILC benchmark problems posed as other ILC packages pose them.
plants      Plants from the ILC literature as TOML files (``data/plants/``), validated, lifted.
stall       A stall is a fixed point: the fixed-point test every stall verdict uses, the reachable
            floor of a reference, and eq. (46)'s strict decrease from the closed form of eq. (47).
learnable   The learnable part of a reference and the floor e*; sigma_min in extended precision.

Imports: numpy, scipy and the base modules only; nothing of the vehicle, the studies, the
figures or the runner. Any plant given as a lifted matrix works.

Examples
--------
>>> import numpy as np
>>> from supercav.ilc import AdaptivePOILC, ILCProblem, LiftedPlant, run_trials
>>> plant = LiftedPlant.from_markov([0.0, 1.0, -0.5, 0.25], N=3)   # a causal plant, l = 1
>>> problem = ILCProblem(plant, r=np.ones(3), d=np.zeros(3), l=1)
>>> result = run_trials(AdaptivePOILC(w=1e-6), problem, n_trials=30)
>>> bool(result.error_norms[-1] < 1e-3 * result.error_norms[0])
True
"""

from supercav.ilc.algorithms import (AdaptivePOILC, ArimotoPType, ClassicalPOILC, GradientILC,
                                     ILCAlgorithm, ModelInverseILC, NormOptimalILC, QFilteredILC,
                                     TrialResult, run_trials, run_trials_batch)
from supercav.ilc.gi import gi_lyapunov_solve, gi_solve
from supercav.ilc.lifted import ILCProblem, LiftedPlant, lifted_matrix, markov_parameters

__all__ = [
    "ILCAlgorithm", "ClassicalPOILC", "AdaptivePOILC", "ArimotoPType", "GradientILC",
    "NormOptimalILC", "ModelInverseILC", "QFilteredILC", "TrialResult", "run_trials",
    "run_trials_batch", "gi_solve", "gi_lyapunov_solve", "ILCProblem", "LiftedPlant",
    "lifted_matrix", "markov_parameters",
]
