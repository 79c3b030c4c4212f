"""The ILC algorithms and the trial runner under their former single module's name.

Back-compatibility only: since issue 34 the code lives in one module per family, and the
package imports from there; this module re-exports the public names for code written
against ``supercav.ilc.algorithms``::

    supercav.ilc.base         ILCAlgorithm, the interface every update law implements
    supercav.ilc.poilc        ClassicalPOILC, AdaptivePOILC, penalty_weight, PENALTIES
    supercav.ilc.peers        ArimotoPType, GradientILC, NormOptimalILC, ModelInverseILC,
                              ModelFreeGradientILC, QFilteredILC, estimate_plant_gain
    supercav.ilc.constrained  ConstrainedNormOptimalILC, RateConstrainedNormOptimalILC, ClippedILC
    supercav.ilc.trials       run_trials, run_trials_batch, TrialResult, TrialPlant,
                              TrialDivergenceError, TABLE_COLUMNS, MAX_TRIALS

New code imports from those modules (or from :mod:`supercav.ilc`).

Examples
--------
>>> from supercav.ilc import algorithms, poilc, trials
>>> algorithms.AdaptivePOILC is poilc.AdaptivePOILC and algorithms.run_trials is trials.run_trials
True
"""

from supercav.ilc import base, constrained, peers, poilc, trials
from supercav.ilc.base import ILCAlgorithm
from supercav.ilc.constrained import ClippedILC, ConstrainedNormOptimalILC, RateConstrainedNormOptimalILC
from supercav.ilc.peers import (ArimotoPType, GradientILC, ModelFreeGradientILC, ModelInverseILC, NormOptimalILC,
                                QFilteredILC, estimate_plant_gain)
from supercav.ilc.poilc import PENALTIES, AdaptivePOILC, ClassicalPOILC, penalty_weight
from supercav.ilc.trials import (MAX_TRIALS, TABLE_COLUMNS, TrialDivergenceError, TrialPlant, TrialResult, run_trials,
                                 run_trials_batch)

#: The family modules' public names, in one list (each module declares its own).
__all__ = [*base.__all__, *poilc.__all__, *peers.__all__, *constrained.__all__, *trials.__all__]
