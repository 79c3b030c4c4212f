"""Benchmarks and scaling studies (``python -m supercav bench``, notebook 06): jobs timed side by side.

One harness, :func:`compare`: a case's implementations run in turn within each repeat (order rotating,
gc off); the median, the ratio to the reference measured in the same run (load hits all alike), the
largest relative difference from the reference's result, a ``tracemalloc`` peak of an untimed run.
Plants: the vehicle's ILC channel (default scenario, "paper") over 3 s, ``dt = 3 s / N``. ILC runs
time ``reset`` (``setup_seconds``) apart; a literal run above ``literal_max_n`` is timed on
``probe_trials`` trials and scaled (its per-trial cost is constant), a run past its ``deadline`` is stopped
(its time a lower bound), both said in the note. Timings are not deterministic; :func:`dt_convergence` is.
"""

from __future__ import annotations

import functools
import gc
import math
import os
import statistics
import time
import tracemalloc
from collections import namedtuple
from typing import Callable, Sequence

import numpy as np
import pandas as pd

__all__ = ["COLUMNS", "DEFAULT_SIZES", "QUICK_SIZES", "LARGE_N", "ILC_CASES", "compare", "vehicle_setup",
           "bench_vectors", "bench_ilc", "bench_nonlinear", "bench_large", "run_benchmarks", "cost_sweep",
           "fit_exponents", "dt_convergence"]

COLUMNS = ["case", "N", "implementation", "reference", "seconds_median", "ratio_vs_reference",
           "speedup", "max_rel_diff", "peak_memory_mib", "setup_seconds", "repeats", "trials", "final_residual",
           "note"]
DEFAULT_SIZES, QUICK_SIZES, LARGE_N, HORIZON = (300, 1000, 2000, 4000), (50, 100), 10_000, 3.0
LONG_N, LONG_TRIALS = 4000, 2000  #: the many-trials row (``adaptive_poilc_long``)
MEMORY_TRIALS = 3  # trials of the tracemalloc run: the per-trial allocations repeat
#: The ILC cases: implementation -> (algorithm, its ``implementation``, P0); the first is the reference.
ILC_CASES = {
    "classical_poilc": {"dense": ("classical", "literal", None), "structured": ("classical", "fast", None)},
    "adaptive_poilc": {k: ("adaptive", k, "zero") for k in ("literal", "spectral", "toeplitz", "toeplitz_no_residual")},
    "adaptive_poilc_p0_identity": {"literal": ("adaptive", "literal", "identity"),
                                   "svd_general": ("adaptive", "svd", "identity")},
    "adaptive_poilc_large": {k: ("adaptive", k, "zero") for k in ("toeplitz", "toeplitz_no_residual")},
    "adaptive_poilc_long": {k: ("adaptive", k, "zero") for k in ("spectral", "toeplitz")}}
#: A job that timed its own parts (an ILC run), its result, trials run, last eq. (52) residual.
NO_RESIDUAL = {"toeplitz_no_residual": "track_residual=False: Lanczos for mu_0, no eigvalsh, residual NaN"}
Run = namedtuple("Run", "seconds setup value trials residual", defaults=(None, np.nan))


def _rel_vec(x, ref) -> float:
    return float(np.max(np.abs(np.subtract(x, ref))) / max(np.max(np.abs(ref)), 1e-300))


def _rel_norms(a, b) -> float:  # over the common trials (a probe runs fewer)
    n = min(len(a), len(b))
    return float(np.max(np.abs(np.asarray(a[:n]) - b[:n]) / np.maximum(np.abs(b[:n]), 1e-300)))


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


def _peak_mib(fn: Callable) -> float:
    gc.collect()
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def _row(case, N, impl, reference, seconds, ref_seconds, **fields) -> dict:
    return dict.fromkeys(COLUMNS, np.nan) | {
        "case": case, "N": int(N), "implementation": impl, "reference": reference, "note": "",
        "seconds_median": float(seconds), "ratio_vs_reference": float(seconds / ref_seconds),
        "speedup": float(ref_seconds / seconds)} | {k: v for k, v in fields.items() if v is not None}


def compare(case: str, N: int, impls: dict[str, Callable], reference: str, repeats: int = 3, *,
            diff: Callable = _rel_vec, compared: Sequence[str] | None = None, memory: dict | None = None,
            min_time: float = 0.0, trials=np.nan, notes: dict | None = None, budget: float | None = None):
    """Time ``impls`` (name -> job; a job returning :class:`Run` reports its own times) side by side.

    ``diff(result, reference's)``: ``max_rel_diff`` of the names in ``compared`` (default all); ``memory``:
    name -> untimed job for the ``tracemalloc`` peak; ``min_time``: repeat a short job within a sample until
    it lasts that long (s); ``budget``: stop repeating past it (s). Returns the rows (:data:`COLUMNS`) and
    per name the samples of ``seconds``, ``setup``, ``cpu`` (user + sys, children too) and the last ``value``.
    """
    names, trials = list(impls), dict(trials) if isinstance(trials, dict) else dict.fromkeys(impls, trials)
    number = {n: max(1, math.ceil(min_time / max(_clock(impls[n])[0], 1e-9))) if min_time else 1 for n in names}
    acc = {n: {"seconds": [], "setup": [], "cpu": []} for n in names}
    start, done = time.perf_counter(), 0
    for rep in range(repeats):
        t_rep = time.perf_counter()
        for n in names[rep % len(names):] + names[:rep % len(names)]:
            c0 = sum(os.times()[:4])
            t, out = _clock(impls[n], number[n])
            acc[n]["cpu"].append((sum(os.times()[:4]) - c0) / number[n])
            if isinstance(out, Run):  # its own times (a probe is scaled)
                acc[n]["setup"].append(out.setup)
                acc[n]["residual"] = out.residual
                trials[n] = trials[n] if out.trials is None else out.trials
                t, out = out.seconds, out.value
            acc[n]["seconds"].append(t)
            acc[n]["value"] = out
        done, now = done + 1, time.perf_counter()
        if budget is not None and (now - start) + (now - t_rep) > budget:
            break
    med = {n: statistics.median(a["seconds"]) for n, a in acc.items()}
    mem = {n: _peak_mib(f) for n, f in (memory or {}).items()}
    return [_row(case, N, n, reference, med[n], med[reference], repeats=done, note=(notes or {}).get(n, ""),
                 trials=trials[n], final_residual=acc[n].get("residual"),
                 max_rel_diff=diff(acc[n]["value"], acc[reference]["value"]) if n in (compared or names) else None,
                 peak_memory_mib=mem.get(n), setup_seconds=statistics.median(acc[n]["setup"] or [np.nan]))
            for n in names], acc


def _scenario():
    from supercav.paths import repo_root
    from supercav.vehicle.params import load_scenario, load_vehicle

    scenario = load_scenario(repo_root() / "data" / "scenarios" / "default.toml")
    return load_vehicle(scenario.vehicle_path(repo_root())), scenario


def vehicle_setup(N: int, horizon: float = HORIZON, variant: str = "paper", vehicle=None, scenario=None):
    """The vehicle's ILC channel with ``N`` learnable samples (``dt = horizon / N``)."""
    from supercav.vehicle.scenario import build_vehicle_ilc

    vehicle, scenario = (vehicle, scenario) if vehicle is not None and scenario is not None else _scenario()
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


def _gram_rows(plant, repeats: int, x: np.ndarray, batch: int = 4) -> list[dict]:
    """``gram_product``: the Toeplitz path's ``H^T H x`` (four FFT calls) against the same products for
    ``batch`` vectors per call (time per vector), and the FFT arithmetic rate of each in the note."""
    from supercav.ilc.fast import ToeplitzOperator

    op, X, one = ToeplitzOperator(plant.h_column), np.tile(x[:, None], batch), "one vector per FFT call"
    rows = compare("gram_product", plant.N, {one: lambda: op.gram_matvec(x), f"{batch} vectors per FFT call": lambda:
                   Run(_clock(lambda: op.rmatvec(op.matvec(X)))[0] / batch, np.nan, op.gram_matvec(x))}, one, repeats,
                   min_time=0.05)[0]
    flops = 4 * 2.5 * op.nfft * np.log2(op.nfft)  # four real FFTs of length nfft
    return [r | {"note": f"{flops / r['seconds_median'] / 1e9:.2g} GFlop/s in the FFTs (4 x 2.5 L log2 L, "
                         f"L = {op.nfft})"} for r in rows]


def bench_vectors(setup, repeats: int = 3, memory: bool = True, seed: int = 0) -> list[dict]:
    """``markov``: ``C A^(k-1) B`` three ways; ``response``: one trial's output four ways; ``gram_product``."""
    import control
    import scipy.linalg
    import scipy.signal
    from supercav.ilc.markov import (markov_parameters, markov_parameters_matrix_power,
                                     markov_parameters_vectorised)

    cl, plant, l = setup.closed_loop, setup.problem.plant, setup.problem.l
    A, B, C, N = np.asarray(cl.A), np.asarray(cl.B)[:, 1], np.asarray(cl.C)[0], plant.N
    u = np.random.default_rng(seed).standard_normal(N)
    u_pad, Bc, Cr, D = np.concatenate([u, np.zeros(l)]), B.reshape(-1, 1), C.reshape(1, -1), np.zeros((1, 1))
    sys_u, (num, den) = control.ss(A, Bc, Cr, D, setup.dt), scipy.signal.ss2tf(A, Bc, Cr, D)
    H, col, T = np.array(plant.dense()), np.array(plant.h_column), np.arange(N + l) * setup.dt
    cases = {"markov": ("matrix_power", {}, {
        "matrix_power": lambda: markov_parameters_matrix_power(A, B, C, 0.0, n_terms=N + l),
        "recurrence": lambda: markov_parameters(A, B, C, 0.0, n_terms=N + l),
        "vectorised": lambda: markov_parameters_vectorised(A, B, C, 0.0, n_terms=N + l)}),
        "response": ("forced_response", {"dense_matvec": "H (N x N) built beforehand",
                                         "fft_toeplitz": "scipy.linalg.matmul_toeplitz"}, {
            "forced_response": lambda: np.asarray(control.forced_response(sys_u, T=T, U=u_pad).outputs)[l:l + N],
            "dense_matvec": lambda: H @ u,
            "lfilter": lambda: scipy.signal.lfilter(num[0], den, u_pad)[l:l + N],
            "fft_toeplitz": lambda: scipy.linalg.matmul_toeplitz((col, np.zeros(N)), u)})}
    return [r for case, (ref, notes, impls) in cases.items()
            for r in compare(case, N, impls, ref, repeats, min_time=0.05, notes=notes,
                             memory=impls if memory else None)[0]] + _gram_rows(plant, repeats, u)


def _algorithm(ilc: dict | None, kind: str, implementation: str, P0: str | None):
    from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC

    w, qd = (float(ilc["w"]), float(ilc["qd"])) if ilc else (1e-4, -1.0)
    if kind == "classical":
        return ClassicalPOILC(w, implementation=implementation)
    alg = AdaptivePOILC(w, Qd=qd, P0=P0, implementation=implementation.removesuffix("_no_residual"))
    alg.track_residual = not implementation.endswith("_no_residual")
    return alg


def _ilc_run(spec: tuple, ilc, problem, n_trials: int, timed: int, deadline: float = np.inf) -> Run:
    """One ILC run: ``reset``, then ``update`` + ``error`` for ``timed`` trials, scaled to ``n_trials``;
    stopped once it has taken ``deadline`` seconds (its time then a lower bound, ``trials`` those run)."""
    prob, alg = _fresh(problem), _algorithm(ilc, *spec)
    alg.planned_trials = n_trials  # as run_trials does: the cost model of implementation="auto"
    t0 = time.perf_counter()
    alg.reset(prob.plant)
    setup, u = time.perf_counter() - t0, np.zeros(prob.N)
    e = prob.error(u)
    norms, info, t0 = [float(np.linalg.norm(e))], {}, time.perf_counter()
    for _ in range(timed):
        u, info = alg.update(u, e)
        e = prob.error(u)
        norms.append(float(np.linalg.norm(e)))  # a norm per trial: negligible beside a step
        if setup + time.perf_counter() - t0 > deadline:
            break
    done = len(norms) - 1
    return Run(setup + (time.perf_counter() - t0) * (n_trials / timed if done == timed else 1), setup,
               np.asarray(norms), done, float(info.get("lyapunov_residual", np.nan)))


def _auto_notes(rows: list[dict], N: int, n_trials: int) -> None:
    """Note on the spectral and Toeplitz rows the cost model's seconds and whether ``auto`` picks the faster."""
    from supercav.ilc import fast

    by = {r["implementation"]: r for r in rows if r["implementation"] in ("spectral", "toeplitz")}
    model = {k: fast.path_seconds(k, N, n_trials) for k in by}
    faster = min(by, key=lambda k: by[k]["seconds_median"]) if len(by) == 2 else None
    for k, r in by.items() if faster else ():
        auto = (f"; auto's choice, {'' if k == faster else 'NOT '}the faster measured"
                if model[k] == min(model.values()) else "")
        r["note"] = "; ".join(filter(None, [r["note"], f"cost model {model[k]:.3g} s"])) + auto


def bench_ilc(case: str, setup, n_trials: int = 200, repeats: int = 3, memory=True, ilc: dict | None = None,
              literal_max_n: int = 2000, probe_trials: int = 5, budget: float | None = None, notes=None,
              deadline: dict | None = None):
    """The ILC runs of ``ILC_CASES[case]`` side by side; ``memory``: True, False or the names to measure;
    ``deadline``: name -> seconds after which that run stops (:func:`_ilc_run`), or a function of the
    seconds of the runs done so far (name -> s)."""
    from supercav.ilc.trials import run_trials

    specs, problem, probe = ILC_CASES[case], setup.problem, setup.problem.N > literal_max_n
    timed = {n: probe_trials if probe and n == "literal" else n_trials for n in specs}
    notes = dict(notes or {}) | ({"literal": f"timed on {probe_trials} trials, scaled to {n_trials}; "
                                             "max_rel_diff over those"} if probe and "literal" in specs else {})
    mem = {n: (lambda s=s, p=_fresh(problem): run_trials(_algorithm(ilc, *s), p, min(n_trials, MEMORY_TRIALS)))
           for n, s in specs.items() if memory is True or (memory and n in memory)}
    done, limits = {}, deadline or {}

    def job(n):  # a deadline may depend on the runs before (bench_long)
        limit = limits[n](done) if callable(limits.get(n)) else limits.get(n, np.inf)
        done[n] = (run := _ilc_run(specs[n], ilc, problem, n_trials, timed[n], limit)).seconds
        return run

    impls = {n: functools.partial(job, n) for n in specs}
    rows = compare(case.removesuffix("_large"), problem.N, impls, next(iter(specs)), repeats,
                   diff=_rel_norms, memory=mem, trials=timed, notes=notes, budget=budget)[0]
    for r in (r for r in rows if r["trials"] < timed[r["implementation"]]):
        r["note"] = "; ".join(filter(None, [r["note"], f"stopped at its deadline after {r['trials']} of {n_trials} "
                                            "trials: seconds a lower bound"]))
    _auto_notes(rows, problem.N, n_trials)
    return rows


def bench_nonlinear(n_trials: int = 200, repeats: int = 3, batch: int = 50) -> list[dict]:
    """``nonlinear_trials``: the nonlinear loop as true plant against the lifted plant (consistent
    variant); ``nonlinear_batch``: one experiment for 1 run against ``batch`` runs batched."""
    from supercav.ilc.trials import run_trials
    from supercav.studies.experiments import adaptive_from_scenario
    from supercav.vehicle.nonlinear import NonlinearLoopPlant, simulate_loop
    from supercav.vehicle.scenario import build_vehicle_ilc

    vehicle, scenario = _scenario()
    setup = build_vehicle_ilc(vehicle, "consistent", scenario)
    impls = {name: (lambda p=p: run_trials(adaptive_from_scenario(setup, scenario.ilc), p, n_trials)) for name, p
             in (("lifted LTI plant", setup.problem), ("nonlinear loop", NonlinearLoopPlant(setup, record=False)))}
    rows, acc = compare("nonlinear_trials", setup.problem.N, impls, "lifted LTI plant", repeats, trials=n_trials,
                        diff=lambda a, b: _rel_norms(a.error_norms, b.error_norms), compared=["nonlinear loop"])
    rows[1]["note"] = (f"cpu_s={statistics.median(acc['nonlinear loop']['cpu']):.3g}; max_rel_diff: gap "
                       "to the lifted (linear) run, not an error")
    u = np.tile(acc["nonlinear loop"]["value"].u[-1], (batch, 1))
    impls = {"1 run, float loop": lambda: simulate_loop(setup, u[:1]),
             "1 run, numpy loop": lambda: simulate_loop(setup, u[:1], force_vectorised=True),
             f"{batch} runs, numpy batch": lambda: simulate_loop(setup, u),
             f"{batch} runs, float loop one by one": lambda: [simulate_loop(setup, u[i:i + 1]) for i in range(batch)]}
    return rows + compare("nonlinear_batch", setup.problem.N, impls, "1 run, float loop", repeats, trials=1,
                          diff=lambda x, ref: _rel_vec(x["x"][-1, :, 1], ref["x"][0, :, 1]),
                          compared=["1 run, numpy loop", f"{batch} runs, numpy batch"])[0]


def bench_large(n_trials: int = 200, memory: bool = True, ilc: dict | None = None, N: int = LARGE_N) -> list[dict]:
    """N = 10^4, one repeat: classical POILC and the adaptive Toeplitz path (with and without the residual)."""
    setup = vehicle_setup(N)
    return bench_ilc("classical_poilc", setup, n_trials, 1, memory, ilc) + bench_ilc(
        "adaptive_poilc_large", setup, n_trials, 1, memory, ilc, notes={
            "toeplitz": "final_residual: ||Q_d - H P - P^T H^T||_F after the last trial (eq. 52), exact",
            **NO_RESIDUAL})


def bench_long(N: int = LONG_N, n_trials: int = LONG_TRIALS, memory: bool = False, ilc: dict | None = None,
               slack: float = 2.0) -> list[dict]:
    """Many trials, one repeat: spectral (cost flat in the trials) against Toeplitz (J^2 / 2 products),
    the Toeplitz run stopped after ``slack`` times the spectral run's seconds (a lower bound then)."""
    return bench_ilc("adaptive_poilc_long", vehicle_setup(N), n_trials, 1, memory, ilc,  # spectral runs first
                     deadline={"toeplitz": lambda done: slack * done["spectral"]})


def run_benchmarks(sizes: Sequence[int], n_trials: int, repeats: int, *, large: bool = False, memory: bool = True,
                   literal_max_n: int = 2000, budget: float | None = 150.0, nonlinear: bool = True,
                   log: Callable = lambda msg: None) -> pd.DataFrame:
    """Every case at every size (P0 = I: literal probed above ``literal_max_n / 2``); with ``large`` the
    N = 10^4 block and the many-trials row (:func:`bench_long`); the table."""
    vehicle, scenario = _scenario()
    ilc, rows = dict(scenario.ilc), []
    for N in sizes:
        log(f"[bench] N={N}: markov, response, classical and adaptive POILC")
        setup = vehicle_setup(int(N), vehicle=vehicle, scenario=scenario)
        rows += bench_vectors(setup, repeats, memory)
        rows += bench_ilc("classical_poilc", setup, n_trials, repeats, memory, ilc)
        rows += (ad := bench_ilc("adaptive_poilc", setup, n_trials, repeats, memory, ilc, literal_max_n,
                                 budget=budget, notes=NO_RESIDUAL))
        p0i = bench_ilc("adaptive_poilc_p0_identity", setup, n_trials, repeats, memory and ["svd_general"], ilc,
                        literal_max_n // 2, budget=budget)
        p0i[0]["peak_memory_mib"] = ad[0]["peak_memory_mib"]  # the literal P0 = I run allocates as P0 = 0
        rows += p0i
    rows += bench_nonlinear(n_trials, repeats) if nonlinear else []
    if large:
        log(f"[bench] N={LARGE_N} and N={LONG_N} with {LONG_TRIALS} trials")
        rows += bench_large(n_trials, memory, ilc) + bench_long(ilc=ilc)
    return pd.DataFrame(rows, columns=COLUMNS)


def cost_sweep(sizes: Sequence[int], n_trials: int, repeats: int, ilc: dict | None = None,
               log: Callable = lambda msg: None) -> pd.DataFrame:
    """Cost against N of classical and adaptive POILC: per (method, implementation, N) ``seconds`` (whole
    run, median of the side-by-side repeats), ``setup_seconds`` (``reset``), ``per_trial_seconds``."""
    vehicle, scenario = _scenario()
    ilc, rows = dict(scenario.ilc) if ilc is None else ilc, []
    for N in sizes:
        log(f"N = {N}")
        setup = vehicle_setup(int(N), vehicle=vehicle, scenario=scenario)
        for method, case in (("classical POILC", "classical_poilc"), ("adaptive POILC", "adaptive_poilc")):
            rows += [{"method": method, **r} for r in bench_ilc(case, setup, n_trials, repeats, False, ilc, 10**9)]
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
        p, logc = (np.polyfit(np.log(g[x].to_numpy(float)), np.log(g[y].to_numpy(float)), 1)
                   if len(g) >= 2 else (np.nan, np.nan))
        rows.append({**dict(zip(by, key if isinstance(key, tuple) else (key,))), "exponent": float(p),
                     "log_coefficient": float(logc), "n_sizes": len(g)})
    return pd.DataFrame(rows)


def _round_sig(x, digits: int = 6):
    return float(f"{x:.{digits}g}") if isinstance(x, (float, np.floating)) and np.isfinite(x) and x != 0 else x


def dt_convergence(dt_values: Sequence[float], horizon: float, n_trials: int, variant: str = "paper",
                   implementation: str = "fast", vehicle=None, scenario=None) -> pd.DataFrame:
    """Adaptive (fast path) and classical POILC against ``dt``, same horizon: per ``dt`` N, ``||e_0||``, the
    final ``||e_n|| / ||e_0||``, the first trial with ``||e_j|| <= 1e-2 ||e_0||`` (NaN: never); 6 digits."""
    from supercav.ilc.poilc import ClassicalPOILC
    from supercav.ilc.trials import run_trials
    from supercav.studies.experiments import adaptive_from_scenario
    from supercav.vehicle.scenario import build_vehicle_ilc

    vehicle, scenario = (vehicle, scenario) if vehicle is not None and scenario is not None else _scenario()
    ilc, rows = dict(scenario.ilc), []
    for dt in dt_values:
        setup = build_vehicle_ilc(vehicle, variant, scenario, dt=float(dt), horizon=float(horizon))
        alg = adaptive_from_scenario(setup, ilc, implementation=implementation, name="adaptive POILC")
        ad = run_trials(alg, setup.problem, n_trials).error_norms
        cl = run_trials(ClassicalPOILC(ilc["w"], implementation="fast"), setup.problem, n_trials).error_norms
        first = [float(np.argmax(en <= 1e-2 * en[0])) if np.any(en <= 1e-2 * en[0]) else np.nan for en in (ad, cl)]
        rows.append({"dt_s": float(dt), "N": setup.problem.N, "e0_norm": float(ad[0]),
                     "h_l": float(setup.H.h_column[0]), "sigma_max": float(setup.H.norm2()),
                     "adaptive_final_ratio": float(ad[-1] / ad[0]), "adaptive_trials_to_1e-2": first[0],
                     "classical_final_ratio": float(cl[-1] / cl[0]), "classical_trials_to_1e-2": first[1],
                     "n_trials": int(n_trials), "fast_path": alg.fast_state.path if alg.fast_state else "literal"})
    return pd.DataFrame(rows).apply(lambda col: col.map(_round_sig) if col.dtype.kind == "f" else col)
