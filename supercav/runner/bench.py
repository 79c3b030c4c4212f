"""Benchmarks: ``python -m supercav bench [--sizes ...] [--trials ...] [--repeats ...] [--out DIR]
[--quick] [--large]``.

Writes ``<out>/tables/benchmarks.csv`` and ``benchmarks.md`` (timings: not deterministic) and
prints the table.  One row per (case, N, implementation):

``seconds_median``
    Median over the repeats of the wall time of one whole job (a full ILC run of ``trials``
    trials including its ``reset``; one Markov-parameter computation; one plant response).
    Within every repeat the implementations of a case run one after the other, so each
    ``ratio_vs_reference`` (= seconds / reference seconds; ``speedup`` = its inverse) is
    measured side by side in the same run.
``setup_seconds``
    For ILC runs: the median time of ``alg.reset`` (SVD, eigenvalues, ...) inside that.
``max_rel_diff``
    Largest relative difference against the reference: of every ``||e_j||`` for ILC runs,
    ``max|x - x_ref| / max|x_ref|`` for vectors.
``peak_memory_mib``
    ``tracemalloc`` peak of a separate, untimed run (ILC runs: ``min(trials, 3)`` trials; the
    per-trial allocation pattern repeats, so the peak is that of the full run).

Cases (plants: the vehicle's ILC channel, ``build_vehicle_ilc`` with the default scenario,
variant "paper", over the scenario's 3 s horizon with ``dt = 3 s / N``; at a fixed
``dt = 0.01`` and a 10 s horizon the adaptive run is so sensitive that perturbing ``r`` by
1e-14 changes ``||e_j||`` by 3e-5, which would hide the agreement check):

* ``markov``: ``C A^(k-1) B`` by matrix_power (reference), recurrence, block doubling.
* ``response``: one trial's response by ``control.forced_response`` (reference), the dense
  lifted mat-vec (H built beforehand), ``scipy.signal.lfilter`` and the FFT Toeplitz product.
* ``classical_poilc``: dense (reference) vs structured (FFT) ``H e``.
* ``adaptive_poilc``: P0 = 0, Qd = -I: literal GI step (reference) vs the SVD (diagonal X)
  and the polynomial Toeplitz paths of :mod:`supercav.ilc.fast`.
* ``adaptive_poilc_p0_identity``: P0 = I: literal vs the general-X SVD path.
* ``nonlinear_trials``, ``nonlinear_batch``: the nonlinear sampled-data loop of
  :mod:`supercav.vehicle.nonlinear` as the true plant (``trials`` trials at N = 300, against the same
  run on the lifted plant), and one experiment for 1 run against 50 runs batched
  (:func:`bench_nonlinear`).
* ``literal_overhead``: the literal run (whole, and its trial loop alone) vs its BLAS work
  alone: the step's two N x N products ``H^T R`` and ``H P``, timed right after every
  ``BLAS_EVERY``-th literal trial inside the same run (so drift in the machine's load hits
  both alike), mean x ``trials``.

* ``sweep_design_map``: the design-map sweep (``data/sweeps/design_map.toml``, every
  ``--sweep-every``-th task; ``--quick``: the smoke sweep) run by ``python -m supercav sweep``
  serially (``--workers 0``, reference) and on a process pool of 2 workers, each in a fresh
  interpreter with one BLAS thread, from an empty output folder; ``N`` is the number of tasks,
  the note gives each run's user+sys CPU seconds, and ``max_rel_diff`` compares the two
  ``results.csv`` (0: identical).

Each implementation's whole run is timed in turn within a repeat (order rotating between
repeats), not interleaved trial by trial: OpenBLAS threads spinning after the literal
products would slow the single-threaded fast paths.

Literal runs above ``--literal-max-n`` (P0 = I: ``--literal-p0i-max-n``) are timed on
``--probe-trials`` trials and scaled: ``reset + per-trial x trials`` (note column); their
``max_rel_diff`` then covers the probed trials only.  Repeats stop early when a case at one
size exceeds ``--budget`` seconds.  ``--large`` adds N = 10^4: classical POILC and the fast
(Toeplitz) adaptive path over the full trials, and the literal per-trial time from one
literal step at N = 10^4 (skipping its O(N^3) ``reset``; only if enough memory is free) and
from the exponent fitted to the literal runs at the other sizes.
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import time
import tracemalloc
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

__all__ = [
    "COLUMNS", "DEFAULT_SIZES", "QUICK_SIZES", "LARGE_N", "vehicle_setup", "bench_markov",
    "bench_response", "bench_classical", "bench_adaptive", "bench_adaptive_p0_identity",
    "bench_nonlinear", "cost_sweep", "fit_exponents", "dt_convergence", "run_benchmarks", "build_parser", "main",
]

COLUMNS = ["case", "N", "implementation", "reference", "seconds_median", "ratio_vs_reference",
           "speedup", "max_rel_diff", "peak_memory_mib", "setup_seconds", "repeats", "trials",
           "note"]
DEFAULT_SIZES = (300, 1000, 2000, 4000)
QUICK_SIZES = (50, 100)
LARGE_N = 10_000
HORIZON = 3.0
MEMORY_TRIALS = 3
#: The literal run's BLAS work alone is timed after every BLAS_EVERY-th trial (then scaled).
BLAS_EVERY = 5
MIB = 2.0**20


# ---------------------------------------------------------------------------
# plants
# ---------------------------------------------------------------------------
def _scenario():
    from supercav.runner.nbparams import repo_root
    from supercav.vehicle.params import load_scenario, load_vehicle

    root = repo_root()
    scenario = load_scenario(root / "data" / "scenarios" / "default.toml")
    return load_vehicle(scenario.vehicle_path(root)), scenario


def vehicle_setup(N: int, horizon: float = HORIZON, variant: str = "paper", vehicle=None, scenario=None):
    """The vehicle's ILC channel with ``N`` learnable samples: ``dt = horizon / N``.

    Returns the :class:`~supercav.vehicle.scenario.VehicleILC` (its lifted plant is Toeplitz).
    """
    from supercav.vehicle.scenario import build_vehicle_ilc

    if vehicle is None or scenario is None:
        vehicle, scenario = _scenario()
    setup = build_vehicle_ilc(vehicle, variant, scenario, dt=horizon / N, horizon=horizon)
    if setup.problem.N != N:  # relative degree other than 1: one more sample
        setup = build_vehicle_ilc(vehicle, variant, scenario, dt=horizon / N,
                                  horizon=horizon * (N + setup.problem.l - 1) / N)
    return setup


def _fresh(problem):
    """A copy of ``problem`` with a new plant object (no cached dense matrix or norm)."""
    from supercav.ilc.lifted import ILCProblem, LiftedPlant

    p = problem.plant
    plant = (LiftedPlant.from_markov(np.concatenate([np.zeros(p.l or 0), p.h_column]), p.N, p.l or 0)
             if p.is_toeplitz else LiftedPlant.from_dense(p.dense(), l=p.l))
    return ILCProblem(plant, r=problem.r, d=problem.d, l=problem.l, dt=problem.dt)


# ---------------------------------------------------------------------------
# timing machinery
# ---------------------------------------------------------------------------
def _clock(fn: Callable, number: int = 1):
    gc_was = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for _ in range(number):
            out = fn()
        return (time.perf_counter() - t0) / number, out
    finally:
        if gc_was:
            gc.enable()


def _measure(impls: dict[str, Callable], repeats: int, min_time: float = 0.0):
    """Time small jobs: the implementations in turn within each repeat; medians per call.

    ``number`` calls per sample, chosen once so that a sample takes at least ``min_time``.
    Returns (median seconds per call, last outputs, repeats done).
    """
    numbers = {}
    for name, fn in impls.items():
        t, _ = _clock(fn)
        numbers[name] = max(1, math.ceil(min_time / max(t, 1e-9))) if min_time > 0 else 1
    samples = {name: [] for name in impls}
    outputs = {}
    for _rep in range(repeats):
        for name, fn in impls.items():
            t, outputs[name] = _clock(fn, numbers[name])
            samples[name].append(t)
    return {name: statistics.median(v) for name, v in samples.items()}, outputs, repeats


def _peak_mib(fn: Callable) -> float:
    gc.collect()
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        fn()
        return tracemalloc.get_traced_memory()[1] / MIB
    finally:
        tracemalloc.stop()


def _rel_vec(x, ref) -> float:
    x, ref = np.asarray(x, dtype=float), np.asarray(ref, dtype=float)
    return float(np.max(np.abs(x - ref)) / max(np.max(np.abs(ref)), 1e-300))


def _rel_norms(a, b) -> float:
    n = min(len(a), len(b))
    a, b = np.asarray(a[:n]), np.asarray(b[:n])
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))


def _rows(case, N, med, setup, diffs, mem, reference, repeats, trials, notes=None):
    rows = []
    for name, sec in med.items():
        ref = med[reference]
        rows.append({
            "case": case, "N": int(N), "implementation": name, "reference": reference,
            "seconds_median": float(sec), "ratio_vs_reference": float(sec / ref),
            "speedup": float(ref / sec), "max_rel_diff": diffs.get(name, np.nan),
            "peak_memory_mib": mem.get(name, np.nan), "setup_seconds": setup.get(name, np.nan),
            "repeats": int(repeats), "trials": trials.get(name, np.nan) if isinstance(trials, dict) else trials,
            "note": (notes or {}).get(name, ""),
        })
    return rows


# ---------------------------------------------------------------------------
# ILC runs with a reset / trial split
# ---------------------------------------------------------------------------
class _Run:
    """One implementation's part of a lockstep run."""

    def __init__(self, name, alg, problem, reset_seconds, timed_trials):
        self.name, self.alg, self.problem = name, alg, problem
        self.reset_seconds, self.timed_trials = reset_seconds, timed_trials
        self.u = np.zeros(problem.N)
        self.e = problem.error(self.u)
        self.norms = [float(np.linalg.norm(self.e))]
        self.trial_seconds = 0.0
        self.blas_seconds = 0.0
        self.blas_pairs = 0


def _lockstep(makers: dict[str, Callable], problem, n_trials: int, timed_trials: dict[str, int],
              order: Sequence[str], blas_for: str | None = None, blas_every: int = BLAS_EVERY) -> dict[str, dict]:
    """Run ILC implementations trial by trial, side by side, timing each (used with one).

    Every implementation gets a fresh copy of ``problem`` and its ``reset`` is timed; then
    for each trial ``j`` each implementation (in ``order``) does ``update`` + ``error``
    (``run_trials`` without the table), timed; implementations stop after their
    ``timed_trials`` (probes).  ``blas_for``: after every ``blas_every``-th trial of that
    (literal) implementation, time its two dense products ``H^T R`` and ``H P`` alone.

    Returns per implementation: ``seconds`` (reset + trials, scaled to ``n_trials`` for a
    probe), ``setup`` (reset), ``blas`` (mean time of the sampled product pairs x
    ``n_trials``), ``norms`` (``||e_j||``), ``u``.
    """
    runs = {}
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for name in order:
            prob = _fresh(problem)
            alg = makers[name]()
            t0 = time.perf_counter()
            alg.reset(prob.plant)
            runs[name] = _Run(name, alg, prob, time.perf_counter() - t0, min(timed_trials[name], n_trials))
        for j in range(n_trials):
            for name in order:
                r = runs[name]
                if j >= r.timed_trials:
                    continue
                t0 = time.perf_counter()
                r.u, _info = r.alg.update(r.u, r.e)
                r.e = r.problem.error(r.u)
                r.trial_seconds += time.perf_counter() - t0
                r.norms.append(float(np.linalg.norm(r.e)))
                if name == blas_for and j % blas_every == 0:
                    H, R, P = r.alg._H, r.alg._R, r.alg.P
                    t0 = time.perf_counter()
                    X = H.T @ R
                    Y = H @ P
                    r.blas_seconds += time.perf_counter() - t0
                    r.blas_pairs += 1
                    del X, Y
    finally:
        if gc_was:
            gc.enable()
    out = {}
    for name, r in runs.items():
        scale = n_trials / r.timed_trials if r.timed_trials else 0.0
        out[name] = {"seconds": r.reset_seconds + r.trial_seconds * scale, "setup": r.reset_seconds,
                     "blas": r.blas_seconds / r.blas_pairs * n_trials if r.blas_pairs else np.nan,
                     "norms": np.asarray(r.norms), "u": r.u}
    return out


def _measure_ilc(makers: dict[str, Callable], problem, n_trials: int, repeats: int,
                 timed_trials: dict[str, int] | None = None, blas_for: str | None = None,
                 budget: float | None = None):
    """Whole runs of each implementation in turn within each repeat (the order rotates); medians.

    Runs are not interleaved trial by trial across implementations: OpenBLAS worker threads
    keep spinning after the literal path's products and slow a single-threaded fast path
    that runs right after them (about 30 % at N = 2000 on two cores).  The literal run's own
    BLAS work (``blas_for``) is interleaved with its trials, so that ratio is robust to drift.

    Stops repeating once the elapsed time plus one more repeat would exceed ``budget``.
    Returns (median seconds, median setup seconds, median blas seconds, last outputs, repeats).
    """
    names = list(makers)
    timed_trials = {n: (timed_trials or {}).get(n, n_trials) for n in names}
    acc = {k: {n: [] for n in names} for k in ("seconds", "setup", "blas")}
    out = {}
    start = time.perf_counter()
    done = 0
    for rep in range(repeats):
        t_rep = time.perf_counter()
        order = names[rep % len(names):] + names[:rep % len(names)]
        for n in order:  # whole runs one after the other (not in lockstep: see _lockstep)
            out[n] = _lockstep({n: makers[n]}, problem, n_trials, timed_trials, [n], blas_for)[n]
        for n in names:
            for k in acc:
                acc[k][n].append(out[n][k])
        done += 1
        now = time.perf_counter()
        if budget is not None and rep + 1 < repeats and (now - start) + (now - t_rep) > budget:
            break
    med = {k: {n: statistics.median(v) for n, v in d.items()} for k, d in acc.items()}
    return med["seconds"], med["setup"], med["blas"], out, done


def _ilc_memory(make_alg: Callable, problem, n_trials: int) -> float:
    """tracemalloc peak of a separate run of ``min(n_trials, MEMORY_TRIALS)`` trials."""
    from supercav.ilc.algorithms import run_trials

    prob = _fresh(problem)
    return _peak_mib(lambda: run_trials(make_alg(), prob, min(n_trials, MEMORY_TRIALS)))


# ---------------------------------------------------------------------------
# cases
# ---------------------------------------------------------------------------
def _loop_matrices(setup):
    cl = setup.closed_loop
    A = np.asarray(cl.A)
    B_u = np.asarray(cl.B)[:, 1]
    C = np.asarray(cl.C)[0]
    return A, B_u, C


def bench_markov(setup, repeats: int = 3, memory: bool = True) -> list[dict]:
    """Markov parameters ``h[0..N]`` of the loop's u -> q path, three ways."""
    from supercav.ilc.lifted import markov_parameters, markov_parameters_matrix_power, markov_parameters_vectorised

    A, B, C = _loop_matrices(setup)
    N = setup.problem.N
    n = N + setup.problem.l
    impls = {
        "matrix_power": lambda: markov_parameters_matrix_power(A, B, C, 0.0, n_terms=n),
        "recurrence": lambda: markov_parameters(A, B, C, 0.0, n_terms=n),
        "vectorised": lambda: markov_parameters_vectorised(A, B, C, 0.0, n_terms=n),
    }
    med, out, done = _measure(impls, repeats, min_time=0.05)
    diffs = {k: _rel_vec(v, out["matrix_power"]) for k, v in out.items()}
    mem = {k: _peak_mib(f) for k, f in impls.items()} if memory else {}
    return _rows("markov", N, med, {}, diffs, mem, "matrix_power", done, np.nan)


def bench_response(setup, repeats: int = 3, memory: bool = True, seed: int = 0) -> list[dict]:
    """One trial's output ``y(l..l+N-1)`` for an input ``u``, four ways."""
    import control
    import scipy.linalg
    import scipy.signal

    A, B, C = _loop_matrices(setup)
    plant = setup.problem.plant
    N, l, dt = plant.N, setup.problem.l, setup.dt
    u = np.random.default_rng(seed).standard_normal(N)
    u_pad = np.concatenate([u, np.zeros(l)])
    T = np.arange(N + l) * dt
    sys_u = control.ss(A, B.reshape(-1, 1), C.reshape(1, -1), np.zeros((1, 1)), dt)
    num, den = scipy.signal.ss2tf(A, B.reshape(-1, 1), C.reshape(1, -1), np.zeros((1, 1)))
    H = np.array(plant.dense())
    col = np.array(plant.h_column)
    zeros = np.zeros(N)
    impls = {
        "forced_response": lambda: np.asarray(control.forced_response(sys_u, T=T, U=u_pad).outputs)[l:l + N],
        "dense_matvec": lambda: H @ u,
        "lfilter": lambda: scipy.signal.lfilter(num[0], den, u_pad)[l:l + N],
        "fft_toeplitz": lambda: scipy.linalg.matmul_toeplitz((col, zeros), u),
    }
    med, out, done = _measure(impls, repeats, min_time=0.05)
    diffs = {k: _rel_vec(v, out["forced_response"]) for k, v in out.items()}
    mem = {k: _peak_mib(f) for k, f in impls.items()} if memory else {}
    notes = {"dense_matvec": "H (N x N) built beforehand", "fft_toeplitz": "scipy.linalg.matmul_toeplitz"}
    return _rows("response", N, med, {}, diffs, mem, "forced_response", done, np.nan, notes)


def _w(ilc):
    return float(ilc["w"]) if ilc else 1e-4


def _qd(ilc):
    return float(ilc["qd"]) if ilc else -1.0


def bench_classical(setup, n_trials: int = 200, repeats: int = 3, memory: bool = True,
                    ilc: dict | None = None, include_dense: bool = True) -> list[dict]:
    """Classical POILC over ``n_trials``: dense vs FFT-structured ``H e``."""
    from supercav.ilc.algorithms import ClassicalPOILC

    w = _w(ilc)
    problem = setup.problem
    makers = {}
    if include_dense:
        makers["dense"] = lambda: ClassicalPOILC(w, implementation="literal")
    makers["structured"] = lambda: ClassicalPOILC(w, implementation="fast")
    med, setup_s, _blas, out, done = _measure_ilc(makers, problem, n_trials, repeats)
    ref = "dense" if include_dense else "structured"
    diffs = {k: _rel_norms(v["norms"], out[ref]["norms"]) for k, v in out.items()}
    mem = {k: _ilc_memory(m, problem, n_trials) for k, m in makers.items()} if memory else {}
    return _rows("classical_poilc", problem.N, med, setup_s, diffs, mem, ref, done, n_trials)


def _adaptive_maker(ilc, implementation, P0="zero", track_residual=True):
    from supercav.ilc.algorithms import AdaptivePOILC

    qd = _qd(ilc)
    if implementation == "toeplitz_no_residual":
        implementation, track_residual = "toeplitz", False

    def make():
        alg = AdaptivePOILC(_w(ilc), Qd=qd, P0=P0, implementation=implementation,
                            name=f"adaptive ({implementation})")
        alg.track_residual = track_residual
        return alg

    return make


def bench_adaptive(setup, n_trials: int = 200, repeats: int = 3, memory: bool = True,
                   ilc: dict | None = None, implementations: Sequence[str] = ("literal", "svd", "toeplitz"),
                   literal_max_n: int = 2000, probe_trials: int = 3, budget: float | None = None,
                   overhead: bool = True) -> list[dict]:
    """Adaptive POILC (P0 = 0, Qd = qI) over ``n_trials``, and the literal overhead case."""
    problem = setup.problem
    N = problem.N
    probe = N > literal_max_n
    makers = {impl: _adaptive_maker(ilc, impl) for impl in implementations}
    ref = "literal" if "literal" in makers else next(iter(makers))
    timed = {"literal": probe_trials} if probe else {}
    med, setup_s, blas, out, done = _measure_ilc(makers, problem, n_trials, repeats, timed,
                                                 "literal" if (overhead and "literal" in makers) else None,
                                                 budget)
    notes = {}
    if probe and "literal" in makers:
        notes["literal"] = f"timed on {probe_trials} trials, scaled to {n_trials}; max_rel_diff over those"
    diffs = {k: _rel_norms(out[k]["norms"], out[ref]["norms"]) for k in med}
    mem = {k: _ilc_memory(m, problem, n_trials) for k, m in makers.items()} if memory else {}
    trials = {k: (probe_trials if (k == "literal" and probe) else n_trials) for k in med}
    rows = _rows("adaptive_poilc", N, med, setup_s, diffs, mem, ref, done, trials, notes)
    if overhead and "literal" in makers:
        med["blas_only"] = blas["literal"]
    if "blas_only" in med:
        lit_trials = med["literal"] - setup_s["literal"]
        ov = {"blas_only": med["blas_only"], "literal": med["literal"], "literal_trials_only": lit_trials}
        ov_notes = {"blas_only": (f"H^T R and H P of the literal step, timed right after every "
                                  f"{BLAS_EVERY}th literal trial, mean x {n_trials}"),
                    "literal": "whole literal run (reset incl. svdvals for mu_0)",
                    "literal_trials_only": "literal run minus its reset"}
        ov_mem = {"literal": mem.get("literal", np.nan)}
        rows += _rows("literal_overhead", N, ov, {}, {}, ov_mem, "blas_only", done, n_trials, ov_notes)
    return rows


def bench_adaptive_p0_identity(setup, n_trials: int = 200, repeats: int = 3, memory: bool = True,
                               ilc: dict | None = None, literal_max_n: int = 1000,
                               probe_trials: int = 3, budget: float | None = None,
                               literal_memory: float | None = None) -> list[dict]:
    """Adaptive POILC with P0 = I: literal vs the general-X SVD path.

    ``literal_memory``: the literal run's peak from the P0 = 0 case (the same arrays), to
    skip measuring it again.
    """
    problem = setup.problem
    N = problem.N
    probe = N > literal_max_n
    makers = {"literal": _adaptive_maker(ilc, "literal", P0="identity"),
              "svd_general": _adaptive_maker(ilc, "svd", P0="identity")}
    timed = {"literal": probe_trials} if probe else {}
    med, setup_s, _blas, out, done = _measure_ilc(makers, problem, n_trials, repeats, timed, None, budget)
    diffs = {k: _rel_norms(out[k]["norms"], out["literal"]["norms"]) for k in med}
    mem = {}
    if memory:
        mem = {k: (literal_memory if (k == "literal" and literal_memory is not None)
                   else _ilc_memory(m, problem, n_trials)) for k, m in makers.items()}
    notes = ({"literal": f"timed on {probe_trials} trials, scaled to {n_trials}; max_rel_diff over those"}
             if probe else {})
    trials = {"literal": probe_trials if probe else n_trials, "svd_general": n_trials}
    return _rows("adaptive_poilc_p0_identity", N, med, setup_s, diffs, mem, "literal", done, trials, notes)


# ---------------------------------------------------------------------------
# large N
# ---------------------------------------------------------------------------
def _mem_available_bytes() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024
    except OSError:  # pragma: no cover - non-Linux
        pass
    return float("nan")


def _literal_step_probe(setup, ilc, mu: float, n_steps: int = 1) -> float:
    """Median time of one literal trial (update + error) at large N, skipping the O(N^3) reset.

    The state is the one ``AdaptivePOILC._reset`` builds for P0 = 0 (P = 0, HP = 0,
    R = Qd), with ``mu`` given (its bound, an SVD, is not recomputed).
    """
    from supercav.ilc.algorithms import AdaptivePOILC

    problem = _fresh(setup.problem)
    N = problem.N
    alg = AdaptivePOILC(_w(ilc), Qd=_qd(ilc), mu=mu, implementation="literal")
    H = problem.plant.dense()
    alg.model = problem.plant
    alg.Qd = alg.Qd_scale * alg.Qd_input * np.eye(N)
    alg.mu, alg.mu_bound = mu, np.nan
    alg.P = np.zeros((N, N))
    alg._H, alg._HP = H, np.zeros((N, N))
    alg._R = alg.Qd - alg._HP - alg._HP.T
    alg._residual = float(np.linalg.norm(alg._R))
    u = np.zeros(N)
    e = problem.error(u)
    times = []
    for _ in range(n_steps):
        t0 = time.perf_counter()
        u, _info = alg.update(u, e)
        e = problem.error(u)
        times.append(time.perf_counter() - t0)
    del alg
    return statistics.median(times)


def bench_large(n_trials: int = 200, memory: bool = True, ilc: dict | None = None,
                literal_fit: tuple[float, float] | None = None, N: int = LARGE_N,
                literal_steps: int = 1, log: Callable = print) -> list[dict]:
    """N = 10^4: classical POILC, fast adaptive (Toeplitz) path, literal per-trial time."""
    rows = []
    log(f"[bench] N={N}: building the plant")
    setup = vehicle_setup(N)
    log(f"[bench] N={N}: classical POILC")
    rows += bench_classical(setup, n_trials, repeats=1, memory=memory, ilc=ilc)
    log(f"[bench] N={N}: adaptive POILC, Toeplitz path")
    fast_rows = bench_adaptive(setup, n_trials, repeats=1, memory=memory, ilc=ilc,
                               implementations=("toeplitz", "toeplitz_no_residual"), overhead=False)
    fast_rows[-1]["note"] = "track_residual=False: Lanczos for mu_0, no eigvalsh, residual NaN"
    t_ref = fast_rows[0]["seconds_median"]
    rows += fast_rows
    # literal: fitted exponent, and (if memory allows) one literal step at this N
    if literal_fit is not None:
        a, b = literal_fit
        per_trial = math.exp(a) * N**b
        rows.append({"case": "adaptive_poilc", "N": N, "implementation": "literal_extrapolated_fit",
                     "reference": "toeplitz", "seconds_median": per_trial * n_trials,
                     "ratio_vs_reference": per_trial * n_trials / t_ref,
                     "speedup": t_ref / (per_trial * n_trials), "max_rel_diff": np.nan,
                     "peak_memory_mib": np.nan, "setup_seconds": np.nan, "repeats": 0,
                     "trials": n_trials,
                     "note": f"per-trial time ~ N^{b:.2f} fitted to the literal runs at the smaller sizes"})
    need = 10 * N * N * 8
    avail = _mem_available_bytes()
    if np.isfinite(avail) and avail > 1.3 * need:
        log(f"[bench] N={N}: {literal_steps} literal trial(s) (needs ~{need / 2**30:.1f} GiB)")
        from supercav.ilc.fast import ToeplitzGIState

        mu = 0.9 * ToeplitzGIState(setup.H, -1.0, track_residual=False).mu_bound
        per_trial = _literal_step_probe(setup, ilc, mu, literal_steps)
        rows.append({"case": "adaptive_poilc", "N": N, "implementation": "literal_extrapolated_probe",
                     "reference": "toeplitz", "seconds_median": per_trial * n_trials,
                     "ratio_vs_reference": per_trial * n_trials / t_ref,
                     "speedup": t_ref / (per_trial * n_trials), "max_rel_diff": np.nan,
                     "peak_memory_mib": np.nan, "setup_seconds": np.nan, "repeats": literal_steps,
                     "trials": literal_steps,
                     "note": (f"{per_trial:.1f} s per literal trial measured at N={N} (reset's svdvals "
                              f"not included), x {n_trials}; memory ~10 N^2 doubles")})
    else:
        log(f"[bench] N={N}: skipping the literal probe (needs ~{need / 2**30:.1f} GiB, "
            f"{avail / 2**30:.1f} GiB available)")
    return rows


# ---------------------------------------------------------------------------
# helpers for the scaling notebook
# ---------------------------------------------------------------------------
def cost_sweep(sizes: Sequence[int], n_trials: int, repeats: int, ilc: dict | None = None,
               log: Callable | None = None) -> pd.DataFrame:
    """Timing sweep over N: classical (dense, structured) and adaptive (literal, svd, toeplitz).

    Returns one row per (method, implementation, N) with ``seconds`` (whole run, median of the
    side-by-side repeats), ``setup_seconds`` (its ``reset``) and ``per_trial_seconds``
    (the rest divided by the trials).  Not deterministic.
    """
    vehicle, scenario = _scenario()
    ilc = dict(scenario.ilc) if ilc is None else ilc
    rows = []
    for N in sizes:
        if log:
            log(f"N = {N}")
        setup = vehicle_setup(int(N), vehicle=vehicle, scenario=scenario)
        for r in bench_classical(setup, n_trials, repeats, memory=False, ilc=ilc):
            rows.append({"method": "classical POILC", **r})
        for r in bench_adaptive(setup, n_trials, repeats, memory=False, ilc=ilc, overhead=False,
                                literal_max_n=10**9):
            rows.append({"method": "adaptive POILC", **r})
    df = pd.DataFrame(rows).rename(columns={"seconds_median": "seconds"})
    df["per_trial_seconds"] = (df["seconds"] - df["setup_seconds"]) / df["trials"]
    return df[["method", "implementation", "N", "seconds", "setup_seconds", "per_trial_seconds",
               "max_rel_diff", "repeats", "trials"]]


def fit_exponents(df: pd.DataFrame, x: str = "N", y: str = "seconds",
                  by: Sequence[str] = ("method", "implementation")) -> pd.DataFrame:
    """Least-squares slope of ``log y`` against ``log x`` per group: cost ~ c N^p."""
    rows = []
    for key, g in df.groupby(list(by), sort=False):
        g = g[(g[x] > 0) & (g[y] > 0)]
        if len(g) >= 2:
            p, logc = np.polyfit(np.log(g[x].to_numpy(float)), np.log(g[y].to_numpy(float)), 1)
        else:
            p, logc = np.nan, np.nan
        rows.append({**dict(zip(by, key if isinstance(key, tuple) else (key,))), "exponent": float(p),
                     "log_coefficient": float(logc), "n_sizes": len(g)})
    return pd.DataFrame(rows)


def _round_sig(x, digits: int = 6):
    if isinstance(x, (float, np.floating)) and np.isfinite(x) and x != 0:
        return float(f"{x:.{digits}g}")
    return x


def dt_convergence(dt_values: Sequence[float], horizon: float, n_trials: int, variant: str = "paper",
                   implementation: str = "fast", vehicle=None, scenario=None) -> pd.DataFrame:
    """Convergence of adaptive POILC (fast path) and classical POILC against ``dt``, same horizon.

    One row per ``dt``: N, ``||e_0||``, final ``||e_n|| / ||e_0||`` and the first trial with
    ``||e_j|| <= 1e-2 ||e_0||`` (NaN if never) for both methods; the scenario's ``w``, ``Qd``,
    ``P0`` and ``mu_fraction``.  Floats are rounded to 6 significant digits (deterministic).
    """
    from supercav.studies.experiments import adaptive_from_scenario
    from supercav.ilc.algorithms import ClassicalPOILC, run_trials
    from supercav.vehicle.scenario import build_vehicle_ilc

    if vehicle is None or scenario is None:
        vehicle, scenario = _scenario()
    ilc = dict(scenario.ilc)
    rows = []
    for dt in dt_values:
        setup = build_vehicle_ilc(vehicle, variant, scenario, dt=float(dt), horizon=float(horizon))
        alg = adaptive_from_scenario(setup, ilc, implementation=implementation, name="adaptive POILC")
        ad = run_trials(alg, setup.problem, n_trials).error_norms
        cl = run_trials(ClassicalPOILC(ilc["w"], implementation="fast"), setup.problem, n_trials).error_norms

        def first(en, frac=1e-2):
            hit = np.nonzero(en <= frac * en[0])[0]
            return float(hit[0]) if hit.size else np.nan

        rows.append({"dt_s": float(dt), "N": setup.problem.N, "e0_norm": float(ad[0]),
                     "h_l": float(setup.H.h_column[0]), "sigma_max": float(setup.H.norm2()),
                     "adaptive_final_ratio": float(ad[-1] / ad[0]), "adaptive_trials_to_1e-2": first(ad),
                     "classical_final_ratio": float(cl[-1] / cl[0]), "classical_trials_to_1e-2": first(cl),
                     "n_trials": int(n_trials), "fast_path": alg.fast_state.path if alg.fast_state else "literal"})
    df = pd.DataFrame(rows)
    return df.apply(lambda col: col.map(_round_sig) if col.dtype.kind == "f" else col)


# ---------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------
def _literal_fit(rows: list[dict], n_trials: int) -> tuple[float, float] | None:
    """``log(per-trial seconds) = a + b log N`` of the literal runs (N >= 1000 if two such)."""
    pts = [(r["N"], (r["seconds_median"] - r["setup_seconds"]) / n_trials)
           for r in rows if r["case"] == "adaptive_poilc" and r["implementation"] == "literal"
           and np.isfinite(r["setup_seconds"])]
    pts = [(n, t) for n, t in pts if t > 0]
    if sum(n >= 1000 for n, _ in pts) >= 2:
        pts = [(n, t) for n, t in pts if n >= 1000]
    if len(pts) < 2:
        return None
    N, t = np.array(pts, dtype=float).T
    b, a = np.polyfit(np.log(N), np.log(t), 1)
    return float(a), float(b)



# ---------------------------------------------------------------------------
# the nonlinear trial plant (issue 12)
# ---------------------------------------------------------------------------
def bench_nonlinear(n_trials: int = 200, repeats: int = 3, batch: int = 50, log: Callable = print) -> list[dict]:
    """The nonlinear sampled-data loop as the true plant (consistent variant, default scenario).

    ``nonlinear_trials``: ``n_trials`` trials of the proposed method on the lifted plant
    (reference) and on the nonlinear loop (target: 200 trials at N = 300 in <= 10 s); the
    note gives the CPU (user + sys) seconds of the nonlinear run. ``nonlinear_batch``: one
    experiment (one trial's simulation) for one run on the float loop (reference), one run on
    the numpy batch loop, ``batch`` runs batched, and ``batch`` runs one after another on the
    float loop (target: ``batch`` batched runs <= 5 x one run).
    """
    from supercav.studies.experiments import adaptive_from_scenario
    from supercav.ilc.algorithms import run_trials
    from supercav.vehicle.nonlinear import NonlinearLoopPlant, simulate_loop
    from supercav.vehicle.scenario import build_vehicle_ilc

    vehicle, scenario = _scenario()
    setup = build_vehicle_ilc(vehicle, "consistent", scenario)
    N = setup.problem.N
    plant = NonlinearLoopPlant(setup, record=False)
    makers = {"lifted LTI plant": lambda: run_trials(adaptive_from_scenario(setup, scenario.ilc),
                                                     setup.problem, n_trials),
              "nonlinear loop": lambda: run_trials(adaptive_from_scenario(setup, scenario.ilc),
                                                   plant, n_trials)}
    samples = {k: [] for k in makers}
    cpu = []
    out = {}
    for _ in range(repeats):
        for name, fn in makers.items():
            c0 = time.process_time()
            t, out[name] = _clock(fn)
            samples[name].append(t)
            if name == "nonlinear loop":
                cpu.append(time.process_time() - c0)
    med = {k: statistics.median(v) for k, v in samples.items()}
    diffs = {"nonlinear loop": _rel_norms(out["nonlinear loop"].error_norms,
                                          out["lifted LTI plant"].error_norms)}
    notes = {"nonlinear loop": f"cpu_s={statistics.median(cpu):.3g}; max_rel_diff: gap to the lifted "
                               "(linear) run, not an error"}
    rows = _rows("nonlinear_trials", N, med, {}, diffs, {}, "lifted LTI plant", repeats, n_trials, notes)
    log(f"[bench] nonlinear loop: {n_trials} trials in {med['nonlinear loop']:.2f} s")

    u = np.tile(out["nonlinear loop"].u[-1], (batch, 1))
    impls = {
        "1 run, float loop": lambda: simulate_loop(setup, u[:1]),
        "1 run, numpy loop": lambda: simulate_loop(setup, u[:1], force_vectorised=True),
        f"{batch} runs, numpy batch": lambda: simulate_loop(setup, u),
        f"{batch} runs, float loop one by one": lambda: [simulate_loop(setup, u[i:i + 1]) for i in range(batch)],
    }
    med, outs, reps = _measure(impls, repeats)
    ref_q = outs["1 run, float loop"]["x"][0, :, 1]
    diffs = {f"{batch} runs, numpy batch": _rel_vec(outs[f"{batch} runs, numpy batch"]["x"][-1, :, 1], ref_q),
             "1 run, numpy loop": _rel_vec(outs["1 run, numpy loop"]["x"][0, :, 1], ref_q)}
    rows += _rows("nonlinear_batch", N, med, {}, diffs, {}, "1 run, float loop", reps, 1)
    return rows


SWEEP_FILE = "data/sweeps/design_map.toml"
SWEEP_QUICK_FILE = "data/sweeps/smoke.toml"


def _sweep_child(sweep_file: str, every: int, workers: int, out: str) -> None:
    """Run every ``every``-th task of a sweep (in a fresh interpreter: see bench_sweep_pool)."""
    import dataclasses

    from supercav.runner import sweep as sw

    s = sw.load_sweep(sweep_file)
    s = dataclasses.replace(s, tasks=s.tasks[::every])
    summary = sw.run_sweep(s, out, workers=workers, quiet=True)
    if summary.exit_code != 0:
        raise SystemExit(summary.text())


def bench_sweep_pool(sweep_file: str = SWEEP_FILE, every: int = 5, workers: int = 2,
                     repeats: int = 1) -> list[dict]:
    """Serial against a process pool of ``workers`` on the same sweep tasks (same-run ratio).

    Each run is a fresh ``python`` process (one BLAS thread, as the pool's workers have), so
    both include the interpreter's start and imports, and the pool its workers' start. Wall
    time from ``time.perf_counter``; CPU (user + sys, the process and its workers) from
    ``resource.getrusage(RUSAGE_CHILDREN)``.
    """
    import os
    import resource
    import subprocess
    import sys
    import tempfile

    from supercav.runner.nbparams import repo_root

    root = repo_root()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    impls = {"serial": 0, f"process_pool_{workers}": workers}
    times: dict[str, list[float]] = {k: [] for k in impls}
    cpu: dict[str, list[float]] = {k: [] for k in impls}
    tables: dict[str, bytes] = {}
    n_tasks = None
    for rep in range(repeats):
        order = list(impls) if rep % 2 == 0 else list(reversed(impls))
        for name in order:
            with tempfile.TemporaryDirectory(prefix="supercav-bench-sweep-") as tmp:
                code = (f"from supercav.runner.bench import _sweep_child; "
                        f"_sweep_child({str(root / sweep_file)!r}, {every}, {impls[name]}, {tmp!r})")
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-c", code], env=env, cwd=root, check=True)
                times[name].append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[name].append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
                tables[name] = (Path(tmp) / "results.csv").read_bytes()
                n_tasks = len(tables[name].splitlines()) - 1
    ref = statistics.median(times["serial"])
    rows = []
    for name in impls:
        med = statistics.median(times[name])
        same = tables[name] == tables["serial"]
        diff = 0.0 if same else _table_rel_diff(tables[name], tables["serial"])
        rows.append({"case": "sweep_design_map", "N": n_tasks, "implementation": name, "reference": "serial",
                     "seconds_median": med, "ratio_vs_reference": med / ref, "speedup": ref / med,
                     "max_rel_diff": diff, "peak_memory_mib": np.nan, "setup_seconds": np.nan,
                     "repeats": repeats, "trials": np.nan,
                     "note": (f"N = tasks ({sweep_file}, " + ("all" if every == 1 else f"every {every}th")
                              + "); wall per run "
                              + ", ".join(f"{t:.1f}" for t in times[name]) + " s; user+sys CPU "
                              + ", ".join(f"{c:.1f}" for c in cpu[name]) + " s")})
    return rows


def _table_rel_diff(a: bytes, b: bytes) -> float:
    import io

    da, db = pd.read_csv(io.BytesIO(a)), pd.read_csv(io.BytesIO(b))
    if da.shape != db.shape:
        return float("inf")
    num = da.select_dtypes("number").columns
    x, y = da[num].to_numpy(float), db[num].to_numpy(float)
    return float(np.nanmax(np.abs(x - y) / np.maximum(np.abs(y), 1e-300))) if num.size else 0.0


def run_benchmarks(sizes: Sequence[int], n_trials: int, repeats: int, large: bool = False,
                   memory: bool = True, literal_max_n: int = 2000, literal_p0i_max_n: int = 1000,
                   probe_trials: int = 3, budget: float | None = 150.0, large_n: int = LARGE_N,
                   log: Callable = print, sweep_every: int | None = 5,
                   sweep_file: str = SWEEP_FILE) -> pd.DataFrame:
    """All cases at all sizes; returns the benchmark table (columns :data:`COLUMNS`).

    ``sweep_every``: the sweep case on every such task of ``sweep_file`` (None: skipped).
    """
    vehicle, scenario = _scenario()
    ilc = dict(scenario.ilc)
    rows: list[dict] = []
    for N in sizes:
        t0 = time.perf_counter()
        setup = vehicle_setup(int(N), vehicle=vehicle, scenario=scenario)
        log(f"[bench] N={N}: markov, response")
        rows += bench_markov(setup, repeats, memory)
        rows += bench_response(setup, repeats, memory)
        log(f"[bench] N={N}: classical POILC")
        rows += bench_classical(setup, n_trials, repeats, memory, ilc)
        log(f"[bench] N={N}: adaptive POILC (P0 = 0) and literal overhead")
        rows += bench_adaptive(setup, n_trials, repeats, memory, ilc, literal_max_n=literal_max_n,
                               probe_trials=probe_trials, budget=budget)
        log(f"[bench] N={N}: adaptive POILC (P0 = I)")
        lit_mem = next((r["peak_memory_mib"] for r in rows if r["case"] == "adaptive_poilc"
                        and r["N"] == N and r["implementation"] == "literal"), None)
        rows += bench_adaptive_p0_identity(setup, n_trials, repeats, memory, ilc,
                                           literal_max_n=literal_p0i_max_n,
                                           probe_trials=probe_trials, budget=budget,
                                           literal_memory=lit_mem)
        log(f"[bench] N={N}: done in {time.perf_counter() - t0:.1f} s")
    if sizes:  # --sweep-only runs the sweep case alone
        log("[bench] nonlinear trial plant")
        rows += bench_nonlinear(n_trials, repeats, log=log)
    if sweep_every is not None:
        log(f"[bench] sweep: {sweep_file}, every {sweep_every}th task, serial vs a process pool of 2")
        rows += bench_sweep_pool(sweep_file, every=sweep_every, workers=2, repeats=1)
    if large:
        rows += bench_large(n_trials, memory, ilc, literal_fit=_literal_fit(rows, n_trials), N=large_n, log=log)
    df = pd.DataFrame(rows)
    return df[COLUMNS]


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")
    if not sizes or any(n < 4 for n in sizes):
        raise argparse.ArgumentTypeError(f"sizes must be integers >= 4, got {text!r}")
    return sizes


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}")
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def build_parser(prog: str | None = "python -m supercav bench") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="Benchmarks of the exact fast ILC paths "
                                "against the literal implementations (timings are not deterministic).")
    p.add_argument("--sizes", type=_sizes, default=None,
                   help=f"comma-separated N (default {','.join(map(str, DEFAULT_SIZES))}; --quick: "
                        f"{','.join(map(str, QUICK_SIZES))})")
    p.add_argument("--trials", type=_positive_int, default=None, help="ILC trials per run (default 200; --quick: 10)")
    p.add_argument("--repeats", type=_positive_int, default=None, help="repeats (default 3; --quick: 1)")
    p.add_argument("--out", default=None, help="output root: writes tables/benchmarks.* (default <repo>/reports; with --quick "
                        "the git-ignored <repo>/scratch)")
    p.add_argument("--quick", action="store_true", help="tiny sizes, few trials, one repeat (seconds)")
    p.add_argument("--large", action="store_true", help=f"also N = {LARGE_N} (fast paths; literal extrapolated)")
    p.add_argument("--large-n", type=_positive_int, default=LARGE_N, help=argparse.SUPPRESS)
    p.add_argument("--literal-max-n", type=_positive_int, default=2000,
                   help="largest N with full literal runs (P0 = 0); above: probe trials, scaled (default 2000)")
    p.add_argument("--literal-p0i-max-n", type=_positive_int, default=1000,
                   help="the same for the P0 = I case (default 1000)")
    p.add_argument("--probe-trials", type=_positive_int, default=3, help="trials of a probed literal run (default 3)")
    p.add_argument("--budget", type=float, default=150.0,
                   help="stop repeating a case at one N after this many seconds (default 150)")
    p.add_argument("--no-memory", action="store_true", help="skip the tracemalloc runs")
    p.add_argument("--sweep-every", type=_positive_int, default=5,
                   help="sweep case: every K-th task of the design-map sweep (default 5: 132 tasks)")
    p.add_argument("--no-sweep", action="store_true", help="skip the sweep case (serial vs process pool)")
    p.add_argument("--sweep-only", action="store_true", help="run the sweep case alone")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (``python -m supercav bench``); returns the exit code."""
    from supercav.report.tables import to_markdown, write_table

    args = build_parser().parse_args(list(argv) if argv is not None else None)
    if args.sweep_only and args.no_sweep:
        build_parser().error("--sweep-only and --no-sweep exclude each other")
    sizes = args.sizes or (list(QUICK_SIZES) if args.quick else list(DEFAULT_SIZES))
    if args.sweep_only:
        sizes = []
    n_trials = args.trials or (10 if args.quick else 200)
    repeats = args.repeats or (1 if args.quick else 3)
    if args.out is None:  # only a full run replaces the committed reports/tables/benchmarks.*
        from supercav.runner.nbparams import SCRATCH_DIR, repo_root

        out = repo_root() / (SCRATCH_DIR if args.quick else "reports")
    else:
        out = Path(args.out)
    t0 = time.perf_counter()
    log = (lambda msg: None) if args.quick else (lambda msg: print(msg, flush=True))
    df = run_benchmarks(sizes, n_trials, repeats, large=args.large, memory=not args.no_memory,
                        literal_max_n=args.literal_max_n, literal_p0i_max_n=args.literal_p0i_max_n,
                        probe_trials=args.probe_trials, budget=args.budget, large_n=args.large_n, log=log,
                        sweep_every=None if args.no_sweep else (1 if args.quick else args.sweep_every),
                        sweep_file=SWEEP_QUICK_FILE if args.quick else SWEEP_FILE)
    paths = write_table(df, out, "benchmarks",
                        title="Benchmarks (timings: not deterministic; ratios measured side by side)")
    shown = df.drop(columns=["reference", "repeats", "note"])
    print(to_markdown(shown, digits=3))
    print(f"wrote {', '.join(str(p) for p in paths)} in {time.perf_counter() - t0:.1f} s")
    return 0
