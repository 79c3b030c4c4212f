"""What keeps a notebook run finite and meaningful, checked before it runs.

Two things, both applied by the runner before any notebook runs (exit code 2) and by
:func:`supercav.runner.nbparams.validate_parameters` inside a notebook (so a direct papermill run is
held to the same limits):

* :data:`SCENARIO_OVERRIDES`: notebook parameters that replace a scenario-file entry (notebook
  04's ``horizon``, 05's ``n_draws``, ...). They go through
  :func:`supercav.vehicle.params.override_scenario`, the validation of the file itself (ranges, whole
  number of samples, the horizon ending after the command starts, ...).
* :func:`check_limits`: size-like parameters have upper bounds, and the run's cost is
  estimated from N (the samples per trial) and the trial counts; a run estimated above
  :data:`MAX_ESTIMATED_S` is refused with the estimate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from supercav import studies  # the wing: each study owns its pre-run check
from supercav.validation import OneLineError

__all__ = ["MAX_ESTIMATED_S", "SCENARIO_OVERRIDES", "LimitError", "check_limits",
           "decomposition_seconds", "overridden_scenario", "samples", "trial_seconds"]


class LimitError(OneLineError):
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

    Returns ``(scenario as in the file, scenario with the overrides)``, or ``(None, None)``.

    Raises
    ------
    supercav.vehicle.params.ParameterError
        For an invalid file or override (names file, key, range and the parameter).
    """
    from supercav.vehicle.params import load_scenario, override_scenario

    if not isinstance(values.get("scenario_file"), str):
        return None, None
    path = Path(values["scenario_file"]).expanduser()
    scenario = base = load_scenario(path if path.is_absolute() else root / path)
    for name, (entry, command) in SCENARIO_OVERRIDES.get(spec_name, {}).items():
        value = values.get(name)
        if value is None or value == 0 or isinstance(value, bool):
            continue
        scenario = override_scenario(scenario, {entry: value},
                                     f"notebook {spec_name}'s {name} = {value!r}",
                                     command=command)
    return base, scenario


#: Largest estimated run time of one notebook (s) the runner starts.
MAX_ESTIMATED_S = 1800.0
#: Largest number of samples N of one trial in a notebook: the lifted model is a dense N x N
#: matrix (200 MB at N = 5000) of which a notebook keeps several.
MAX_NOTEBOOK_SAMPLES = 5000

# Cost model (s), fitted generously to timings on a loaded 2-core machine (this is an upper
# estimate for refusing hour-long runs, not a prediction): one ILC trial of the exact fast
# path ~ N^2, of the literal dense GI step ~ N^3, one GI iteration ~ N^3, one symmetric
# eigenvalue decomposition ~ N^3.


def _trial_s(n: float, literal: bool = False) -> float:
    return 5e-3 + (1e-9 * n ** 3 if literal else 1.5e-7 * n ** 2)


def _gi_iteration_s(n: float) -> float:
    return 1e-5 + 1e-9 * n ** 3


def _eig_s(n: float) -> float:
    return 1e-3 + 2e-9 * n ** 3


def _samples(horizon: float, dt: float) -> int:
    return max(1, int(round(horizon / dt)))


# The same cost model, for the sweeps (supercav.runner.sweep composes a task's estimate from these).


def trial_seconds(n_samples: float, literal: bool = False) -> float:
    """Upper estimate of one ILC trial of ``n_samples`` samples (s).

    Parameters
    ----------
    n_samples : float
        Samples per trial, N.
    literal : bool
        The literal dense GI step (~ N^3) instead of the exact fast path (~ N^2).

    Returns
    -------
    float

    Examples
    --------
    >>> round(trial_seconds(4000), 3)
    2.405
    """
    return _trial_s(n_samples, literal)


def decomposition_seconds(n_samples: float) -> float:
    """Upper estimate of one dense N x N decomposition (symmetric eigenvalues, an SVD) (s)."""
    return _eig_s(n_samples)


def samples(horizon: float, dt: float) -> int:
    """Samples N of a trial of ``horizon`` s at sample time ``dt`` s (at least 1)."""
    return _samples(horizon, dt)


def estimate(spec_name: str, values: Mapping[str, Any], base, scenario
             ) -> tuple[float, dict[str, int]]:
    """Upper estimate of a notebook's run time (s) and the trial lengths N it implies.

    Parameters
    ----------
    spec_name : str
        Registered spec name.
    values : mapping
        Every parameter of the notebook.
    base, scenario : ScenarioParams or None
        The notebook's scenario as in the file, and with its overrides applied.

    Returns
    -------
    seconds : float
    samples : dict
        ``{what: N}`` for each trial length the notebook builds.
    """
    if scenario is None:
        return 0.0, {}
    dt = scenario.sampling["dt"]
    horizon = base.sampling["horizon"]
    ilc, unc = scenario.ilc, scenario.uncertainty
    n = _samples(horizon, dt)
    variants = len(values.get("variants", ["one"]))
    literal = values.get("implementation") == "literal"
    v = values
    if spec_name == "01_model":
        steps = _samples(v["step_duration"], v["dt"])
        return 2 * 1e-6 * steps ** 2, {"step_duration / dt": steps}
    if spec_name == "02_ilc_channel":
        map_h = v["map_horizon"] or horizon
        sizes = {f"map_horizon / {d:g}": _samples(map_h, d) for d in v["dt_grid"]}
        seconds = variants * len(v["q_pitch_rate_grid"]) * sum(_eig_s(m) for m in sizes.values())
        seconds += variants * 8 * v["n_trials"] * _trial_s(n, literal=True)  # 8 methods
        return seconds, {**sizes, "horizon / dt": n}
    if spec_name == "03_gi_solver":
        m = _samples(v["gi_horizon"], dt)
        seconds = (len(v["mu_fractions"]) + 2) * v["max_iter"] * _gi_iteration_s(m)
        seconds += 3 * v["n_trials"] * _trial_s(n, literal=True)
        return seconds, {"gi_horizon / dt": m, "horizon / dt": n}
    if spec_name == "04_case1":
        n = _samples(scenario.sampling["horizon"], dt)
        runs = variants * (2 + len(ilc["qd_scales"]) + 2 * len(v["qd_equivalence_factors"]))
        return runs * ilc["n_trials"] * _trial_s(n, literal), {"horizon / dt": n}
    if spec_name == "05_case2":
        draws = unc["n_draws"]
        per_draw = (unc["n_trials_small"] + unc["n_trials_large"]) * _trial_s(n, literal)
        return variants * draws * (per_draw + _eig_s(n)), {"horizon / dt": n}
    if spec_name == "06_scaling":
        seconds = v["repeats"] * sum(v["n_trials"] * (_trial_s(size, True) + _trial_s(size))
                                     for size in v["sizes"])
        sizes = {f"dt_horizon / {d:g}": _samples(v["dt_horizon"], d) for d in v["dt_values"]}
        seconds += sum(v["dt_n_trials"] * _trial_s(m) for m in sizes.values())
        return seconds, {**sizes, **{f"size {size}": size for size in v["sizes"]}}
    return 0.0, {"horizon / dt": n}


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
        Naming the parameter (or the file and key) and what was expected; for a run too
        long or too large, the estimate.
    """
    from supercav.vehicle.params import ParameterError

    try:
        base, scenario = overridden_scenario(spec_name, values, root)
    except ParameterError as exc:
        raise LimitError(str(exc)) from exc
    check = studies.scenario_check(spec_name) if scenario is not None else None
    if check is not None:
        try:
            check(values, scenario)
        except ValueError as exc:
            raise LimitError(f"notebook {spec_name}: {exc} (scenario {values['scenario_file']})") from exc
    try:
        seconds, samples = estimate(spec_name, values, base, scenario)
    except ParameterError as exc:
        raise LimitError(str(exc)) from exc
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return  # a malformed value: the parameter's own check reports it
    large = {what: n for what, n in samples.items() if n > MAX_NOTEBOOK_SAMPLES}
    if large:
        listed = ", ".join(f"{what} = {n}" for what, n in large.items())
        raise LimitError(f"notebook {spec_name}: trials of at most {MAX_NOTEBOOK_SAMPLES} samples "
                         f"(dense N x N lifted models), got {listed}")
    if seconds > MAX_ESTIMATED_S:
        raise LimitError(
            f"notebook {spec_name}: these parameters would run for about {seconds / 60:.0f} min "
            f"(estimated from N = {max(samples.values(), default=0)} samples and the trial "
            f"counts; the limit is {MAX_ESTIMATED_S / 60:.0f} min): use fewer trials, draws or "
            "iterations, or a shorter horizon")
