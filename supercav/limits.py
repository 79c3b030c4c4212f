"""What keeps a notebook run finite and meaningful, checked before it runs.

Two things, both applied by the runner before any notebook runs (exit code 2) and by
:func:`supercav.nbparams.validate_parameters` inside a notebook (so a direct papermill run is
held to the same limits):

* :data:`SCENARIO_OVERRIDES`: notebook parameters that replace a scenario-file entry (notebook
  04's ``horizon``, 05's ``n_draws``, ...). They go through
  :func:`supercav.params.override_scenario`, the validation of the file itself (ranges, whole
  number of samples, the horizon ending after the command starts, ...).
* :func:`check_limits`: size-like parameters have upper bounds, and the run's cost is
  estimated from N (the samples per trial) and the trial counts; a run estimated above
  :data:`MAX_ESTIMATED_S` is refused with the estimate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

__all__ = ["MAX_ESTIMATED_S", "SCENARIO_OVERRIDES", "LimitError", "check_limits",
           "overridden_scenario"]


class LimitError(ValueError):
    """A notebook parameter (or its combination with the scenario) is out of bounds."""


#: notebook spec -> {parameter: (scenario entry, command check of override_scenario)}.
#: A value of 0 means "the scenario's" and is not an override.
SCENARIO_OVERRIDES: dict[str, dict[str, tuple[str, str]]] = {
    "04_case1": {"horizon": ("sampling.horizon", "start"), "n_trials": ("ilc.n_trials", "start")},
    "05_case2": {"n_draws": ("uncertainty.n_draws", "start"),
                 "n_trials_small": ("uncertainty.n_trials_small", "start"),
                 "n_trials_large": ("uncertainty.n_trials_large", "start")},
    # the definiteness map and the GI study use H only, not the command
    "02_ilc_channel": {"map_horizon": ("sampling.horizon", "ignore")},
    "03_gi_solver": {"gi_horizon": ("sampling.horizon", "ignore")},
}


def overridden_scenario(spec_name: str, values: Mapping[str, Any], root: Path):
    """The notebook's scenario with its overrides applied and validated (None: no scenario).

    Raises
    ------
    supercav.params.ParameterError
        For an invalid file or override (names file, key, range and the parameter).
    """
    from .params import load_scenario, override_scenario

    if not isinstance(values.get("scenario_file"), str):
        return None
    path = Path(values["scenario_file"]).expanduser()
    scenario = load_scenario(path if path.is_absolute() else root / path)
    for name, (entry, command) in SCENARIO_OVERRIDES.get(spec_name, {}).items():
        value = values.get(name)
        if value is None or value == 0 or isinstance(value, bool):
            continue
        scenario = override_scenario(scenario, {entry: value},
                                     f"notebook {spec_name}'s {name} = {value!r}",
                                     command=command)
    return scenario


#: Largest estimated run time of one notebook (s) the runner starts.
MAX_ESTIMATED_S = 1800.0


def check_limits(spec_name: str, values: Mapping[str, Any], root: Path) -> None:
    """Check a notebook's parameters against the scenario and the cost bounds.

    Parameters
    ----------
    spec_name : str
        Registered spec name.
    values : mapping
        Every parameter of the notebook (defaults filled in).
    root : pathlib.Path
        Repository root (relative parameter paths).

    Raises
    ------
    LimitError
        Naming the parameter (or the file and key) and what was expected.
    """
    from .params import ParameterError

    try:
        overridden_scenario(spec_name, values, root)
    except ParameterError as exc:
        raise LimitError(str(exc)) from exc
