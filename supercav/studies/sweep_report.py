"""Reading, summarising and plotting the committed sweep results (notebook 09).

The sweeps themselves run with ``python -m supercav sweep`` (:mod:`supercav.runner.sweep`); they are
too long for ``reproduce``, which only reads their committed ``reports/sweeps/NAME/``
(``results.csv``, or ``results_partial.csv`` while tasks are missing, and ``manifest.json``).
:func:`sweep_status` says for each sweep how complete it is, when it last ran and whether its
inputs (sweep file, scenario, vehicle) are still the ones it ran with.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from supercav.studies.sweep_tasks import SWEEP_STATUS, SweepContext
from supercav.validation import load_json

__all__ = ["SWEEP_STATUS", "SWEEPS", "read_results", "read_manifest", "sweep_status", "age_text",
           "design_map_summary", "case2_summary", "prop1_summary", "prop1_verdict", "design_map_figure",
           "case2_figure", "prop1_shift_figure", "w_range_text", "verdict_grid_summary", "verdict_grid_peers_summary",
           "verdict_grid_shift_summary", "verdict_grid_figure"]

#: The committed sweeps, in the order the notebook shows them.
SWEEPS = ("design_map", "case2_n300", "case2_n2000", "prop1_shift", "prop1_random", "prop1_lti",
          "prop1_worst", "prop1_adversarial", "verdict_grid", "verdict_grid_peers", "verdict_grid_shift")


def read_manifest(sweeps_dir: str | Path, name: str) -> dict | None:
    """``manifest.json`` of a sweep, or None when it never ran."""
    path = Path(sweeps_dir) / name / "manifest.json"
    return load_json(path) if os.path.lexists(path) else None  # a regular file, bounded (untrusted)


def read_results(sweeps_dir: str | Path, name: str) -> pd.DataFrame | None:
    """The sweep's table: ``results.csv``, else the finished part (``results_partial.csv``)."""
    d = Path(sweeps_dir) / name
    for file in ("results.csv", "results_partial.csv"):
        if (d / file).is_file():
            return pd.read_csv(d / file)
    return None


def _fingerprint(root: Path, scenario_file: str, vehicle_file: str) -> str | None:
    """:attr:`~supercav.studies.sweep_tasks.SweepContext.fingerprint` of the files as they are now."""
    files = [root / rel for rel in (scenario_file, vehicle_file)]
    if not all(p.is_file() for p in files):
        return None
    return SweepContext(*(p.read_text(encoding="utf-8") for p in files), scenario_file, vehicle_file).fingerprint


def sweep_status(sweeps_dir: str | Path, root: str | Path, names=SWEEPS) -> pd.DataFrame:
    """One row per sweep: tasks done, complete, last run (UTC), inputs current or changed.

    ``current`` is True when the sweep file and the scenario and vehicle files hash to what
    the sweep ran with: the committed table is then what a rerun would give.
    """
    root = Path(root)
    rows = []
    for name in names:
        m = read_manifest(sweeps_dir, name)
        if m is None:
            rows.append(SWEEP_STATUS.row((name, np.nan, 0, False, "never run", False, np.nan, np.nan)))
            continue
        sweep_file = root / m["sweep_file"]
        file_ok = sweep_file.is_file() and hashlib.sha256(sweep_file.read_bytes()).hexdigest() == m["sweep_file_sha256"]
        inputs_ok = _fingerprint(root, m["scenario_file"], m["vehicle_file"]) == m["inputs_fingerprint"]
        ts = m.get("task_seconds") or {}
        rows.append(SWEEP_STATUS.row((name, m["n_tasks"], m["n_done"], m["complete"], m["last_run"]["finished_utc"],
                                      bool(file_ok and inputs_ok), ts.get("mean", np.nan), ts.get("sum", np.nan))))
    return pd.DataFrame(rows, columns=SWEEP_STATUS.names)


def age_text(finished_utc: str, now: _dt.datetime | None = None) -> str:
    """How long ago a sweep finished, e.g. ``"3.2 h ago"`` (not for tables: it changes)."""
    if finished_utc == "never run":
        return finished_utc
    then = _dt.datetime.strptime(finished_utc, "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=_dt.timezone.utc)
    now = _dt.datetime.now(_dt.timezone.utc) if now is None else now
    hours = (now - then).total_seconds() / 3600
    return f"{hours:.1f} h ago" if hours < 48 else f"{hours / 24:.1f} days ago"


# --------------------------------------------------------------------------------------
# summaries
# --------------------------------------------------------------------------------------
def design_map_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (variant, dt): points, indefinite, classical stalls (overall / indefinite /
    definite designs), adaptive final ratio (median, worst) and monotone runs."""
    rows = []
    for (variant, dt), g in df.groupby(["variant", "dt"], sort=True):
        ind = g["indefinite"].astype(bool)
        st = g["classical_stalls"].astype(bool)
        rows.append({"variant": variant, "dt_s": dt, "N": int(g["N"].iloc[0]), "points": len(g),
                     "indefinite": int(ind.sum()), "classical_stalls": int(st.sum()),
                     "stalls_if_indefinite": int((st & ind).sum()),
                     "stalls_if_definite": int((st & ~ind).sum()),
                     "adaptive_final_ratio_median": float(g["adaptive_final_ratio"].median()),
                     "adaptive_final_ratio_worst": float(g["adaptive_final_ratio"].max()),
                     "adaptive_monotone": int(g["adaptive_monotone"].astype(bool).sum())})
    return pd.DataFrame(rows)


def case2_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (variant, N): draws, the ||Delta|| distribution, monotone runs, final ratios, eq. (60)."""
    rows = []
    for (variant, N), g in df.groupby(["variant", "N"], sort=True):
        dn = g["delta_norm"]
        below = g[dn < 1.0]
        rows.append({"variant": variant, "N": int(N), "draws": len(g), "causal": int(g["causal"].sum()),
                     "delta_median": float(dn.median()), "delta_p95": float(dn.quantile(0.95)),
                     "delta_max": float(dn.max()), "frac_below_0.2": float((dn < 0.2).mean()),
                     "frac_below_1": float((dn < 1.0).mean()),
                     "monotone_if_below_1": f"{int(below['monotone'].sum())} of {len(below)}",
                     "final_ratio_median": float(g["final_ratio"].median()),
                     "final_ratio_worst": float(g["final_ratio"].max()),
                     "eq60_violating_runs": int((g["eq60_violations"] > 0).sum())})
    return pd.DataFrame(rows)


def prop1_summary(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Per (variant, N, family): Deltas tried, of them causal with ||Delta|| < 1, the
    counterexamples among those (a rise of ||e_j||) and the worst ratio found, with its Delta."""
    df = pd.concat([f.assign(sweep=name) for name, f in frames.items() if f is not None],
                   ignore_index=True)
    rows = []
    for (variant, N, fam), g in df.groupby(["variant", "N", "condition"], sort=True):
        admissible = g[g["causal"].astype(bool) & (g["delta_norm"] < 1.0)]
        worst = g.loc[g["worst_ratio"].idxmax()]
        rows.append({"variant": variant, "N": int(N), "family": fam, "tried": len(g),
                     "causal": bool(g["causal"].all()), "admissible": len(admissible),
                     "counterexamples": int((admissible["n_rises"] > 0).sum()),
                     "worst_ratio_admissible": float(admissible["worst_ratio"].max()) if len(admissible) else np.nan,
                     "worst_ratio": float(worst["worst_ratio"]),
                     "worst_delta": f"{worst['delta_params']}; ||Delta|| = {worst['delta_norm']:.4g}",
                     "eq60_violating_runs": int((g["eq60_violations"] > 0).sum())})
    return pd.DataFrame(rows)


def prop1_verdict(frames: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Per variant: the admissible Deltas tried (causal, ||Delta|| < 1) over every sweep, the
    counterexamples among them and the worst ratio found, with its Delta; and the verdict on
    "||e_j|| decreases for every Delta with ||Delta|| < 1" that follows from the search."""
    df = pd.concat([f for f in frames.values() if f is not None], ignore_index=True)
    rows = []
    for variant, g in df.groupby("variant", sort=True):
        adm = g[g["causal"].astype(bool) & (g["delta_norm"] < 1.0)]
        bad = adm[adm["n_rises"] > 0]
        worst = adm.loc[adm["worst_ratio"].idxmax()]
        m = len(adm)
        verdict = (f"fails: {len(bad)} counterexamples among {m} causal Deltas tried" if len(bad)
                   else f"holds: no counterexample among {m} causal Deltas tried")
        smallest = bad.loc[bad["delta_norm"].idxmin()] if len(bad) else None
        rows.append({"variant": variant, "admissible_tried": m, "counterexamples": len(bad),
                     "smallest_counterexample": ("" if smallest is None else
                                                 f"{smallest['condition']} {smallest['delta_params']}; "
                                                 f"||Delta|| = {smallest['delta_norm']:.4g}; N = {int(smallest['N'])}"),
                     "worst_ratio": float(worst["worst_ratio"]),
                     "worst_delta": (f"{worst['condition']} {worst['delta_params']}; ||Delta|| = "
                                     f"{worst['delta_norm']:.4g}; N = {int(worst['N'])}"),
                     "verdict": verdict})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------
def design_map_figure(df: pd.DataFrame, column: str, title: str, log: bool = True):
    """One panel per (variant, dt): ``column`` over q_pitch_rate x r_fin; indefinite designs
    marked with a dot, classical stalls with a cross."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    variants = sorted(df["variant"].unique(), reverse=True)
    dts = sorted(df["dt"].unique())
    qs, rs = sorted(df["q_pitch_rate"].unique()), sorted(df["r_fin"].unique())
    vals = df[column].to_numpy(float)
    norm = LogNorm(vmin=max(np.nanmin(vals), 1e-12), vmax=np.nanmax(vals)) if log else None
    fig, axes = plt.subplots(len(variants), len(dts), figsize=(4.2 * len(dts), 3.6 * len(variants)),
                             squeeze=False, constrained_layout=True)
    for i, v in enumerate(variants):
        for j, dt in enumerate(dts):
            ax = axes[i, j]
            g = df[(df["variant"] == v) & (df["dt"] == dt)]
            Z = np.full((len(rs), len(qs)), np.nan)
            for _, row in g.iterrows():
                Z[rs.index(row["r_fin"]), qs.index(row["q_pitch_rate"])] = row[column]
            im = ax.imshow(Z, origin="lower", aspect="auto", norm=norm, cmap="viridis")
            for _, row in g.iterrows():
                x, y = qs.index(row["q_pitch_rate"]), rs.index(row["r_fin"])
                if row["indefinite"]:
                    ax.plot(x, y, "o", ms=3, color="white")
                if row["classical_stalls"]:
                    ax.plot(x, y, "x", ms=6, color="red")
            ax.set_xticks(range(len(qs)), [f"{q:g}" for q in qs], rotation=90, fontsize=7)
            ax.set_yticks(range(len(rs)), [f"{r:g}" for r in rs], fontsize=7)
            ax.set_title(f"{v}, dt = {dt:g} s (N = {int(g['N'].iloc[0])})", fontsize=9)
            if i == len(variants) - 1:
                ax.set_xlabel("q_pitch_rate (s²/rad²)")
            if j == 0:
                ax.set_ylabel("r_fin (1/rad²)")
    fig.colorbar(im, ax=axes, shrink=0.8, label=column)
    fig.suptitle(title + "  (o: H + Hᵀ indefinite, x: classical POILC stalls)", fontsize=10)
    return fig


def case2_figure(frames: dict[str, pd.DataFrame]):
    """||Delta|| histograms and final ratio against ||Delta||, per variant and N."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for name, df in frames.items():
        if df is None:
            continue
        for v, g in df.groupby("variant", sort=True):
            label = f"{v}, N = {int(g['N'].iloc[0])} ({len(g)} draws)"
            axes[0].hist(g["delta_norm"], bins=40, histtype="step", density=True, label=label)
            axes[1].loglog(g["delta_norm"], g["final_ratio"], ".", ms=2, label=label)
    axes[0].axvline(0.2, color="k", ls="--", lw=0.8)
    axes[0].set_xlabel("||Δ||₂")
    axes[0].set_ylabel("density")
    axes[0].set_title("10 % parameter perturbations: ||Δ||₂ (eq. (63) bound 0.2 dashed)")
    axes[1].set_xlabel("||Δ||₂")
    axes[1].set_ylabel("||e_n|| / ||e_0||")
    axes[1].set_title("final ratio per draw")
    for ax in axes:
        ax.legend(fontsize=7)
    return fig


def prop1_shift_figure(df: pd.DataFrame):
    """Worst ratio ||e_(j+1)|| / ||e_j|| against ||Delta|| for Delta = c S^k, per variant, N, sign."""
    import matplotlib.pyplot as plt

    keys = sorted({(v, int(n)) for v, n in zip(df["variant"], df["N"])}, reverse=True)
    fig, axes = plt.subplots(len(keys), 2, figsize=(10, 2.8 * len(keys)), squeeze=False,
                             constrained_layout=True, sharex=True)
    shifts = sorted(df["shift"].unique())
    cmap = plt.get_cmap("viridis")
    for i, (v, N) in enumerate(keys):
        for j, sign in enumerate((-1, 1)):
            ax = axes[i, j]
            g = df[(df["variant"] == v) & (df["N"] == N) & (df["sign"] == sign)]
            for n, k in enumerate(shifts):
                h = g[g["shift"] == k].sort_values("level")
                ax.plot(h["level"], h["worst_ratio"], "-o", ms=2, lw=0.8,
                        color=cmap(n / max(1, len(shifts) - 1)), label=f"k = {k}" if i == 0 and j == 1 else None)
            ax.axhline(1.0, color="k", lw=0.8)
            ax.axvline(1.0, color="grey", ls="--", lw=0.8)
            ax.set_yscale("log")
            ax.set_title(f"{v}, N = {N}, c = {'-' if sign < 0 else '+'}||Δ||", fontsize=9)
            ax.set_ylabel("worst ||e_(j+1)|| / ||e_j||")
    for ax in axes[-1]:
        ax.set_xlabel("||Δ||₂ = |c|")
    axes[0, 1].legend(fontsize=6, ncol=2, loc="upper left")
    fig.suptitle("Proposition 1 search, Δ = c S^k: above 1 = the error rose (a counterexample when ||Δ|| < 1)",
                 fontsize=10)
    return fig


# --------------------------------------------------------------------------------------
# verdict grid (issue 30): every verdict over its space
# --------------------------------------------------------------------------------------
def w_range_text(w, holds) -> str:
    """Where a fact holds on a sorted w grid: ``"all w"``, ``"none"`` or its runs of grid points.

    Examples
    --------
    >>> w_range_text([1e-3, 1e-2, 1e-1, 1.0], [True, True, False, True])
    '0.001 <= w <= 0.01; w = 1'
    >>> w_range_text([1e-3, 1e-2], [True, True]), w_range_text([1e-3, 1e-2], [False, False])
    ('all w', 'none')
    """
    w, holds = np.asarray(w, dtype=float), np.asarray(holds, dtype=bool)
    if holds.all():
        return "all w"
    if not holds.any():
        return "none"
    parts, start = [], None
    for i, h in enumerate(np.append(holds, False)):
        if h and start is None:
            start = i
        elif not h and start is not None:
            lo, hi = w[start], w[i - 1]
            parts.append(f"w = {lo:.2g}" if start == i - 1 else f"{lo:.2g} <= w <= {hi:.2g}")
            start = None
    return "; ".join(parts)


def _qd_ordered(g: pd.DataFrame) -> pd.Series:
    """Claim C5 per row: the final ratio strictly decreases as the Q_d scale grows (P_0 = 0 rows)."""
    cols = sorted((c for c in g.columns if c.startswith("final_ratio_qd_") and not c.endswith("_below")),
                  key=lambda c: float(c.rsplit("_", 1)[1]))
    vals = g[cols].to_numpy(float)
    return pd.Series(np.all(np.diff(vals, axis=1) < 0, axis=1), index=g.index)


def verdict_grid_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (variant, method, horizon, mu/bound): where over w the run reaches 1e-3 of ||e_0||, ends below
    1e-2 of it, stalls (fixed point), rises, has ||e_2|| < ||e_0|| (C6) and, for P_0 = 0, keeps C5's order."""
    rows = []
    df = df.assign(mu_fraction=df["mu_fraction"].fillna(-1.0))
    for (variant, method, horizon, mu), g in df.groupby(["variant", "method", "horizon", "mu_fraction"], sort=True):
        g = g.sort_values("w")
        final = g["final_ratio"].fillna(g["final_ratio_below"])
        e2 = g["e2_ratio"].fillna(g["e2_ratio_below"])
        rows.append({"variant": variant, "method": method, "horizon_s": float(horizon), "N": int(g["N"].iloc[0]),
                     "mu_fraction": np.nan if mu < 0 else mu, "points": len(g),
                     "reaches_1e-3": w_range_text(g["w"], g["trials_to_1e-3"].notna()),
                     "final_below_1e-2": w_range_text(g["w"], final < 1e-2),
                     "stalls": w_range_text(g["w"], g["stalls"].astype(bool)),
                     "rises": w_range_text(g["w"], g["rises"] > 0),
                     "e2_below_e0": w_range_text(g["w"], e2 < 1.0),
                     "qd_order_c5": (w_range_text(g["w"], _qd_ordered(g)) if g["final_ratio_qd_1"].notna().any()
                                     or g["final_ratio_qd_1_below"].notna().any() else "")})
    return pd.DataFrame(rows)


def verdict_grid_peers_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (variant, method, tuning): trials to 1e-3 of ||e_0|| at each horizon (empty: never in the run) and
    whether H + H^T is indefinite there (claim C11's premise)."""
    t = df.assign(col=df["horizon"].map(lambda h: f"trials_to_1e-3_at_{h:g}s"))
    wide = t.pivot_table(index=["variant", "method", "tuning"], columns="col", values="trials_to_1e-3",
                         aggfunc="first", sort=True)
    ind = df.groupby(["variant", "method", "tuning"], sort=True)["indefinite"].agg(
        lambda s: "all horizons" if s.all() else "none" if not s.any() else "some")
    return wide.reindex(ind.index).assign(indefinite=ind).reset_index()


def verdict_grid_shift_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (variant, horizon): runs of Delta = c S^k over w, those whose ||e|| rose (C9 fails on them), those
    violating eq. (60) (C9b) and the P1c counterexamples (a rise with ||Delta|| <= r_cert(t))."""
    rows = []
    for (variant, horizon), g in df.groupby(["variant", "horizon"], sort=True):
        rows.append({"variant": variant, "horizon_s": float(horizon), "N": int(g["N"].iloc[0]), "runs": len(g),
                     "runs_with_a_rise": int((g["rises"] > 0).sum()),
                     "rises_at": w_range_text(*_any_over_w(g, "rises")),
                     "runs_violating_eq60": int((g["eq60_violations"] > 0).sum()),
                     "p1c_counterexamples": int((g["p1c_rises"] > 0).sum()),
                     "r_cert_min": float(g["r_cert_min"].min())})
    return pd.DataFrame(rows)


def _any_over_w(g: pd.DataFrame, column: str):
    by_w = g.groupby("w", sort=True)[column].max()
    return by_w.index.to_numpy(float), (by_w > 0).to_numpy()


def verdict_grid_figure(df: pd.DataFrame, mu_fraction: float = 0.9):
    """Trials to 1e-3 of ||e_0|| against w, one panel per (variant, method), a line per horizon (adaptive
    POILC at ``mu_fraction`` of bound (56)); never reached in the run: an open marker on the top edge."""
    import matplotlib.pyplot as plt

    variants = sorted(df["variant"].unique(), reverse=True)
    methods = [m for m in ("classical POILC", "adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)")
               if m in set(df["method"])]
    n_trials = int(df["n_trials"].max())
    fig, axes = plt.subplots(len(variants), len(methods), figsize=(4.2 * len(methods), 3.3 * len(variants)),
                             squeeze=False, constrained_layout=True, sharex=True, sharey=True)
    horizons = sorted(df["horizon"].unique())
    cmap = plt.get_cmap("viridis")
    for i, v in enumerate(variants):
        for j, m in enumerate(methods):
            ax = axes[i, j]
            g = df[(df["variant"] == v) & (df["method"] == m)]
            if m != "classical POILC":
                g = g[np.isclose(g["mu_fraction"].astype(float), mu_fraction)]
            for n, h in enumerate(horizons):
                s = g[g["horizon"] == h].sort_values("w")
                color = cmap(n / max(1, len(horizons) - 1))
                ax.semilogx(s["w"], s["trials_to_1e-3"], "-o", ms=3, lw=1, color=color, label=f"{h:g} s (N = {int(s['N'].iloc[0])})")
                never = s[s["trials_to_1e-3"].isna()]
                ax.semilogx(never["w"], np.full(len(never), n_trials * (1 + 0.02 * n)), "o", ms=5, mfc="none",
                            color=color)  # stacked by horizon so that none hides another
            ax.axvline(2.5e-7, color="grey", ls="--", lw=0.8)
            ax.set_ylim(0, n_trials * (1.03 + 0.02 * len(horizons)))
            ax.set_title(f"{v}: {m}" + ("" if m == "classical POILC" else f", mu = {mu_fraction:g} x bound"), fontsize=9)
            if i == len(variants) - 1:
                ax.set_xlabel("gain penalty w (eq. (43))")
            if j == 0:
                ax.set_ylabel("trials to 1e-3 ||e_0||")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Trials to 1e-3 of ||e_0|| against w (dashed: the default 2.5e-7; open circles at {n_trials} and "
                 "above: not reached)", fontsize=10)
    return fig
