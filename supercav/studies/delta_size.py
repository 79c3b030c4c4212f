"""How large is ||Delta|| under "parameters within 10 % of nominal"? (claim C8, Section 4.2, eq. (63))

The answer depends on the reading. This module computes ||Delta||_2 for a perturbed loop
quickly and exactly, so that every reading can be tabulated:

* which matrices are perturbed (entries of A, B, C together or each alone);
* uniform draws in +- spread against normal draws (standard deviation spread / 2, so 95 %
  of them fall inside +- spread);
* entries of the linear model against the physical parameters of the vehicle file (mass,
  I_yy, the arms l_c and x_fin, the cavitator radius, k1-k3, the speed, the fin
  effectiveness), re-linearised;
* the worst corner of the +- spread box, by a seeded vertex search (random vertices, then
  single-coordinate flips while they increase ||Delta||);
* the horizon: the lifted Delta of a shorter trial is the leading block of a longer one's.

The fin LQR stays the nominal design; the true loop is (A, B, C) perturbed with the nominal
K. Delta = H_true H^-1 - I commutes with H (both lower-triangular Toeplitz), so it is the
lower-triangular Toeplitz matrix of the column T(h)^-1 h_true - e_1. Each function is a pure
function of picklable arguments.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from supercav.ilc.markov import markov_parameters
from supercav.vehicle.model import linearize, trim
from supercav.vehicle.params import VehicleParams

__all__ = ["NominalLoop", "nominal_loop", "zoh", "closed_loop_column", "delta_column", "toeplitz_norm",
           "delta_norm", "PHYSICAL_PARAMETERS", "MATRIX_SETS", "perturbed_matrices", "reading_norms",
           "reading_row", "vertex_search", "horizon_rows"]

#: Vehicle-file parameters perturbed by the "physical" reading.
PHYSICAL_PARAMETERS = ("mass", "pitch_inertia", "cavitator_arm", "fin_position", "cavitator_radius",
                       "k1", "k2", "k3", "speed", "fin_effectiveness")
#: Which matrices each matrix reading perturbs.
MATRIX_SETS = {"A, B, C": ("A", "B", "C"), "A": ("A",), "B": ("B",), "C": ("C",)}


@dataclass(frozen=True)
class NominalLoop:
    """What the perturbed loops share with the nominal one (picklable).

    Attributes
    ----------
    vehicle : VehicleParams
    variant : str
    A, B, C : ndarray
        Nominal continuous model (inputs [delta_c, delta_f], output q).
    K : ndarray (2,)
        Nominal fin LQR gain.
    dt : float
        s.
    l : int
        Relative degree of the nominal cavitator -> q loop.
    n_max : int
        Longest lifted size needed (samples).
    column : ndarray (n_max,)
        First column of the nominal lifted H (Markov parameters h_l, h_(l+1), ...).
    """

    vehicle: VehicleParams
    variant: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    K: np.ndarray
    dt: float
    l: int
    n_max: int
    column: np.ndarray


def zoh(A, B, dt: float):
    """Zero-order-hold discretisation (Ad, Bd) by the matrix exponential of [[A, B], [0, 0]]."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def closed_loop_column(A, B, C, K, dt: float, l: int, n: int) -> np.ndarray:
    """First column (length n) of the lifted cavitator -> q map of the loop A_d - B_f K."""
    Ad, Bd = zoh(np.asarray(A, float), np.asarray(B, float), dt)
    Acl = Ad - np.outer(Bd[:, 1], K)
    h = markov_parameters(Acl, Bd[:, 0], np.asarray(C, float).reshape(-1), 0.0, n_terms=n + l)
    return h[l:l + n]


def nominal_loop(setup, n_max: int | None = None) -> NominalLoop:
    """The :class:`NominalLoop` of a :class:`~supercav.vehicle.scenario.VehicleILC` (n_max >= its N)."""
    lin = linearize(setup.vehicle, setup.variant, trim(setup.vehicle))
    N = setup.H.N if n_max is None else int(n_max)
    K = np.asarray(setup.fin.K, float).reshape(-1)
    col = closed_loop_column(lin.A, lin.B, lin.C, K, setup.dt, setup.problem.l, N)
    return NominalLoop(setup.vehicle, setup.variant, np.asarray(lin.A), np.asarray(lin.B), np.asarray(lin.C),
                       K, float(setup.dt), int(setup.problem.l), N, col)


def delta_column(nominal_column: np.ndarray, true_column: np.ndarray) -> np.ndarray:
    """First column of Delta = T(h_true) T(h)^-1 - I (lower-triangular Toeplitz)."""
    n = nominal_column.size
    T = scipy.linalg.toeplitz(nominal_column, np.zeros(n))
    x = scipy.linalg.solve_triangular(T, true_column, lower=True, check_finite=False)
    x[0] -= 1.0
    return x


def toeplitz_norm(column: np.ndarray, n: int | None = None) -> float:
    """||T||_2 of the n x n lower-triangular Toeplitz matrix with the given first column.

    A dense SVD (values only). Lanczos on T^T T was tried and is slower here: the top
    singular values of a Toeplitz Delta cluster (they sample |Delta(e^{i w})| near its peak),
    so it needs thousands of iterations for a tight tolerance.
    """
    c = np.asarray(column[: (column.size if n is None else n)], dtype=float)
    if not c.size:
        return 0.0
    return float(scipy.linalg.svdvals(scipy.linalg.toeplitz(c, np.zeros(c.size)), check_finite=False)[0])


def delta_norm(loop: NominalLoop, A, B, C, n: int | None = None) -> float:
    """||Delta||_2 of the loop with model (A, B, C) against the nominal, for n samples."""
    n = loop.n_max if n is None else n
    col = closed_loop_column(A, B, C, loop.K, loop.dt, loop.l, n)
    return toeplitz_norm(delta_column(loop.column[:n], col))


def perturbed_matrices(loop: NominalLoop, kind: str, which, factors: dict):
    """(A, B, C) for one draw.

    Parameters
    ----------
    kind : {"matrix", "physical"}
    which : tuple of str
        For "matrix": the matrices perturbed (subset of "A", "B", "C").
    factors : dict
        "matrix": {"A": array, "B": array, "C": array} of multiplicative factors 1 + x;
        "physical": {parameter name: factor}.
    """
    if kind == "matrix":
        mats = {"A": loop.A, "B": loop.B, "C": loop.C}
        return tuple(mats[m] * factors[m] if m in which else mats[m] for m in ("A", "B", "C"))
    if kind == "physical":
        v = dataclasses.replace(loop.vehicle, **{k: getattr(loop.vehicle, k) * f for k, f in factors.items()})
        lin = linearize(v, loop.variant, trim(v))
        return np.asarray(lin.A), np.asarray(lin.B), np.asarray(lin.C)
    raise ValueError(f"kind must be 'matrix' or 'physical', got {kind!r}")


def _draw_factors(loop, kind, rng, spread, distribution):
    def draw(shape):
        if distribution == "uniform":
            return 1.0 + rng.uniform(-spread, spread, size=shape)
        if distribution == "normal":
            return 1.0 + rng.normal(0.0, spread / 2.0, size=shape)
        raise ValueError(f"distribution must be 'uniform' or 'normal', got {distribution!r}")
    if kind == "matrix":
        return {m: draw(getattr(loop, m).shape) for m in ("A", "B", "C")}
    return dict(zip(PHYSICAL_PARAMETERS, draw(len(PHYSICAL_PARAMETERS))))


def reading_norms(loop: NominalLoop, kind: str, which, distribution: str, spread: float, n_draws: int,
                  seed) -> np.ndarray:
    """||Delta||_2 of ``n_draws`` seeded draws of one reading (all factors drawn every time, so
    readings that differ only in ``which`` use the same random numbers)."""
    rng = np.random.default_rng(seed)
    return np.array([delta_norm(loop, *perturbed_matrices(loop, kind, which,
                                                          _draw_factors(loop, kind, rng, spread, distribution)))
                     for _ in range(n_draws)])


def reading_row(loop: NominalLoop, reading: str, kind: str, which, distribution: str, spread: float,
                n_draws: int, seed, bound: float = 0.2) -> dict:
    """One row of the C8 readings table (pure, picklable)."""
    dn = reading_norms(loop, kind, which, distribution, spread, n_draws, seed)
    return {"variant": loop.variant, "reading": reading, "perturbed": kind if kind == "physical" else ", ".join(which),
            "distribution": distribution, "spread": spread, "n_draws": n_draws, "seed": "-".join(map(str, seed)),
            "delta_median": float(np.median(dn)), "fraction_below_bound": float(np.mean(dn < bound)),
            "delta_max": float(dn.max()), "horizon_s": loop.n_max * loop.dt}


def vertex_search(loop: NominalLoop, kind: str, spread: float, seed, n_random: int = 12,
                  max_passes: int = 6) -> dict:
    """Largest ||Delta||_2 over the corners of the +- spread box (seeded search).

    ``n_random`` random vertices, then from the best one single-coordinate sign flips,
    accepted while they increase ||Delta||, for at most ``max_passes`` sweeps over the
    coordinates (a local maximum over the vertices when it stops early). Coordinates are the
    non-zero entries of A, B, C ("matrix") or :data:`PHYSICAL_PARAMETERS` ("physical").
    """
    rng = np.random.default_rng(seed)
    if kind == "matrix":
        slots = [(m, idx) for m in ("A", "B", "C") for idx in zip(*np.nonzero(getattr(loop, m)))]
    else:
        slots = list(PHYSICAL_PARAMETERS)

    def value(signs):
        if kind == "matrix":
            f = {m: np.ones_like(getattr(loop, m)) for m in ("A", "B", "C")}
            for (m, idx), s in zip(slots, signs):
                f[m][idx] = 1.0 + s * spread
        else:
            f = {p: 1.0 + s * spread for p, s in zip(slots, signs)}
        return delta_norm(loop, *perturbed_matrices(loop, kind, ("A", "B", "C"), f))

    best_s, best_v, n_eval = None, -np.inf, 0
    for _ in range(n_random):
        s = rng.choice([-1.0, 1.0], size=len(slots))
        v = value(s)
        n_eval += 1
        if v > best_v:
            best_s, best_v = s, v
    passes = 0
    for passes in range(1, max_passes + 1):
        improved = False
        for i in range(len(slots)):
            s = best_s.copy()
            s[i] = -s[i]
            v = value(s)
            n_eval += 1
            if v > best_v:
                best_s, best_v, improved = s, v, True
        if not improved:
            break
    corner = "; ".join(f"{(m + str(tuple(int(i) for i in idx))) if kind == 'matrix' else m}{'+' if s > 0 else '-'}"
                       for m, idx, s in ((sl[0], sl[1], s) if kind == "matrix" else (sl, (), s)
                                         for sl, s in zip(slots, best_s)))
    return {"variant": loop.variant, "reading": f"worst corner ({kind})", "delta_max": float(best_v),
            "evaluations": n_eval, "passes": passes, "corner": corner, "seed": "-".join(map(str, seed))}


def horizon_rows(loop: NominalLoop, horizons_s, spread: float, n_draws: int, seed, bound: float = 0.2) -> list[dict]:
    """||Delta||_2 of the same draws (entries of A, B, C, uniform) for each horizon.

    The lifted Delta of an n-sample trial is the leading n x n block of the n_max one, so its
    norm cannot decrease with the horizon.
    """
    rng = np.random.default_rng(seed)
    cols = []
    for _ in range(n_draws):
        A, B, C = perturbed_matrices(loop, "matrix", ("A", "B", "C"),
                                     _draw_factors(loop, "matrix", rng, spread, "uniform"))
        cols.append(delta_column(loop.column, closed_loop_column(A, B, C, loop.K, loop.dt, loop.l, loop.n_max)))
    rows = []
    for h in horizons_s:
        n = int(round(h / loop.dt)) - loop.l + 1
        if n > loop.n_max:
            raise ValueError(f"horizon {h} s needs {n} samples, more than n_max = {loop.n_max}")
        dn = np.array([toeplitz_norm(c, n) for c in cols])
        rows.append({"variant": loop.variant, "horizon_s": float(h), "N": n, "n_draws": n_draws,
                     "delta_median": float(np.median(dn)), "fraction_below_bound": float(np.mean(dn < bound)),
                     "delta_max": float(dn.max())})
    return rows
