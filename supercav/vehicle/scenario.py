"""The vehicle's ILC channel: fin-stabilised loop plus cavitator feed-forward (Figure 1).

Loop (one trial, samples k = 0..M, dt from the scenario file)::

    r(k) --> [N_r] --+--> delta_f(k) --> +-------------------+
                     |                   |   vehicle (ZOH)   | --> q(k) = y(k)
    x(k) --> [-K] ---+   u(k) = delta_c  |  x = [alpha, q]   |
                         (ILC input) --> +-------------------+

* fin: discrete LQR state feedback ``delta_f = -K x + N_r r`` designed with
  ``control.dlqr`` on the fin column of the ZOH model; ``N_r`` makes the steady-state gain
  from r to q equal to one (reference feed-forward). This loop alone (u = 0) is the paper's
  "conventional LQR" baseline and ILC trial 0.
* cavitator: the ILC feed-forward input ``u_j`` learnt over trials (eq. (48)).

The lifted model of this loop (eq. (37)) is ``e_j = r - d - H u_j`` with H from the Markov
parameters of (A - B_f K, B_c, C) and d the loop's response to r from zero initial state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np
import pandas as pd

from supercav.ilc.lifted import ILCProblem, LiftedPlant, free_response
from supercav.ilc.markov import markov_parameters, relative_degree
from supercav.vehicle.model import discretize, linearize, trim
from supercav.vehicle.params import ScenarioParams, VehicleParams, override_scenario

__all__ = [
    "pitch_rate_command", "FinLoop", "design_fin_lqr", "VehicleILC", "build_vehicle_ilc",
    "closed_loop_matrices", "lifted_from_matrices", "definiteness", "definiteness_map",
    "trial_signals", "trial_peaks", "PEAK_COLUMNS",
]

#: Columns of :func:`trial_peaks` (peak magnitudes over one trial, rad and rad/s).
PEAK_COLUMNS = ("alpha_max_rad", "q_max_rad_s", "delta_f_max_rad", "delta_c_max_rad")


def _smoothstep(tau):
    """Quintic smoothstep 10 t^3 - 15 t^4 + 6 t^5: C^2, zero slope and curvature at both ends."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def pitch_rate_command(t_s, shape: str, amplitude: float, rise_time: float, hold_time: float,
                       start_time: float) -> np.ndarray:
    """Pitch-rate command q_com(t) in rad/s.

    ``smooth_pulse``: zero until ``start_time``, a quintic rise to ``amplitude`` over
    ``rise_time``, held for ``hold_time``, and a quintic return to zero: a pull-up that
    starts and ends in level flight. ``smooth_step``: the rise only, then held.

    Parameters
    ----------
    t_s : array_like
        Times in s.
    shape : {"smooth_pulse", "smooth_step"}
    amplitude : float
        Peak pitch rate in rad/s.
    rise_time, hold_time, start_time : float
        Durations in s.

    Examples
    --------
    >>> q = pitch_rate_command([0.0, 0.5, 1.0, 3.0], "smooth_pulse", 0.1, 0.5, 1.0, 0.0)
    >>> [round(float(x), 3) for x in q]
    [0.0, 0.1, 0.1, 0.0]
    """
    t = np.asarray(t_s, dtype=float)
    up = _smoothstep((t - start_time) / rise_time)
    if shape == "smooth_step":
        return amplitude * up
    if shape == "smooth_pulse":
        down = _smoothstep((t - start_time - rise_time - hold_time) / rise_time)
        return amplitude * (up - down)
    raise ValueError(f"command shape must be 'smooth_pulse' or 'smooth_step', got {shape!r}")


@dataclass(frozen=True)
class FinLoop:
    """Fin LQR: delta_f = -K x + N_r r.

    Attributes
    ----------
    K : ndarray (1, 2)
        State-feedback gain, rad per [rad, rad/s].
    N_r : float
        Reference feed-forward gain (rad of fin per rad/s of command).
    closed_loop_poles : ndarray
        Eigenvalues of A - B_f K (discrete).
    """

    K: np.ndarray
    N_r: float
    closed_loop_poles: np.ndarray


def design_fin_lqr(sysd: control.StateSpace, q_alpha: float, q_pitch_rate: float,
                   r_fin: float) -> FinLoop:
    """Discrete LQR on the fin input with a unit-DC-gain reference feed-forward.

    Minimises sum q_alpha alpha^2 + q_pitch_rate q^2 + r_fin delta_f^2 with ``control.dlqr``.

    Parameters
    ----------
    sysd : control.StateSpace
        The discretised vehicle, states [alpha (rad), q (rad/s)], inputs [delta_c, delta_f] (rad).
    q_alpha : float
        Weight on alpha^2 (1/rad^2).
    q_pitch_rate : float
        Weight on q^2 (s^2/rad^2).
    r_fin : float
        Weight on delta_f^2 (1/rad^2).

    Returns
    -------
    FinLoop
        The gain K, the feed-forward N_r (unit DC gain from r to q) and the closed-loop poles.
    """
    A, B, C = np.asarray(sysd.A), np.asarray(sysd.B), np.asarray(sysd.C)
    Bf = B[:, [1]]
    K, _, poles = control.dlqr(A, Bf, np.diag([q_alpha, q_pitch_rate]), np.array([[r_fin]]))
    K = np.asarray(K)
    Acl = A - Bf @ K
    dc = (C @ np.linalg.solve(np.eye(2) - Acl, Bf)).item()  # q_ss per unit feed-forward
    if abs(dc) < 1e-12:
        raise ValueError("fin loop has zero DC gain to q: no reference feed-forward possible")
    return FinLoop(K=K, N_r=1.0 / dc, closed_loop_poles=np.asarray(poles))


def closed_loop_matrices(A, B, C, fin: FinLoop):
    """(A_cl, B_r, B_u, C) of the fin-stabilised loop; inputs r and u = delta_c."""
    A, B = np.asarray(A), np.asarray(B)
    Bf, Bc = B[:, [1]], B[:, [0]]
    return A - Bf @ fin.K, (Bf * fin.N_r)[:, 0], Bc[:, 0], np.asarray(C)


def lifted_from_matrices(A_cl, B_r, B_u, C, r_full, l: int | None = None):
    """Lifted plant and free response of the loop for a command on samples 0..M.

    Returns
    -------
    plant : LiftedPlant
        N x N with N = M - l + 1, inputs u(0..N-1), outputs y(l..M).
    d : ndarray (N,)
        Response to r from zero initial state on samples l..M.
    l : int
        Relative degree of the u -> y path, eq. (36).
    """
    n_samples = len(r_full)
    h = markov_parameters(A_cl, B_u.reshape(-1, 1), C, 0.0, n_terms=n_samples)
    l = relative_degree(h) if l is None else l
    N = n_samples - l
    plant = LiftedPlant.from_markov(h, N, l)
    d = free_response(A_cl, B_r.reshape(-1, 1), C, np.zeros(A_cl.shape[0]),
                      np.asarray(r_full, dtype=float).reshape(-1, 1), N, l)
    return plant, np.asarray(d), l


@dataclass
class VehicleILC:
    """Everything about one vehicle ILC set-up (one variant, one design).

    Attributes
    ----------
    problem : ILCProblem
        e = r - d - H u on the learnable samples (true plant = nominal model here).
    t_full, r_full : ndarray
        Sample times (s) and command (rad/s) on k = 0..M.
    sysd : control.StateSpace
        ZOH vehicle model, inputs [delta_c, delta_f], output q.
    fin : FinLoop
    closed_loop : control.StateSpace
        Inputs [r, delta_c], outputs [q, delta_f]: for time-domain checks and plots.
    """

    vehicle: VehicleParams
    variant: str
    dt: float
    t_full: np.ndarray
    r_full: np.ndarray
    sysd: control.StateSpace
    fin: FinLoop
    closed_loop: control.StateSpace
    problem: ILCProblem
    settings: dict = field(default_factory=dict)

    @property
    def H(self) -> LiftedPlant:
        return self.problem.plant

    def simulate(self, u) -> dict:
        """Time-domain run of the loop with ILC input u (length N, zero-padded to M+1).

        Returns q (rad/s), delta_f and delta_c (rad) on k = 0..M, from
        ``control.forced_response`` (independent of the lifted model).
        """
        u = np.asarray(u, dtype=float)
        uc = np.zeros_like(self.r_full)
        uc[:u.size] = u
        res = control.forced_response(self.closed_loop, T=self.t_full,
                                      U=np.vstack([self.r_full, uc]))
        return {"t": self.t_full, "q": res.outputs[0], "delta_f": res.outputs[1], "delta_c": uc}


def _scenario_value(scenario: ScenarioParams, dotted: str):
    section, _, name = dotted.partition(".")
    return getattr(scenario, section)[name]


def build_vehicle_ilc(vehicle: VehicleParams, variant: str, scenario: ScenarioParams, *,
                      dt: float | None = None, horizon: float | None = None,
                      q_alpha: float | None = None, q_pitch_rate: float | None = None,
                      r_fin: float | None = None, matrices=None) -> VehicleILC:
    """Build the lifted ILC problem of the vehicle for one model variant.

    Parameters
    ----------
    vehicle : VehicleParams
    variant : {"paper", "consistent"}
    scenario : ScenarioParams
        Sample time, horizon, command and LQR weights; keyword arguments override them.
    matrices : tuple (A, B, C), optional
        Continuous matrices to use instead of the linearisation (e.g. a perturbed plant);
        the fin LQR is then still designed on the nominal model, as in a real uncertainty
        study where the controller does not know the true plant.
    """
    s = scenario.sampling
    dt = float(s["dt"] if dt is None else dt)
    horizon = float(s["horizon"] if horizon is None else horizon)
    lq = scenario.fin_lqr
    weights = (lq["q_alpha"] if q_alpha is None else q_alpha,
               lq["q_pitch_rate"] if q_pitch_rate is None else q_pitch_rate,
               lq["r_fin"] if r_fin is None else r_fin)
    M = int(round(horizon / dt))
    if not np.isclose(M * dt, horizon, rtol=1e-9, atol=0.0):
        raise ValueError(f"horizon {horizon} s is not a whole number of samples of dt = {dt} s "
                         f"({horizon / dt:.6g} samples)")
    if M < 4:
        raise ValueError(f"horizon {horizon} s with dt {dt} s gives {M} samples; need at least 4")
    overrides = {key: value for key, value in (("sampling.dt", dt), ("sampling.horizon", horizon),
                                                ("fin_lqr.q_alpha", q_alpha),
                                                ("fin_lqr.q_pitch_rate", q_pitch_rate),
                                                ("fin_lqr.r_fin", r_fin))
                 if value is not None and value != _scenario_value(scenario, key)}
    if overrides:  # the same ranges and sampling checks as the file (not the command's fit)
        override_scenario(scenario, overrides, "build_vehicle_ilc arguments " + ", ".join(
            f"{k.split('.')[1]}={v!r}" for k, v in overrides.items()), command="ignore")
    t_full = np.arange(M + 1) * dt
    c = scenario.command
    r_full = pitch_rate_command(t_full, c["shape"], c["amplitude"], c["rise_time"],
                                c["hold_time"], c["start_time"])
    lin = linearize(vehicle, variant, trim(vehicle))
    sysd_nominal = discretize(lin, dt)
    fin = design_fin_lqr(sysd_nominal, *weights)
    if matrices is not None:
        A, B, C = (np.asarray(m, dtype=float) for m in matrices)
        sysd = control.c2d(control.ss(A, B, C, np.zeros((1, 2))), dt, method="zoh")
    else:
        sysd = sysd_nominal
    A_cl, B_r, B_u, C = closed_loop_matrices(sysd.A, sysd.B, sysd.C, fin)
    plant, d, l = lifted_from_matrices(A_cl, B_r, B_u, C, r_full)
    N = plant.N
    problem = ILCProblem(plant=plant, r=r_full[l:l + N], d=d, l=l, dt=dt, t=t_full[l:l + N])
    closed_loop = control.ss(A_cl, np.column_stack([B_r, B_u]),
                             np.vstack([C, -fin.K]),
                             np.array([[0.0, 0.0], [fin.N_r, 0.0]]), dt)
    return VehicleILC(vehicle=vehicle, variant=variant, dt=dt, t_full=t_full, r_full=r_full,
                      sysd=sysd, fin=fin, closed_loop=closed_loop, problem=problem,
                      settings={"dt": dt, "horizon": horizon, "q_alpha": weights[0],
                                "q_pitch_rate": weights[1], "r_fin": weights[2], "M": M,
                                "N": N, "l": l})


def definiteness(H) -> dict:
    """Sign-definiteness of H + H^T (the condition for POILC zero convergence, Section 3).

    Returns the extreme eigenvalues, the counts of positive and negative eigenvalues and a
    verdict: "negative definite", "positive definite" or "indefinite". H's own eigenvalues
    all equal its diagonal h_l (it is lower triangular), so only H + H^T can be indefinite.

    Parameters
    ----------
    H : LiftedPlant or array_like, shape (N, N)
        The lifted plant.

    Returns
    -------
    dict
        ``eig_min``, ``eig_max``, ``n_positive``, ``n_negative`` (eigenvalues of H + H^T
        beyond 1e-12 of the largest modulus) and ``verdict``.
    """
    H = H.dense() if isinstance(H, LiftedPlant) else np.asarray(H)
    ev = np.linalg.eigvalsh(H + H.T)
    scale = max(np.max(np.abs(ev)), 1e-300)
    tol = 1e-12 * scale
    n_pos, n_neg = int(np.sum(ev > tol)), int(np.sum(ev < -tol))
    if n_pos and n_neg:
        verdict = "indefinite"
    elif n_neg == ev.size:
        verdict = "negative definite"
    elif n_pos == ev.size:
        verdict = "positive definite"
    else:
        verdict = "semi-definite"
    return {"eig_min": float(ev[0]), "eig_max": float(ev[-1]), "n_positive": n_pos,
            "n_negative": n_neg, "verdict": verdict, "eigenvalues": ev}


def definiteness_map(vehicle: VehicleParams, scenario: ScenarioParams, variants,
                     q_pitch_rate_values, dt_values, horizon: float | None = None) -> pd.DataFrame:
    """Definiteness of H + H^T over the fin LQR weight on q and the sample time.

    One row per (variant, q_pitch_rate, dt) with eig_min, eig_max, the count of positive
    eigenvalues and the verdict; q_alpha and r_fin stay at the scenario's values.
    """
    rows = []
    for variant in variants:
        for qq in q_pitch_rate_values:
            for dt in dt_values:
                setup = build_vehicle_ilc(vehicle, variant, scenario, dt=dt, horizon=horizon,
                                          q_pitch_rate=qq)
                dfn = definiteness(setup.H)
                rows.append({"variant": variant, "q_pitch_rate": qq, "dt_s": dt,
                             "N": setup.H.N, "eig_min": dfn["eig_min"], "eig_max": dfn["eig_max"],
                             "n_positive": dfn["n_positive"], "verdict": dfn["verdict"]})
    return pd.DataFrame(rows)


def reference_step_response(setup: VehicleILC) -> dict:
    """Response of the fin LQR loop (no ILC) to a unit step of the command r (rad/s).

    An initial move of q against the command (``undershoot`` > 0) is the signature of a
    non-minimum-phase zero in the loop.
    """
    t = setup.t_full
    res = control.forced_response(setup.closed_loop, T=t,
                                  U=np.vstack([np.ones_like(t), np.zeros_like(t)]))
    q = np.asarray(res.outputs[0])
    return {"t": t, "q": q, "undershoot": float(max(0.0, -q.min())), "final": float(q[-1])}


def trial_signals(setup: VehicleILC, U) -> dict:
    """State and input histories of the loop for a batch of ILC inputs (time-domain recursion).

    Runs x(k+1) = A x(k) + B_c delta_c(k) + B_f delta_f(k), delta_f(k) = -K x(k) + N_r r(k),
    from x(0) = 0 on k = 0..M with the setup's own (possibly perturbed) ZOH matrices; this
    is independent of the lifted model.

    Parameters
    ----------
    setup : VehicleILC
    U : array_like, shape (n_trials, N) or (N,)
        ILC inputs u_j = delta_c on k = 0..N-1 (zero afterwards), rad.

    Returns
    -------
    dict
        ``alpha`` (rad), ``q`` (rad/s), ``delta_f``, ``delta_c`` (rad), each (n_trials, M+1).
    """
    U = np.atleast_2d(np.asarray(U, dtype=float))
    n, n_samples = U.shape[0], setup.r_full.size
    A, B = np.asarray(setup.sysd.A), np.asarray(setup.sysd.B)
    K = np.asarray(setup.fin.K)[0]
    dc = np.zeros((n, n_samples))
    dc[:, :U.shape[1]] = U
    x = np.zeros((n, 2))
    alpha, q, df = (np.empty((n, n_samples)) for _ in range(3))
    for k in range(n_samples):
        alpha[:, k], q[:, k] = x[:, 0], x[:, 1]
        df[:, k] = -(x @ K) + setup.fin.N_r * setup.r_full[k]
        x = x @ A.T + np.outer(dc[:, k], B[:, 0]) + np.outer(df[:, k], B[:, 1])
    return {"alpha": alpha, "q": q, "delta_f": df, "delta_c": dc}


def trial_peaks(setup: VehicleILC, U, small_angle_bound: float) -> pd.DataFrame:
    """Peak |alpha|, |q|, |delta_f|, |delta_c| of each trial, and whether it is inside the bound.

    Parameters
    ----------
    setup : VehicleILC
    U : array_like, shape (n_trials, N)
        The inputs of trials 0, 1, ... (e.g. ``TrialResult.u``).
    small_angle_bound : float
        rad; ``[validity].small_angle_bound`` of the scenario file. A trial is inside when
        |alpha|, |delta_f| and |delta_c| all stay at or below it (q is reported, not bounded).

    Returns
    -------
    DataFrame
        trial, alpha_max_rad, q_max_rad_s, delta_f_max_rad, delta_c_max_rad, inside_bound.

    Examples
    --------
    >>> from supercav.vehicle.params import load_scenario, load_vehicle
    >>> sc = load_scenario("data/scenarios/default.toml")
    >>> s = build_vehicle_ilc(load_vehicle(sc.vehicle_path(".")), "paper", sc)
    >>> bool(trial_peaks(s, np.zeros((1, s.H.N)), 0.1)["inside_bound"].iloc[0])
    True
    """
    sig = trial_signals(setup, U)
    peaks = {col: np.max(np.abs(sig[key]), axis=1) for col, key in
             zip(PEAK_COLUMNS, ("alpha", "q", "delta_f", "delta_c"))}
    df = pd.DataFrame({"trial": np.arange(len(peaks["alpha_max_rad"])), **peaks})
    df["inside_bound"] = ((df["alpha_max_rad"] <= small_angle_bound) & (df["delta_f_max_rad"] <= small_angle_bound)
                          & (df["delta_c_max_rad"] <= small_angle_bound))
    return df
