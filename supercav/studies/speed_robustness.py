"""Speed against robustness (notebook 11): every method over its tuning family, on every plant and the vehicle.

Speed is the trials to 1e-3 of the learnable part, ``||e_j - e*|| <= 1e-3 ||e_0 - e*||``
(:mod:`supercav.ilc.learnable`). Robustness is the one-step radius of a multiplicative model error
``I + Delta`` along the nominal run: an update ``u_{j+1} = u_j + du_j`` changes the error by
``g_j = H du_j`` on the model, ``v_j = e_j - g_j``; on the plant ``(I + Delta) H`` the next error is
``v_j - Delta g_j``, and the smallest ``||Delta||_2`` that makes ``||e_{j+1}|| > ||e_j||`` is

    radius_j = (||e_j|| - ||v_j||) / ||g_j||

(rank one, ``Delta = -delta v g^T / (||v|| ||g||)``: P1c's unstructured radius,
:func:`supercav.studies.prop1_radius.unstructured_radius` with alpha = 1, written out here so that the
sweep tasks' imports stay shallow; tests/test_speed_robustness.py checks that the two agree). ``radius_trial_1`` is that of the first update (e_0 ->
e_1, "trial 1" as in notebook 05), ``radius_min`` its minimum over the updates before the run reaches
1e-3 of the learnable part (over all updates when it never does). A nominal rise gives radius 0.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from supercav.ilc.trials import run_trials
from supercav.report.tables import ROUNDING_BOUND, bounded_pair
from supercav.ilc.learnable import DEFAULT_TARGET, relative_to_learnable, trials_to_target

__all__ = ["COLUMNS", "one_step_radii", "rank_one_delta", "run_row", "converges", "speed_robustness_rows", "pareto_front"]

COLUMNS = ("plant", "method", "tuning", "trials_to_1e-3", "radius_trial_1", "radius_min")


def one_step_radii(H, U, E) -> np.ndarray:
    """``(||e_j|| - ||v_j||) / ||g_j||`` per update j (g_j = H (u_{j+1} - u_j), v_j = e_j - g_j), clipped at 0.

    NaN where ``g_j = 0`` (no update: no Delta makes the trial rise).
    """
    matvec = H.matvec if hasattr(H, "matvec") else (lambda x: np.asarray(H, dtype=float) @ x)
    U, E = np.asarray(U, dtype=float), np.asarray(E, dtype=float)
    out = np.empty(len(U) - 1)
    for j in range(len(U) - 1):
        g = matvec(U[j + 1] - U[j])
        ng = float(np.linalg.norm(g))
        out[j] = (np.linalg.norm(E[j]) - np.linalg.norm(E[j] - g)) / ng if ng > 0 else np.nan
    return np.where(np.isnan(out), np.nan, np.maximum(out, 0.0))


def rank_one_delta(e, g, delta: float) -> np.ndarray:
    """The worst Delta of norm ``delta`` for the step (e, g): ``-delta v g^T / (||v|| ||g||)``, v = e - g."""
    e, g = np.asarray(e, dtype=float), np.asarray(g, dtype=float)
    v = e - g
    return -delta * np.outer(v, g) / (np.linalg.norm(v) * np.linalg.norm(g))


def run_row(setup, method: str, tuning_text: str, tuning: float, alg, e_star, n_trials: int,
            target: float = DEFAULT_TARGET) -> dict:
    """One run of ``alg`` on ``setup`` (perfect model): speed and the one-step radii."""
    try:
        res = run_trials(alg, setup.problem, n_trials, stop_on_divergence=False)
    except ValueError as exc:
        return {"method": method, "tuning": tuning, "tuning_parameter": tuning_text,
                "applicable": False, "note": str(exc)[:120]}
    rel = relative_to_learnable(res.e, e_star)
    reached = trials_to_target(rel, target)
    radii = one_step_radii(setup.H, res.u, res.e)
    upto = int(reached) if np.isfinite(reached) else radii.size
    window = radii[:upto]
    en = res.error_norms
    return {"method": method, "tuning": tuning, f"trials_to_{target:g}": reached,
            "radius_trial_1": float(radii[0]) if radii.size else np.nan,
            "radius_min": float(np.nanmin(window)) if np.any(np.isfinite(window)) else np.nan,
            "tuning_parameter": tuning_text, "applicable": True,
            **bounded_pair("final_ratio", en[-1] / en[0]), **bounded_pair("final_learnable_ratio", rel[-1]),
            "diverged_at": np.nan if res.diverged_at is None else int(res.diverged_at),
            "monotone": bool(np.all(np.diff(en) <= 1e-9 * en[:-1])), "converges": converges(res), "note": ""}


def converges(res) -> bool:
    """Converged: no divergence, ||e_n|| <= ||e_0||, and the last input update at most 1e-3 of the first."""
    if res is None or res.diverged_at is not None:
        return False
    du = np.linalg.norm(np.diff(res.u, axis=0), axis=1)
    return bool(du[0] == 0 or du[-1] <= 1e-3 * du[0]) and bool(res.error_norms[-1] <= res.error_norms[0])


def speed_robustness_rows(setup, plant: str, methods, e_star, n_trials: int) -> pd.DataFrame:
    """:func:`run_row` for each ``(method, tuning text, tuning, algorithm)`` of ``methods`` (tuning.method_grid)."""
    rows = [{"plant": plant, **run_row(setup, m, t, k, alg, e_star, n_trials)} for m, t, k, alg in methods]
    df = pd.DataFrame(rows)
    first = [c for c in COLUMNS if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


def pareto_front(df: pd.DataFrame, speed: str = "trials_to_0.001", robust: str = "radius_min") -> pd.Series:
    """True for the Pareto-optimal rows: fewer trials to the target and a larger radius.

    Only rows that reach the target take part (a run that never reaches it has no speed).
    A row is dominated when another has trials <= and radius >= with one of them strict.
    """
    ok = df[speed].notna() & df[robust].notna()
    t, r = df[speed].to_numpy(float), df[robust].to_numpy(float)
    front = np.zeros(len(df), dtype=bool)
    for i in np.flatnonzero(ok.to_numpy()):
        dominated = ok.to_numpy() & (t <= t[i]) & (r >= r[i]) & ((t < t[i]) | (r > r[i]))
        front[i] = not dominated.any()
    return pd.Series(front, index=df.index)
