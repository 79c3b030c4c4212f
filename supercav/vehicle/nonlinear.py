"""The ILC on the nonlinear vehicle: a sampled-data closed loop as the true trial plant.

The loop of :mod:`supercav.vehicle.scenario`, but with the nonlinear model of Section 2
(:func:`supercav.vehicle.model.state_derivative`, eqs. (5)-(22)) in place of its linearisation:

* between samples the state ``x = [alpha, q]`` is integrated with the inputs held (ZOH) by a
  fixed-step RK4 with ``substeps`` steps per sample, vectorised over a batch of independent
  runs (noise seeds, initial conditions) in numpy;
* the fin LQR acts on the sampled deviation from trim,
  ``delta_f(k) = delta_f,trim - K (x(k) - x_trim) + N_r r(k)``;
* the cavitator gets ``delta_c(k) = delta_c,trim + u_j(k)``, optionally limited in magnitude
  and rate (saturation in the plant);
* the measured pitch rate may carry Gaussian noise (a fresh draw each experiment), and the
  initial state may be drawn per experiment about trim.

K, N_r and the command are those of the linear scenario of the variant
(:func:`supercav.vehicle.scenario.build_vehicle_ilc`). For the ``consistent`` variant the lifted model
is the Jacobian of this loop at trim; the ``paper`` variant's eqs. (27)-(28) are not the
Jacobian of this plant, so ILC runs of that variant here are a model-mismatch study.

:class:`NonlinearLoopPlant` implements :class:`supercav.ilc.trials.TrialPlant`, so
:func:`supercav.ilc.trials.run_trials` runs the ILC algorithms on it unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from supercav.ilc.lifted import LiftedPlant, lifted_matrix_ltv
from supercav.vehicle.model import TrimPoint, jacobian_consistent, linearize_paper, state_derivative, trim
from supercav.vehicle.scenario import VehicleILC

__all__ = [
    "InputLimits", "rhs_coefficients", "rhs_held", "simulate_loop", "NonlinearLoopPlant",
    "ltv_lifted_model", "LTVRelinearization", "reference_solve_ivp", "DEFAULT_SUBSTEPS",
]

#: RK4 steps per sample interval (dt = 0.01 s: q within 3e-9 rad/s of solve_ivp at rtol 1e-10).
DEFAULT_SUBSTEPS = 4

#: Batches of at least this many runs use the numpy loop (one pass for all runs); smaller ones
#: loop over runs on Python floats (numpy's per-call overhead dominates for few runs).
VECTORISE_FROM = 8


@dataclass(frozen=True)
class InputLimits:
    """Cavitator deflection and rate limits applied in the plant (saturation).

    Attributes
    ----------
    delta_c_max : float
        |delta_c| <= delta_c_max, rad (absolute deflection).
    rate_max : float
        |delta_c(k) - delta_c(k-1)| <= rate_max dt, rad/s (``inf``: no rate limit).
    """

    delta_c_max: float = np.inf
    rate_max: float = np.inf

    def __post_init__(self):
        for name in ("delta_c_max", "rate_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not np.isscalar(value) or np.isnan(value) or not value > 0:
                raise ValueError(f"{name} must be a number > 0 (inf: no limit), got {value!r}")


# --------------------------------------------------------------------------------------
# the right-hand side, in a form that is cheap on batches
# --------------------------------------------------------------------------------------
def rhs_coefficients(v) -> dict:
    """Constants of eqs. (5)-(8), (19)-(22) for :func:`rhs_held` (SI units).

    With alpha_c = alpha + delta_c - l_c q / u (eq. 22), eqs. (19)-(21) expand to the
    polynomial ``F_cz = qbar A_c [k1 delta_c - (k2 - k3) delta_c alpha_c^2 + (k3 - k1) alpha_c
    + k2 alpha_c^3]`` and eq. (7) to ``F_fz = -rho c_La S_fin u^2 (delta_f + alpha) + rho c_La
    S_fin x_fin u q``. A test checks :func:`rhs_held` against
    :func:`supercav.vehicle.model.state_derivative` to rounding.
    """
    qa = v.dynamic_pressure * v.cavitator_area
    ka = v.fin_lift_term
    u = v.speed
    return {
        "lc_over_u": v.cavitator_arm / u,
        "c1": qa * (v.k3 - v.k1),          # alpha_c
        "c3": qa * v.k2,                   # alpha_c^3
        "c0_per_dc": qa * v.k1,            # delta_c
        "c2_per_dc": -qa * (v.k2 - v.k3),  # delta_c alpha_c^2
        "fa": -ka * u ** 2,                # F_fz per alpha and per delta_f
        "fq": ka * v.fin_position * u,     # F_fz per q
        "inv_mu": 1.0 / (v.mass * u),
        "mc": -v.cavitator_arm / v.pitch_inertia,  # M_cy / I_yy per F_cz, eq. (17)
        "mf": -v.fin_position / v.pitch_inertia,   # M_fy / I_yy per F_fz, eq. (16)
    }


def rhs_held(c: dict, alpha, q, delta_c, delta_f):
    """``[alpha_dot, q_dot]`` (rad/s, rad/s^2) of eqs. (5)-(6) for arrays of states and inputs.

    Parameters
    ----------
    c : dict
        :func:`rhs_coefficients` of the vehicle.
    alpha, q, delta_c, delta_f : float or ndarray
        States (rad, rad/s) and held deflections (rad), broadcast together.

    Returns
    -------
    alpha_dot, q_dot
        Same shapes as the broadcast inputs.
    """
    held = _held_terms(c, delta_c, delta_f)
    return _f(c, alpha, q, *held)


def _held_terms(c, delta_c, delta_f):
    return delta_c, c["c0_per_dc"] * delta_c, c["c2_per_dc"] * delta_c, c["fa"] * delta_f


def _f(c, alpha, q, dc, p0, p2, f0):
    """Horner evaluation of eqs. (5)-(6); dc, p0, p2, f0 are the held-input terms."""
    ac = alpha + dc - c["lc_over_u"] * q                      # eq. (22)
    fc = p0 + ac * (c["c1"] + ac * (p2 + c["c3"] * ac))       # eqs. (19)-(21)
    ff = f0 + c["fa"] * alpha + c["fq"] * q                   # eq. (7) with w = u alpha
    return (fc + ff) * c["inv_mu"] + q, c["mc"] * fc + c["mf"] * ff  # eqs. (5), (6)


def _rk4_hold(c, alpha, q, held, h, substeps):
    """``substeps`` classical RK4 steps of size ``h`` with the inputs held (zero-order hold)."""
    h2, h6 = 0.5 * h, h / 6.0
    for _ in range(substeps):
        a1, q1 = _f(c, alpha, q, *held)
        a2, q2 = _f(c, alpha + h2 * a1, q + h2 * q1, *held)
        a3, q3 = _f(c, alpha + h2 * a2, q + h2 * q2, *held)
        a4, q4 = _f(c, alpha + h * a3, q + h * q3, *held)
        alpha = alpha + h6 * (a1 + 2.0 * (a2 + a3) + a4)
        q = q + h6 * (q1 + 2.0 * (q2 + q3) + q4)
    return alpha, q


# --------------------------------------------------------------------------------------
# the sampled-data loop
# --------------------------------------------------------------------------------------
def simulate_loop(setup: VehicleILC, U, x0=None, *, substeps: int = DEFAULT_SUBSTEPS,
                  limits: InputLimits | None = None, alpha_bound: float = np.inf,
                  trim_point: TrimPoint | None = None, force_vectorised: bool = False) -> dict:
    """Simulate the nonlinear sampled-data loop for a batch of ILC inputs.

    Parameters
    ----------
    setup : VehicleILC
        Linear scenario of the variant: command, sample time, fin LQR (K, N_r), l, N.
    U : array_like, shape (B, N) or (N,)
        ILC inputs u_j (rad), added to the trim cavitator deflection on samples 0..N-1
        (zero on later samples when l > 1).
    x0 : array_like, shape (B, 2) or (2,), optional
        Absolute initial states [alpha (rad), q (rad/s)]; default the trim state.
    substeps : int
        RK4 steps per sample interval.
    limits : InputLimits, optional
        Cavitator magnitude/rate saturation (rate first, then magnitude).
    alpha_bound : float
        The model's domain: |alpha| <= alpha_bound (rad).
    trim_point : TrimPoint, optional
        Default: the trim at zero deflections (as in the linear scenario).
    force_vectorised : bool
        Use the numpy batch loop also for B = 1 (a single run otherwise takes a loop on
        Python floats with the same arithmetic, several times faster for one run).

    Returns
    -------
    dict
        ``x`` (B, M+1, 2) sampled states; ``delta_c``, ``delta_f`` (B, M) absolute deflections
        applied on each interval; ``delta_c_requested`` (B, M); ``saturated`` (B, M) bool;
        ``exit_sample`` (B,) first sample outside the domain (-1: none) and ``exit_reason``
        (list of str or None). States after an exit are NaN.
    """
    substeps = int(substeps)
    if substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    v = setup.vehicle
    tp = trim(v) if trim_point is None else trim_point
    M = setup.r_full.size - 1
    N = setup.problem.N
    U = np.atleast_2d(np.asarray(U, dtype=float))
    if U.shape[1] != N:
        raise ValueError(f"U must have shape (B, {N}), got {U.shape}")
    B = U.shape[0]
    x0 = np.broadcast_to(tp.x if x0 is None else np.asarray(x0, dtype=float), (B, 2))
    dt = setup.dt
    h = dt / substeps
    c = rhs_coefficients(v)
    K = np.asarray(setup.fin.K, dtype=float).reshape(2)
    Nr = float(setup.fin.N_r)
    r = setup.r_full
    u_full = np.zeros((B, M))
    u_full[:, :min(N, M)] = U[:, :min(N, M)]
    requested = tp.delta_c + u_full
    lim = limits or InputLimits()
    applied = np.empty_like(requested)
    delta_f = np.empty((B, M))
    X = np.empty((B, M + 1, 2))
    alpha = x0[:, 0].copy()
    q = x0[:, 1].copy()
    X[:, 0, 0], X[:, 0, 1] = alpha, q
    prev = np.full(B, tp.delta_c)
    exit_sample = np.full(B, -1)
    reasons: list = [None] * B
    bound = float(alpha_bound)
    if B < VECTORISE_FROM and not force_vectorised:  # few runs: Python floats beat numpy's per-call cost
        for b in range(B):
            one_exit, one_reason = np.full(1, -1), [None]
            _loop_one(c, K, Nr, r, tp, requested[b], lim, dt, h, substeps, bound, X[b],
                      applied[b], delta_f[b], one_exit, one_reason)
            exit_sample[b], reasons[b] = one_exit[0], one_reason[0]
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(M):
                dc = requested[:, k]
                if np.isfinite(lim.rate_max):
                    step = lim.rate_max * dt
                    dc = np.clip(dc, prev - step, prev + step)
                if np.isfinite(lim.delta_c_max):
                    dc = np.clip(dc, -lim.delta_c_max, lim.delta_c_max)
                applied[:, k] = dc
                prev = dc
                df = tp.delta_f - K[0] * (alpha - tp.alpha) - K[1] * (q - tp.q) + Nr * r[k]
                delta_f[:, k] = df
                alpha, q = _rk4_hold(c, alpha, q, _held_terms(c, dc, df), h, substeps)
                X[:, k + 1, 0], X[:, k + 1, 1] = alpha, q
                bad = ~(np.abs(alpha) <= bound) | ~np.isfinite(q)
                if bad.any():
                    for b in np.nonzero(bad & (exit_sample < 0))[0]:
                        exit_sample[b] = k + 1
                        a_b, q_b = alpha[b], q[b]
                        reasons[b] = (f"|alpha| = {abs(a_b):.3g} rad > alpha_bound = {bound:.3g} rad "
                                      f"at t = {(k + 1) * dt:.3f} s" if np.isfinite(a_b) and np.isfinite(q_b)
                                      else f"non-finite state (alpha, q) = ({a_b:.3g}, {q_b:.3g}) at "
                                           f"t = {(k + 1) * dt:.3f} s")
                    alpha = np.where(bad, tp.alpha, alpha)  # keep the arithmetic finite; masked below
                    q = np.where(bad, tp.q, q)
    for b in np.nonzero(exit_sample >= 0)[0]:
        X[b, exit_sample[b]:, :] = np.nan
        delta_f[b, exit_sample[b]:] = np.nan
    sat = ~np.isclose(applied, requested, rtol=0.0, atol=1e-15)
    return {"x": X, "delta_c": applied, "delta_f": delta_f, "delta_c_requested": requested,
            "saturated": sat, "exit_sample": exit_sample, "exit_reason": reasons,
            "trim": tp, "t": setup.t_full}


def _loop_one(c, K, Nr, r, tp, requested, lim, dt, h, substeps, bound, X, applied, delta_f,
              exit_sample, reasons) -> None:
    """:func:`simulate_loop` for one run on Python floats (same steps, same order)."""
    alpha, q = float(X[0, 0]), float(X[0, 1])
    prev = float(tp.delta_c)
    K0, K1 = float(K[0]), float(K[1])
    step = lim.rate_max * dt
    dmax = lim.delta_c_max
    M = requested.size
    xs = [(alpha, q)]
    dcs, dfs = [], []
    req = requested.tolist()
    rr = r.tolist()
    exit_k = -1
    for k in range(M):
        dc = req[k]
        if dc > prev + step:
            dc = prev + step
        elif dc < prev - step:
            dc = prev - step
        if dc > dmax:
            dc = dmax
        elif dc < -dmax:
            dc = -dmax
        prev = dc
        df = tp.delta_f - K0 * (alpha - tp.alpha) - K1 * (q - tp.q) + Nr * rr[k]
        dcs.append(dc)
        dfs.append(df)
        try:
            alpha, q = _rk4_hold(c, alpha, q, _held_terms(c, dc, df), h, substeps)
        except OverflowError:
            alpha = q = float("nan")
        xs.append((alpha, q))
        if not (abs(alpha) <= bound) or not math.isfinite(q):
            exit_k = k + 1
            reasons[0] = (f"|alpha| = {abs(alpha):.3g} rad > alpha_bound = {bound:.3g} rad "
                          f"at t = {(k + 1) * dt:.3f} s" if math.isfinite(alpha) and math.isfinite(q)
                          else f"non-finite state (alpha, q) = ({alpha:.3g}, {q:.3g}) at "
                               f"t = {(k + 1) * dt:.3f} s")
            alpha, q = tp.alpha, tp.q  # continue from trim; the rest is masked as NaN
            break
    n = len(xs)
    X[:n] = xs
    applied[:len(dcs)] = dcs
    delta_f[:len(dfs)] = dfs
    if exit_k >= 0:
        exit_sample[0] = exit_k
        applied[len(dcs):] = requested[len(dcs):]
        delta_f[len(dfs):] = np.nan
        X[n:] = np.nan


def reference_solve_ivp(setup: VehicleILC, u, x0=None, rtol: float = 1e-10, atol: float = 1e-13,
                        trim_point: TrimPoint | None = None) -> np.ndarray:
    """The same loop integrated interval by interval with ``scipy.integrate.solve_ivp``.

    Independent of :func:`simulate_loop`'s RK4 and of :func:`rhs_held`: it calls
    :func:`supercav.vehicle.model.state_derivative` (DOP853). Returns the sampled states (M+1, 2).
    """
    from scipy.integrate import solve_ivp

    v = setup.vehicle
    tp = trim(v) if trim_point is None else trim_point
    M = setup.r_full.size - 1
    N = setup.problem.N
    u_full = np.zeros(M)
    u_full[:min(N, M)] = np.asarray(u, dtype=float)[:min(N, M)]
    K = np.asarray(setup.fin.K, dtype=float).reshape(2)
    x = np.array(tp.x if x0 is None else x0, dtype=float)
    X = np.empty((M + 1, 2))
    X[0] = x
    for k in range(M):
        dc = tp.delta_c + u_full[k]
        df = tp.delta_f - K @ (x - tp.x) + setup.fin.N_r * setup.r_full[k]
        sol = solve_ivp(lambda t, z: state_derivative(v, z, (dc, df)), (0.0, setup.dt), x,
                        method="DOP853", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        X[k + 1] = x
    return X


# --------------------------------------------------------------------------------------
# the true plant for run_trials
# --------------------------------------------------------------------------------------
class NonlinearLoopPlant:
    """The nonlinear sampled-data loop as a :class:`supercav.ilc.trials.TrialPlant`.

    ``error(u)`` runs one experiment: the loop from x_0 (trim, plus a fresh draw of the
    initial-condition error), input u, and returns ``e = r - q_measured`` on the learnable
    samples l..l+N-1, with q_measured the sampled q plus fresh Gaussian noise. Batch member
    ``m`` (one independent run of :func:`supercav.ilc.trials.run_trials_batch`) draws from its own
    generator ``numpy.random.default_rng([seed, m])``; each member may have its own noise
    level. The fin loop uses the true state (the noise is on the ILC's measurement).

    Parameters
    ----------
    setup : VehicleILC
        The linear scenario of the variant (command, dt, K, N_r, l, N, nominal lifted model).
    noise_sigma : float or sequence of float
        Standard deviation of the noise on the measured q, rad/s (one per member or shared).
    x0_sigma : array_like, shape (2,) or (B, 2)
        Standard deviations (sigma_alpha rad, sigma_q rad/s) of the initial-state error about
        trim, drawn per experiment; one pair, or one per member.
    limits : InputLimits, optional
    alpha_bound : float
        |alpha| bound of the model's domain (rad); beyond it the trial has diverged.
    seed : int
        Base seed of the members' generators.
    keys : sequence of sequence of int, optional
        Seed key of each member's generator instead of ``[seed, member]`` (so that a run's
        draws do not depend on the batch it is part of).
    substeps : int
        RK4 steps per sample.
    record : bool
        Keep the trajectories of the last call (``last_info[i]["trajectory"]``).

    Attributes
    ----------
    N, l : int
    nominal_model : LiftedPlant
        The lifted LTI model at trim of the variant (model (a)).
    last_info : list of dict
        Per row of the last call: ``u_peak_rad`` (max |delta_c| applied, rad, absolute),
        ``saturated_fraction``, ``divergence`` (None or the reason) and, when ``record``,
        ``trajectory``.
    n_experiments : int
        Experiments (rows) simulated so far.
    """

    def __init__(self, setup: VehicleILC, *, noise_sigma=0.0, x0_sigma=(0.0, 0.0),
                 limits: InputLimits | None = None, alpha_bound: float = np.inf, seed: int = 0,
                 substeps: int = DEFAULT_SUBSTEPS, record: bool = True, keys=None):
        self.setup = setup
        self.N = setup.problem.N
        self.l = setup.problem.l
        self.nominal_model = setup.problem.plant
        sig = np.atleast_1d(np.asarray(noise_sigma, dtype=float))
        if sig.ndim != 1 or not np.all(np.isfinite(sig)) or np.any(sig < 0):
            raise ValueError(f"noise_sigma must be finite and >= 0, got {noise_sigma!r}")
        self.noise_sigma = sig
        xs = np.atleast_2d(np.asarray(x0_sigma, dtype=float))
        if xs.ndim != 2 or xs.shape[1] != 2 or not np.all(np.isfinite(xs)) or np.any(xs < 0):
            raise ValueError(f"x0_sigma must be pairs of finite numbers >= 0 (sigma_alpha, "
                             f"sigma_q), one pair or one per member, got {x0_sigma!r}")
        self.x0_sigma = xs
        if keys is not None:
            keys = [tuple(int(k) for k in np.atleast_1d(key)) for key in keys]
        self.keys = keys
        if not (isinstance(alpha_bound, (int, float)) and alpha_bound > 0):
            raise ValueError(f"alpha_bound must be a number > 0, got {alpha_bound!r}")
        self.alpha_bound = float(alpha_bound)
        self.limits = limits
        self.seed = int(seed)
        self.substeps = int(substeps)
        self.record = bool(record)
        self.trim = trim(setup.vehicle)
        self._rngs: dict[int, np.random.Generator] = {}
        self.last_info: list[dict] = []
        self.n_experiments = 0

    def _rng(self, member: int) -> np.random.Generator:
        if member not in self._rngs:
            key = [self.seed, member] if self.keys is None else list(self.keys[member])
            self._rngs[member] = np.random.default_rng(key)
        return self._rngs[member]

    def _x0_sigma(self, member: int) -> np.ndarray:
        if self.x0_sigma.shape[0] == 1:
            return self.x0_sigma[0]
        return self.x0_sigma[member]

    def _sigma(self, member: int) -> float:
        if self.noise_sigma.size == 1:
            return float(self.noise_sigma[0])
        if not 0 <= member < self.noise_sigma.size:
            raise ValueError(f"member {member} has no noise level (noise_sigma has "
                             f"{self.noise_sigma.size} entries)")
        return float(self.noise_sigma[member])

    def error(self, u) -> np.ndarray:
        """Error of one experiment (member 0)."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.N,):
            raise ValueError(f"u must have shape ({self.N},), got {u.shape}")
        return self.error_batch(u[None, :], [0])[0]

    def error_batch(self, U, members=None) -> np.ndarray:
        """Errors of one experiment per row of U (shape (B, N)), row i of member members[i]."""
        U = np.asarray(U, dtype=float)
        if U.ndim != 2 or U.shape[1] != self.N:
            raise ValueError(f"U must have shape (B, {self.N}), got {U.shape}")
        B = U.shape[0]
        members = list(range(B)) if members is None else [int(m) for m in members]
        if len(members) != B:
            raise ValueError(f"members must have {B} entries, got {len(members)}")
        x0 = np.tile(self.trim.x, (B, 1))
        noise_draws = []
        for i, m in enumerate(members):  # draws in a fixed order: x0 first, then the noise
            rng = self._rng(m)
            xs = self._x0_sigma(m)
            if np.any(xs > 0):
                x0[i] += xs * rng.standard_normal(2)
            sigma = self._sigma(m)
            noise_draws.append(sigma * rng.standard_normal(self.N) if sigma > 0 else None)
        sim = simulate_loop(self.setup, U, x0, substeps=self.substeps, limits=self.limits,
                            alpha_bound=self.alpha_bound, trim_point=self.trim)
        l, N = self.l, self.N
        q = sim["x"][:, l:l + N, 1]
        q_meas = q.copy()
        for i, noise in enumerate(noise_draws):
            if noise is not None:
                q_meas[i] += noise
        E = self.setup.r_full[l:l + N][None, :] - q_meas
        self.n_experiments += B
        info = []
        for i in range(B):
            row = {
                "u_peak_rad": float(np.max(np.abs(sim["delta_c"][i]))),
                "saturated_fraction": float(np.mean(sim["saturated"][i])),
                "divergence": sim["exit_reason"][i],
            }
            if self.record:
                row["trajectory"] = {"x": sim["x"][i], "delta_c": sim["delta_c"][i],
                                     "delta_f": sim["delta_f"][i], "q_measured": q_meas[i],
                                     "x0": x0[i].copy()}
            info.append(row)
        self.last_info = info
        return E


# --------------------------------------------------------------------------------------
# model (b): LTV lifted model along a trajectory
# --------------------------------------------------------------------------------------
def ltv_lifted_model(setup: VehicleILC, trajectory: dict, variant: str | None = None) -> LiftedPlant:
    """Lifted LTV model of the loop re-linearised along a sampled trajectory.

    On each interval k the continuous linearisation at (x(k), delta_c(k), delta_f(k)) of the
    variant (``consistent``: the Jacobian, ``paper``: eqs. (27)-(28) evaluated there) is
    discretised with ZOH (the matrix exponential of [[A, B], [0, 0]] dt), closed with the
    fin LQR, A_cl,k = A_d,k - B_f,k K, and lifted with :func:`lifted_matrix_ltv`.

    Parameters
    ----------
    setup : VehicleILC
    trajectory : dict
        ``x`` (M+1, 2), ``delta_c``, ``delta_f`` (M,) as in :func:`simulate_loop`.
    variant : {"consistent", "paper"}, optional
        Default: the setup's.

    Returns
    -------
    LiftedPlant
        Dense N x N, relative degree l of the setup.
    """
    variant = setup.variant if variant is None else variant
    v = setup.vehicle
    X = np.asarray(trajectory["x"], dtype=float)
    dcs = np.asarray(trajectory["delta_c"], dtype=float)
    dfs = np.asarray(trajectory["delta_f"], dtype=float)
    M = dcs.size
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(dcs)) and np.all(np.isfinite(dfs))):
        raise ValueError("the trajectory is not finite (a diverged trial cannot be linearised about)")
    blocks = np.zeros((M, 4, 4))
    for k in range(M):
        tp = TrimPoint(alpha=X[k, 0], q=X[k, 1], delta_c=dcs[k], delta_f=dfs[k])
        A, Bm = jacobian_consistent(v, tp) if variant == "consistent" else linearize_paper(v, tp)
        blocks[k, :2, :2] = A * setup.dt
        blocks[k, :2, 2:] = Bm * setup.dt
    Phi = scipy.linalg.expm(blocks)  # eq. (24) under ZOH, per interval
    Ad, Bd = Phi[:, :2, :2], Phi[:, :2, 2:]
    K = np.asarray(setup.fin.K, dtype=float).reshape(1, 2)
    A_cl = Ad - Bd[:, :, [1]] @ K
    B_u = Bd[:, :, 0]
    C = np.tile([0.0, 1.0], (M + 1, 1))
    H = lifted_matrix_ltv(A_cl, B_u, C, l=setup.problem.l, N=setup.problem.N)
    return LiftedPlant.from_dense(H, l=setup.problem.l)


class LTVRelinearization:
    """``model_update`` for :func:`supercav.ilc.trials.run_trials`: re-linearise every k trials.

    After trial j with ``j % every == 0`` the model becomes :func:`ltv_lifted_model` along
    that trial's recorded trajectory (the nominal, noise-free state; the plant must have
    ``record=True``).

    Parameters
    ----------
    setup : VehicleILC
    every : int
        Re-linearisation interval in trials (>= 1).
    """

    def __init__(self, setup: VehicleILC, every: int = 1):
        if isinstance(every, bool) or int(every) != every or every < 1:
            raise ValueError(f"relinearize_every must be an integer >= 1, got {every!r}")
        self.setup = setup
        self.every = int(every)
        self.n_relinearizations = 0

    def __call__(self, j: int, plant_info: dict):
        if j % self.every != 0 or "trajectory" not in plant_info or plant_info.get("divergence"):
            return None
        self.n_relinearizations += 1
        return ltv_lifted_model(self.setup, plant_info["trajectory"])


# --------------------------------------------------------------------------------------
# yaw channel
# --------------------------------------------------------------------------------------
#: Sign map from the yaw plane (beta, r; delta_c,yaw, delta_r) to the pitch plane.
#: A roll of +90 deg about x maps y to z and z to -y, so for an axisymmetric vehicle without
#: gravity a yaw motion (v, r) is the pitch motion (w, q) = (v, -r): alpha = beta, q = -r,
#: and deflections about z are minus deflections about y.
YAW_STATE_MAP = np.diag([1.0, -1.0])
YAW_INPUT_MAP = -np.eye(2)


def yaw_state_derivative(v, x_yaw, u_yaw):
    """Right-hand side of the yaw-plane model [beta_dot, r_dot] from the pitch-plane one.

    ``f_yaw(x, u) = S f_pitch(S x, -u)`` with ``S = diag(1, -1)`` (gravity neglected,
    axisymmetric body); accepts complex arguments.
    """
    S = YAW_STATE_MAP
    return S @ state_derivative(v, S @ np.asarray(x_yaw), YAW_INPUT_MAP @ np.asarray(u_yaw))


def yaw_lifted_plant(setup: VehicleILC) -> tuple[LiftedPlant, np.ndarray]:
    """Lifted plant of the yaw channel (cavitator yaw deflection -> yaw rate r).

    Built independently of the pitch set-up's matrices: the yaw model's Jacobian at trim by
    complex-step differentiation of :func:`yaw_state_derivative`, ZOH, a rudder LQR designed
    with ``control.dlqr`` on it with the scenario's weights, and the Markov parameters.
    Only the ``consistent`` variant (the Jacobian of the nonlinear model) has a yaw form.

    Returns
    -------
    H_yaw : LiftedPlant
    K_yaw : ndarray (1, 2)
        Rudder gain on [beta, r].
    """
    import control

    from supercav.vehicle.scenario import closed_loop_matrices, design_fin_lqr, lifted_from_matrices

    v = setup.vehicle
    tp = trim(v)
    z0 = np.array([tp.alpha, -tp.q, -tp.delta_c, -tp.delta_f], dtype=complex)
    J = np.empty((2, 4))
    for k in range(4):  # complex step, h = 1e-30
        z = z0.copy()
        z[k] += 1e-30j
        J[:, k] = yaw_state_derivative(v, z[:2], z[2:]).imag / 1e-30
    sysd = control.c2d(control.ss(J[:, :2], J[:, 2:], [[0.0, 1.0]], np.zeros((1, 2))),
                       setup.dt, method="zoh")
    s = setup.settings
    fin = design_fin_lqr(sysd, s["q_alpha"], s["q_pitch_rate"], s["r_fin"])
    A_cl, B_r, B_u, C = closed_loop_matrices(sysd.A, sysd.B, sysd.C, fin)
    plant, _, _ = lifted_from_matrices(A_cl, B_r, B_u, C, setup.r_full, l=setup.problem.l)
    return plant, fin.K
