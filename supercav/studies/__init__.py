"""The studies: one module per paper section or study, the functions its notebook calls.

Modules
-------
notebook           The notebooks' set-up in one call: ``ctx = notebook_context(params)`` gives
                   the root, the output folders, the scenario and its vehicle (all notebooks).
experiments        Shared experiment set-ups: adaptive POILC from the scenario, Delta draws and
                   the uncertainty cases (:func:`run_uncertainty_cases`), convergence summaries
                   (notebooks 04, 05, 08).
section3           The ILC channel's definiteness map and the GI solver of Section 3 (02, 03).
baselines          Case 1 (Section 4.1): P_j structure and the non-ILC baselines (04).
uncertainty        Case 2 (Section 4.2): causal Delta families, eq. (60), Proposition 1 (05).
delta_size         What "10 % uncertainty" means for ||Delta|| (eq. (63), notebook 05).
prop1_radius       The certified radius of a corrected Proposition 1 (05, 07).
nonlinear_vehicle  The same questions on the nonlinear vehicle: noise, initial-condition error,
                   input limits (08).
claims             The claims table of the paper's Sections 2-4 (07).
claims_beyond      The claims beyond the paper: the nonlinear vehicle (07).
sweep_tasks        The task kinds of the parameter sweeps, pure ``(spec, context) -> rows``.
sweep_report       Reading the committed sweeps' tables (05, 07, 09).
benchmarks         Implementations timed side by side: ``python -m supercav bench`` and the
                   scaling studies (06).

Imports: a study may import :mod:`supercav.vehicle`, :mod:`supercav.ilc`,
:mod:`supercav.report`, :mod:`supercav.validation` and other studies; never
:mod:`supercav.runner`. This ``__init__`` imports no study, so that the runner can ask a
study for its pre-run check (:func:`scenario_check`) without loading the others.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping

__all__ = ["SCENARIO_CHECKS", "scenario_check"]

#: notebook spec -> "module:function" of the study's check(values, scenario) of the notebook
#: parameters whose range depends on the scenario file given (raises ValueError naming the
#: parameter). The runner calls it before a notebook runs (supercav.runner.limits).
SCENARIO_CHECKS: dict[str, str] = {"08_nonlinear": "nonlinear_vehicle:check_notebook_parameters"}


def scenario_check(notebook: str) -> Callable[[Mapping[str, Any], Any], None] | None:
    """The pre-run check a study owns for one notebook, or ``None`` if it has none.

    Parameters
    ----------
    notebook : str
        Registered notebook spec name (for example ``"08_nonlinear"``).

    Returns
    -------
    callable or None
        ``check(values, scenario)``, raising ``ValueError`` naming the parameter.

    Examples
    --------
    >>> scenario_check("01_model") is None
    True
    >>> scenario_check("08_nonlinear").__name__
    'check_notebook_parameters'
    """
    target = SCENARIO_CHECKS.get(notebook)
    if target is None:
        return None
    module, function = target.split(":")
    return getattr(importlib.import_module(f"{__name__}.{module}"), function)
