"""Two-state longitudinal model of a supercavitating vehicle (paper Section 2, eqs. (5)-(28)).

Conventions
-----------
* Body axes: x forward along the vehicle axis, z down, y to starboard. The pitch rate q is
  positive nose-up, the angle of attack alpha = w / u is positive when the flow comes from
  below (eq. (5) uses alpha_dot = w_dot / u). Angles are in rad, rates in rad/s.
* The forward speed u is constant (u_dot = 0, the paper's assumption); gravity and thrust
  derivatives are neglected as in the paper (text after eq. (23)); no planing force.
* The cavitator sits at the nose, ``cavitator_arm`` = l_c (the paper's I_c) ahead of the CG.
* ``fin_position`` = x_fin is a **signed** body x coordinate, negative aft of the CG. Only
  with this reading are eqs. (7), (8) and (16) consistent with each other: the local normal
  velocity at the fin is w - x_fin q, and a z-force F at x = x_fin gives M_y = -x_fin F.
* Inputs: u = [delta_c, delta_f], the cavitator and fin deflections in rad. The paper writes
  delta_c for both (eqs. (7)-(9), (14)); here delta_f is the fin's.
* Output: the pitch rate q, C = [0, 1] (eq. (25)).

Two linearisations are provided:

``consistent``
    The Jacobian of the nonlinear model below, by analytic derivatives (checked against
    complex-step differences in the tests).
``paper``
    eqs. (27)-(28) exactly as printed. X_fin in B22 is read as the positive distance
    |x_fin| that the text describes ("distance of mass center to fin"); the signed reading
    is available as ``fin_reading="signed"`` and is discussed in the errata table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import control
import numpy as np
import pandas as pd
from scipy import optimize

from supercav.vehicle.params import VehicleParams, load_vehicle

__all__ = [
    "POLES_ZEROS_COLUMNS", "VARIANTS", "CHANNELS", "C_PITCH_RATE", "TrimPoint", "LinearModel",
    "cavitator_angle_of_attack", "cavitator_coefficients", "cavitator_force_z",
    "cavitator_moment_y", "fin_force_z", "fin_moment_y", "forces_and_moments",
    "state_derivative", "trim", "jacobian_consistent", "jacobian_complex_step",
    "linearize_paper", "linearize", "discretize", "channel_system", "channel_poles_zeros",
    "two_state_zero", "poles_zeros_table", "errata_table", "describe_model",
]

VARIANTS = ("paper", "consistent")
CHANNELS = ("cavitator", "fin")
C_PITCH_RATE = np.array([[0.0, 1.0]])  # eq. (25)


# --------------------------------------------------------------------------------------
# nonlinear model: forces and moments, each inspectable on its own
# --------------------------------------------------------------------------------------
def cavitator_angle_of_attack(v: VehicleParams, alpha, q, delta_c):
    """Cavitator angle of attack alpha_c in rad, eq. (22): delta_c + alpha - l_c q / u."""
    return delta_c + alpha - v.cavitator_arm * q / v.speed


def cavitator_coefficients(v: VehicleParams, alpha_c):
    """Drag and lift coefficients (C_D, C_L) of the disk cavitator, eq. (21)."""
    return v.k1 - v.k2 * alpha_c ** 2, -v.k3 * alpha_c


def cavitator_force_z(v: VehicleParams, alpha, q, delta_c):
    """Body z-force of the cavitator F_cz in N, eqs. (19)-(21).

    F_cz = -delta_c (-D_c + L_c alpha_c) + (-D_c alpha_c - L_c): the drag D_c and lift L_c
    of eq. (20), rotated into body axes to first order in the deflection delta_c.
    """
    alpha_c = cavitator_angle_of_attack(v, alpha, q, delta_c)
    c_d, c_l = cavitator_coefficients(v, alpha_c)
    qa = v.dynamic_pressure * v.cavitator_area
    drag, lift = c_d * qa, c_l * qa  # eq. (20)
    return -delta_c * (-drag + lift * alpha_c) + (-drag * alpha_c - lift)  # eq. (19)


def cavitator_moment_y(v: VehicleParams, alpha, q, delta_c):
    """Cavitator pitching moment M_cy in N m, eq. (17): -l_c F_cz (force at x = +l_c)."""
    return -v.cavitator_arm * cavitator_force_z(v, alpha, q, delta_c)


def fin_force_z(v: VehicleParams, alpha, q, delta_f):
    """Body z-force of the fins F_fz in N, eq. (7) with w = u alpha.

    F_fz = -rho c_La S_fin (u^2 delta_f + u w - x_fin u q); x_fin signed (negative aft).
    """
    u = v.speed
    return -v.fin_lift_term * (u ** 2 * delta_f + u * (u * alpha) - v.fin_position * u * q)


def fin_moment_y(v: VehicleParams, alpha, q, delta_f):
    """Fin pitching moment M_fy in N m, eqs. (8)/(16): -x_fin F_fz."""
    return -v.fin_position * fin_force_z(v, alpha, q, delta_f)


def forces_and_moments(v: VehicleParams, x, u) -> dict:
    """All force (N) and moment (N m) contributions at state x = [alpha, q], input u = [delta_c, delta_f]."""
    alpha, q = x
    delta_c, delta_f = u
    return {
        "cavitator_force_z": cavitator_force_z(v, alpha, q, delta_c),
        "cavitator_moment_y": cavitator_moment_y(v, alpha, q, delta_c),
        "fin_force_z": fin_force_z(v, alpha, q, delta_f),
        "fin_moment_y": fin_moment_y(v, alpha, q, delta_f),
    }


def state_derivative(v: VehicleParams, x, u):
    """Right-hand side of eqs. (5)-(6): [alpha_dot (rad/s), q_dot (rad/s^2)].

    alpha_dot = (F_cz + F_fz) / (m u) + q and q_dot = (M_cy + M_fy) / I_yy. Accepts complex
    arguments (used for complex-step derivatives).

    Parameters
    ----------
    v : VehicleParams
        The vehicle (:func:`supercav.vehicle.params.load_vehicle`).
    x : array_like, shape (2,)
        State [alpha (rad), q (rad/s)].
    u : array_like, shape (2,)
        Inputs [delta_c (rad), delta_f (rad)]: cavitator and fin deflections.

    Returns
    -------
    ndarray, shape (2,)
        [alpha_dot (rad/s), q_dot (rad/s^2)].
    """
    f = forces_and_moments(v, x, u)
    alpha_dot = (f["cavitator_force_z"] + f["fin_force_z"]) / (v.mass * v.speed) + x[1]
    q_dot = (f["cavitator_moment_y"] + f["fin_moment_y"]) / v.pitch_inertia
    return np.array([alpha_dot, q_dot])


# --------------------------------------------------------------------------------------
# trim
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrimPoint:
    """Trim (equilibrium) point of eqs. (5)-(6).

    Attributes
    ----------
    alpha, q : float
        State, rad and rad/s.
    delta_c, delta_f : float
        Cavitator and fin deflections, rad.
    residual : float
        Infinity norm of the state derivative at the point (rad/s and rad/s^2).
    """

    alpha: float = 0.0
    q: float = 0.0
    delta_c: float = 0.0
    delta_f: float = 0.0
    residual: float = 0.0

    @property
    def x(self):
        return np.array([self.alpha, self.q])

    @property
    def u(self):
        return np.array([self.delta_c, self.delta_f])

    def as_dict(self) -> dict:
        return {"alpha_rad": self.alpha, "q_rad_s": self.q, "delta_c_rad": self.delta_c,
                "delta_f_rad": self.delta_f, "residual": self.residual}


def trim(v: VehicleParams, *, delta_c=None, delta_f=None, alpha=None, q=None,
         tol: float = 1e-12) -> TrimPoint:
    """Solve alpha_dot = q_dot = 0 for two of the four trim quantities.

    Give exactly two of (delta_c, delta_f, alpha, q); the other two are solved for with a
    Newton-type root finder using the analytic Jacobian. With nothing given, the trim at
    zero deflections is returned.

    Parameters
    ----------
    v : VehicleParams
    delta_c, delta_f, alpha, q : float, optional
        Fixed values (rad, rad, rad, rad/s).
    tol : float
        Accepted residual (infinity norm of the state derivative).

    Returns
    -------
    TrimPoint
        With its residual. Raises ValueError if the residual exceeds ``tol`` by far.

    Examples
    --------
    >>> from supercav.paths import repo_root
    >>> from supercav.vehicle.params import load_vehicle
    >>> tp = trim(load_vehicle(repo_root() / "data/vehicles/dzielski_kurdila.toml"), alpha=0.01, q=0.0)
    >>> round(tp.delta_c, 6), round(tp.delta_f, 6), tp.residual < 1e-9
    (0.002119, -0.01, True)
    """
    given = {"alpha": alpha, "q": q, "delta_c": delta_c, "delta_f": delta_f}
    fixed = {k: float(val) for k, val in given.items() if val is not None}
    if not fixed:
        fixed = {"delta_c": 0.0, "delta_f": 0.0}
    if len(fixed) != 2:
        raise ValueError("trim: give exactly two of delta_c, delta_f, alpha, q; got "
                         + (", ".join(fixed) or "none"))
    free = [k for k in ("alpha", "q", "delta_c", "delta_f") if k not in fixed]
    order = ("alpha", "q", "delta_c", "delta_f")

    def assemble(z):
        vals = dict(fixed)
        vals.update(zip(free, z))
        return vals

    def residual(z):
        p = assemble(z)
        return state_derivative(v, (p["alpha"], p["q"]), (p["delta_c"], p["delta_f"]))

    def jac(z):
        p = assemble(z)
        a, b = jacobian_consistent(v, TrimPoint(p["alpha"], p["q"], p["delta_c"], p["delta_f"]))
        full = np.hstack([a, b])
        return full[:, [order.index(k) for k in free]]

    sol = optimize.root(residual, np.zeros(2), jac=jac, method="hybr", tol=1e-14)
    p = assemble(sol.x)
    res = float(np.max(np.abs(residual(sol.x))))
    if not np.isfinite(res) or res > max(tol, 1e-9) * 1e3:
        raise ValueError(f"trim: no equilibrium found for fixed {fixed} (residual {res:.3e}; "
                         f"solver: {sol.message})")
    return TrimPoint(*(float(p[k]) for k in ("alpha", "q", "delta_c", "delta_f")), residual=res)


# --------------------------------------------------------------------------------------
# linearisations
# --------------------------------------------------------------------------------------
def _cavitator_slope(v: VehicleParams, alpha_c, delta_c):
    """d F_cz / d alpha_c divided by qbar A_c (the bracket of eqs. (10), (12), (27))."""
    return alpha_c * delta_c * 2 * (v.k3 - v.k2) + alpha_c ** 2 * (3 * v.k2) + (v.k3 - v.k1)


def _cavitator_control_slope(v: VehicleParams, alpha_c, delta_c):
    """d F_cz / d delta_c divided by qbar A_c (the bracket of eqs. (15), (28))."""
    return alpha_c * delta_c * 2 * (v.k3 - v.k2) + alpha_c ** 2 * (v.k3 + 2 * v.k2) + v.k3


def jacobian_consistent(v: VehicleParams, tp: TrimPoint):
    """Analytic Jacobian (A, B) of eqs. (5)-(8), (19)-(22) at a trim point.

    Returns
    -------
    A : ndarray (2, 2)
        d[alpha_dot, q_dot] / d[alpha, q]; units [[1/s, 1], [1/s^2, 1/s]].
    B : ndarray (2, 2)
        d[alpha_dot, q_dot] / d[delta_c, delta_f]; units [[1/s, 1/s], [1/s^2, 1/s^2]].
    """
    u, m, iyy, lc, xf = v.speed, v.mass, v.pitch_inertia, v.cavitator_arm, v.fin_position
    qa = v.dynamic_pressure * v.cavitator_area
    ka = v.fin_lift_term
    ac = cavitator_angle_of_attack(v, tp.alpha, tp.q, tp.delta_c)
    dfc_dalpha = qa * _cavitator_slope(v, ac, tp.delta_c)           # eq. (10)
    dfc_dq = -lc / u * dfc_dalpha                                    # eq. (12)
    dfc_ddc = qa * _cavitator_control_slope(v, ac, tp.delta_c)       # eq. (15)
    dff_dalpha = -ka * u ** 2                                        # eq. (11) with w = u alpha
    dff_dq = ka * xf * u                                             # eq. (13)
    dff_ddf = -ka * u ** 2                                           # eq. (14)
    A = np.array([
        [(dfc_dalpha + dff_dalpha) / (m * u), (dfc_dq + dff_dq) / (m * u) + 1.0],  # eq. (9)
        [(-lc * dfc_dalpha - xf * dff_dalpha) / iyy, (-lc * dfc_dq - xf * dff_dq) / iyy],
    ])
    B = np.array([
        [dfc_ddc / (m * u), dff_ddf / (m * u)],
        [-lc * dfc_ddc / iyy, -xf * dff_ddf / iyy],                  # eqs. (16)-(17)
    ])
    return A, B


def jacobian_complex_step(v: VehicleParams, tp: TrimPoint, h: float = 1e-30):
    """Jacobian (A, B) of :func:`state_derivative` by complex-step differentiation.

    Independent of :func:`jacobian_consistent`; exact to rounding for analytic functions.
    """
    z0 = np.array([tp.alpha, tp.q, tp.delta_c, tp.delta_f], dtype=complex)
    J = np.empty((2, 4))
    for k in range(4):
        z = z0.copy()
        z[k] += 1j * h
        J[:, k] = state_derivative(v, z[:2], z[2:]).imag / h
    return J[:, :2], J[:, 2:]


PAPER_FIXES = ("u2_in_A11", "fin_in_A12", "fin_in_A21", "fin_in_A22", "signed_x_fin")


def linearize_paper(v: VehicleParams, tp: TrimPoint, fin_reading: str = "distance",
                    fixes: tuple[str, ...] = ()):
    """(A, B) from eqs. (27)-(28) exactly as printed, optionally with errata fixed.

    Parameters
    ----------
    v : VehicleParams
    tp : TrimPoint
    fin_reading : {"distance", "signed"}
        How X_fin in B22 is read: the positive distance |x_fin| (the text's definition,
        default) or the signed coordinate x_fin (negative aft).
    fixes : tuple of str
        Any of :data:`PAPER_FIXES`, each repairing one erratum (used by :func:`errata_table`).
        With all of them (``signed_x_fin`` being the same as ``fin_reading="signed"``) the
        result equals :func:`jacobian_consistent`.
    """
    if fin_reading not in ("distance", "signed"):
        raise ValueError(f"fin_reading must be 'distance' or 'signed', got {fin_reading!r}")
    bad = sorted(set(fixes) - set(PAPER_FIXES))
    if bad:
        raise ValueError(f"unknown errata fix {bad[0]!r}; expected any of {PAPER_FIXES}")
    u, m, iyy, lc, xf = v.speed, v.mass, v.pitch_inertia, v.cavitator_arm, v.fin_position
    qa = v.dynamic_pressure * v.cavitator_area
    ka = v.fin_lift_term  # rho c_La S_fin
    ac = cavitator_angle_of_attack(v, tp.alpha, tp.q, tp.delta_c)
    s_a = _cavitator_slope(v, ac, tp.delta_c)
    s_d = _cavitator_control_slope(v, ac, tp.delta_c)
    fin_a = ka * u ** 2 if "u2_in_A11" in fixes else ka  # eq. (11) as printed lacks u^2
    a11 = (qa * s_a - fin_a) / (m * u)
    a12 = (-lc * qa / u * s_a) / (m * u) + 1.0
    a21 = (-lc * qa * s_a) / iyy
    a22 = (-lc * (-lc * qa / u * s_a)) / iyy
    if "fin_in_A12" in fixes:
        a12 += ka * xf * u / (m * u)
    if "fin_in_A21" in fixes:
        a21 += -xf * (-ka * u ** 2) / iyy
    if "fin_in_A22" in fixes:
        a22 += -xf * (ka * xf * u) / iyy
    x_fin = xf if (fin_reading == "signed" or "signed_x_fin" in fixes) else abs(xf)
    b11 = qa / (m * u) * s_d
    b12 = (-ka * u ** 2) / (m * u)
    b21 = -qa * lc / iyy * s_d
    b22 = x_fin / iyy * ka * u ** 2
    return np.array([[a11, a12], [a21, a22]]), np.array([[b11, b12], [b21, b22]])


@dataclass(frozen=True)
class LinearModel:
    """Continuous linear model x_dot = A x + B u, y = C x (eqs. (24)-(25)).

    ``B`` has columns [cavitator, fin]; ``C`` selects the pitch rate.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    variant: str
    trim: TrimPoint
    meta: dict = field(default_factory=dict)

    def system(self) -> control.StateSpace:
        """python-control StateSpace with inputs [delta_c, delta_f] and output q."""
        return control.ss(self.A, self.B, self.C, np.zeros((1, 2)),
                          inputs=["delta_c", "delta_f"], outputs=["q"], states=["alpha", "q"])


def linearize(v: VehicleParams, variant: str = "consistent", tp: TrimPoint | None = None,
              fin_reading: str = "distance") -> LinearModel:
    """Linear model of the vehicle at a trim point.

    Parameters
    ----------
    v : VehicleParams
    variant : {"paper", "consistent"}
        ``paper``: eqs. (27)-(28) as printed; ``consistent``: Jacobian of the nonlinear model.
    tp : TrimPoint, optional
        Defaults to the trim at zero deflections.
    fin_reading : {"distance", "signed"}
        Only for ``paper``; see :func:`linearize_paper`.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    tp = tp if tp is not None else trim(v)
    if variant == "paper":
        A, B = linearize_paper(v, tp, fin_reading=fin_reading)
    else:
        A, B = jacobian_consistent(v, tp)
    return LinearModel(A, B, C_PITCH_RATE.copy(), variant, tp,
                       meta={"fin_reading": fin_reading if variant == "paper" else "signed"})


def discretize(lin: LinearModel, dt: float) -> control.StateSpace:
    """Zero-order-hold discretisation (eqs. (30)-(31)) with python-control, dt in s."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 (s), got {dt!r}")
    return control.c2d(lin.system(), dt, method="zoh")


# --------------------------------------------------------------------------------------
# poles, zeros and the non-minimum-phase verdict
# --------------------------------------------------------------------------------------
def channel_system(sys: control.StateSpace, channel: str) -> control.StateSpace:
    """SISO subsystem from one input channel ('cavitator' or 'fin') to the pitch rate."""
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}, got {channel!r}")
    k = CHANNELS.index(channel)
    return control.ss(sys.A, sys.B[:, [k]], sys.C, sys.D[:, [k]], sys.dt)


def two_state_zero(A, B, channel: str) -> float:
    """Closed-form zero of a two-state model's channel to q: s = a11 - a21 b1 / b2.

    From C (sI - A)^-1 b with C = [0, 1]: the numerator is b2 s + (a21 b1 - a11 b2).
    """
    k = CHANNELS.index(channel)
    b1, b2 = B[0, k], B[1, k]
    if b2 == 0:
        raise ValueError(f"channel {channel}: b2 = 0, the zero is at infinity")
    return A[0, 0] - A[1, 0] * b1 / b2


def channel_poles_zeros(sys: control.StateSpace, channel: str) -> dict:
    """Poles, zeros and the non-minimum-phase verdict of one channel.

    A continuous channel is non-minimum phase when a zero has a positive real part; a
    discrete one when a zero lies outside the unit circle.
    """
    sub = channel_system(sys, channel)
    poles = np.sort_complex(np.asarray(control.poles(sub), dtype=complex))
    zeros = np.sort_complex(np.asarray(control.zeros(sub), dtype=complex))
    if sub.isdtime():
        nmp = bool(np.any(np.abs(zeros) > 1.0 + 1e-12))
        stable = bool(np.all(np.abs(poles) < 1.0))
    else:
        nmp = bool(np.any(zeros.real > 1e-12))
        stable = bool(np.all(poles.real < 0.0))
    return {"poles": poles, "zeros": zeros, "nonminimum_phase": nmp, "stable": stable}


def _fmt_complex(values) -> str:
    parts = []
    for z in values:
        if abs(z.imag) < 1e-12 * max(1.0, abs(z)):
            parts.append(f"{z.real:.6g}")
        else:
            parts.append(f"{z.real:.6g}{z.imag:+.6g}j")
    return " ".join(parts)


#: Columns of ``tables/model_poles_zeros.csv`` (:func:`poles_zeros_table` with ``dt``; claim C1); the readers'
#: attributes are :data:`supercav.studies.experiments.POLES_ZEROS` (the vehicle does not import the report).
POLES_ZEROS_COLUMNS = ("variant", "channel", "poles", "zeros", "nonminimum_phase", "open_loop_stable", "dt_s",
                       "discrete_poles", "discrete_zeros", "discrete_nonminimum_phase")


def poles_zeros_table(v: VehicleParams, tp: TrimPoint | None = None, dt: float | None = None,
                      variants=VARIANTS) -> pd.DataFrame:
    """Table with columns variant, channel, poles, zeros, nonminimum_phase (+ discrete ones).

    Continuous poles/zeros in 1/s; with ``dt`` also the ZOH-discrete poles and zeros.
    """
    rows = []
    for variant in variants:
        lin = linearize(v, variant, tp)
        sysc = lin.system()
        sysd = discretize(lin, dt) if dt else None
        for ch in CHANNELS:
            pz = channel_poles_zeros(sysc, ch)
            row = {"variant": variant, "channel": ch, "poles": _fmt_complex(pz["poles"]),
                   "zeros": _fmt_complex(pz["zeros"]), "nonminimum_phase": pz["nonminimum_phase"],
                   "open_loop_stable": pz["stable"]}
            if sysd is not None:
                pd_ = channel_poles_zeros(sysd, ch)
                row.update({"dt_s": dt, "discrete_poles": _fmt_complex(pd_["poles"]),
                            "discrete_zeros": _fmt_complex(pd_["zeros"]),
                            "discrete_nonminimum_phase": pd_["nonminimum_phase"]})
            rows.append(row)
    return pd.DataFrame(rows, columns=[c for c in POLES_ZEROS_COLUMNS if dt or not c.startswith(("dt", "discrete"))])


# --------------------------------------------------------------------------------------
# errata of the printed linearisation
# --------------------------------------------------------------------------------------
_ERRATA = [
    # id, where, printed, consistent derivation, fix flag (None: notational, checked otherwise)
    ("E1", "eqs. (5), (9), (10), (12), (15), (17)",
     "F_cx (an x-force) in the alpha equation and its derivatives",
     "the body z-force F_cz of eq. (19) is meant; the printed brackets of (10), (12), (15) are "
     "exactly dF_cz/dalpha, dF_cz/dq, dF_cz/ddelta_c", None),
    ("E2", "eqs. (7)-(9), (14)",
     "the fin force uses delta_c; input vector [delta_c, delta_c]",
     "the fin deflection delta_f is meant (a second, independent input)", None),
    ("E3", "eq. (11) -> A11 of eq. (27)",
     "dF_fz/dalpha = -rho c_La S_fin",
     "-rho c_La S_fin u^2 (eq. (7) with w = u alpha); printed value has wrong units (kg/m, not N/rad)",
     "u2_in_A11"),
    ("E4", "eq. (27) A12",
     "only the cavitator's q-derivative",
     "eq. (9) also has (1/mu) dF_fz/dq = rho c_La S_fin x_fin / m", "fin_in_A12"),
    ("E5", "eq. (27) A21",
     "only the cavitator moment",
     "eq. (9)/(16) adds -x_fin dF_fz/dalpha / I_yy (fin moment)", "fin_in_A21"),
    ("E6", "eq. (27) A22",
     "only the cavitator moment",
     "eq. (9)/(16) adds -x_fin dF_fz/dq / I_yy = -x_fin^2 rho c_La S_fin u / I_yy", "fin_in_A22"),
    ("E7", "eq. (28) B22 and the text after eq. (8)",
     "X_fin called a distance (positive): B22 = +|x_fin| rho c_La S_fin u^2 / I_yy",
     "eqs. (7), (8), (16) are consistent only for a signed x_fin < 0 (aft): B22 < 0, same sign "
     "as B12 (a tail force and its moment act in the same sense)", "signed_x_fin"),
]


def errata_table(v: VehicleParams, tp: TrimPoint | None = None) -> pd.DataFrame:
    """Each erratum of the printed linearisation with its numerical effect on A and B.

    For every row with a fix, the printed (A, B) and the (A, B) with that single fix are
    compared entry by entry; the last columns give the fin-to-q zero and the poles of the
    printed model with that one fix, so the consequence of each item is visible. A final
    row "ALL" applies every fix and checks equality with the consistent Jacobian.
    """
    tp = tp if tp is not None else trim(v)
    A0, B0 = linearize_paper(v, tp)
    Ac, Bc = jacobian_consistent(v, tp)
    names = [("A", i, j) for i in range(2) for j in range(2)] + \
            [("B", i, j) for i in range(2) for j in range(2)]

    def changed(A1, B1):
        out = []
        for mat, i, j in names:
            p = (A0 if mat == "A" else B0)[i, j]
            c = (A1 if mat == "A" else B1)[i, j]
            if not np.isclose(p, c, rtol=1e-12, atol=1e-14):
                out.append(f"{mat}{i + 1}{j + 1}: {p:.6g} -> {c:.6g}")
        return "; ".join(out)

    def summary(A1, B1):
        poles = np.linalg.eigvals(A1)
        return _fmt_complex(np.sort_complex(poles)), float(two_state_zero(A1, B1, "fin"))

    rows = []
    for eid, where, printed, consistent, fix in _ERRATA:
        if fix is None:
            status, effect = "confirmed (notation)", "none on A, B (formulas already those of the meant quantity)"
            if eid == "E1":
                # check: the printed brackets equal complex-step derivatives of F_cz
                h = 1e-30
                ac = cavitator_angle_of_attack(v, tp.alpha, tp.q, tp.delta_c)
                qa = v.dynamic_pressure * v.cavitator_area
                d_num = cavitator_force_z(v, tp.alpha + 1j * h, tp.q, tp.delta_c).imag / h
                ok = np.isclose(d_num, qa * _cavitator_slope(v, ac, tp.delta_c), rtol=1e-10)
                status = "confirmed (notation; eq. (10) matches dF_cz/dalpha)" if ok else "refuted"
            poles, zero = summary(A0, B0)
        else:
            A1, B1 = linearize_paper(v, tp, fixes=(fix,))
            effect = changed(A1, B1)
            status = "confirmed" if effect else "refuted (no numerical effect)"
            poles, zero = summary(A1, B1)
        rows.append({"id": eid, "where": where, "printed": printed,
                     "consistent_derivation": consistent, "status": status,
                     "effect_on_A_B": effect, "poles_with_fix": poles,
                     "fin_to_q_zero_with_fix": zero})
    A1, B1 = linearize_paper(v, tp, fixes=PAPER_FIXES)
    same = np.allclose(A1, Ac, rtol=1e-12) and np.allclose(B1, Bc, rtol=1e-12)
    poles, zero = summary(A1, B1)
    rows.append({"id": "ALL", "where": "eqs. (27)-(28)", "printed": "all fixes E3-E7 together",
                 "consistent_derivation": "equals the Jacobian of the nonlinear model" if same
                 else "DOES NOT equal the Jacobian", "status": "confirmed" if same else "refuted",
                 "effect_on_A_B": changed(A1, B1), "poles_with_fix": poles,
                 "fin_to_q_zero_with_fix": zero})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------
# command-line description
# --------------------------------------------------------------------------------------
def _matrix(a) -> list:
    return [[float(x) for x in row] for row in np.atleast_2d(a)]


def _cplx_list(values) -> list:
    return [float(z.real) if abs(z.imag) < 1e-12 else [float(z.real), float(z.imag)] for z in values]


def describe_model(params_path: str | Path, variant: str = "consistent",
                   dt: float | None = None) -> dict:
    """JSON-serialisable description of the linear model for ``python -m supercav model``.

    Holds the trim point, A, B, C, and each channel's poles, zeros and verdict (zeros and
    poles as floats, or [re, im] pairs). Raises :class:`supercav.vehicle.params.ParameterError` for a
    bad parameter file and ValueError for a bad variant.
    """
    if variant not in VARIANTS:
        raise ValueError(f"--variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    v = load_vehicle(params_path)
    tp = trim(v)
    lin = linearize(v, variant, tp)
    sysc = lin.system()
    out = {"parameter_file": str(params_path), "vehicle": v.name, "variant": variant,
           "trim": tp.as_dict(), "A": _matrix(lin.A), "B": _matrix(lin.B), "C": _matrix(lin.C),
           "inputs": ["delta_c (rad)", "delta_f (rad)"], "states": ["alpha (rad)", "q (rad/s)"],
           "channels": {}}
    for ch in CHANNELS:
        pz = channel_poles_zeros(sysc, ch)
        out["channels"][ch] = {"poles": _cplx_list(pz["poles"]), "zeros": _cplx_list(pz["zeros"]),
                               "nonminimum_phase": pz["nonminimum_phase"]}
    json.dumps(out)  # fail here, not in the caller, if something is not serialisable
    return out


def channel_step_response(lin: LinearModel, channel: str, t_s) -> np.ndarray:
    """Pitch-rate response (rad/s) of the continuous model to a unit step (1 rad) on one channel."""
    sub = channel_system(lin.system(), channel)
    t = np.asarray(t_s, dtype=float)
    return np.asarray(control.forced_response(sub, T=t, U=np.ones_like(t)).outputs).ravel()
