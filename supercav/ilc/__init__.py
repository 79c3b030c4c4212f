"""Iterative learning control: lifted operators, the algorithms behind one interface, the trial
runner, the exact fast paths and the gradient-iterative (GI) Lyapunov solver.

Modules
-------
markov      Markov parameters and the relative degree (eqs. (33)-(36)), three implementations.
lifted      Lifted (supervector) operators and free responses (eq. (37)).
base        The interface of the update laws (``update(u, e) -> (u_next, info)``).
poilc       Classical and adaptive parameter-optimal ILC (eqs. (40)-(56)), the gain penalty.
peers       Arimoto P-type, gradient (model-based and model-free), norm-optimal, model inverse,
            the zero-phase Q-filter around any law.
constrained Norm-optimal ILC with the deflection box (and rate limit), a law clipped to the box.
trials      :func:`run_trials` and :func:`run_trials_batch`, the trial loop.
algorithms  The names of the former single module, re-exported for back-compatibility.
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

from supercav.ilc.base import ILCAlgorithm
from supercav.ilc.peers import ArimotoPType, GradientILC, ModelInverseILC, NormOptimalILC, QFilteredILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import TrialResult, run_trials, run_trials_batch
from supercav.ilc.gi import gi_lyapunov_solve, gi_solve
from supercav.ilc.lifted import ILCProblem, LiftedPlant, lifted_matrix
from supercav.ilc.markov import markov_parameters

__all__ = [
    "ILCAlgorithm", "ClassicalPOILC", "AdaptivePOILC", "ArimotoPType", "GradientILC",
    "NormOptimalILC", "ModelInverseILC", "QFilteredILC", "TrialResult", "run_trials",
    "run_trials_batch", "gi_solve", "gi_lyapunov_solve", "ILCProblem", "LiftedPlant",
    "lifted_matrix", "markov_parameters",
]
