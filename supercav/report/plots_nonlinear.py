"""Figures of notebook 08 (the ILC on the nonlinear vehicle)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["nominal_figure", "noise_floor_figure", "initial_condition_figure", "limits_figure"]

_STYLE = {("proposed", "lti"): ("C0", "-"), ("proposed", "ltv"): ("C0", "--"),
          ("norm-optimal", "lti"): ("C1", "-"), ("norm-optimal", "ltv"): ("C1", "--"),
          ("model-free gradient", "none"): ("C2", "-"),
          ("constrained norm-optimal", "lti"): ("C3", "-"),
          ("constrained norm-optimal (box + rate, QP)", "lti"): ("C3", "-"),
          ("proposed (clipped)", "lti"): ("C0", ":"), ("norm-optimal (clipped)", "lti"): ("C1", ":")}


def nominal_figure(runs, amplitudes, variant: str):
    """||e_j|| against plant experiments (probes counted) per method and model, one panel per amplitude."""
    fig, axes = plt.subplots(1, len(amplitudes), figsize=(11, 4.2), squeeze=False)
    for ax, amp in zip(axes[0], amplitudes):
        for spec, res, extra in runs:
            if spec.variant != variant or spec.level != amp:
                continue
            color, ls = _STYLE.get((spec.method, spec.model), ("k", ":"))
            ax.plot(res.experiments + extra, res.error_norms, color=color, ls=ls,
                    label=f"{spec.method} ({spec.model})" + (" diverged" if res.diverged_at is not None else ""))
        ax.set_yscale("log")
        ax.set_xlabel("plant experiments (trials + probes)")
        ax.set_ylabel("||e_j|| (rad/s)")
        ax.set_title(f"{variant}: command amplitude {amp:g} rad/s")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def noise_floor_figure(summary, variant: str, N: int):
    """Error floor against sigma, with and without the Q-filter, next to sigma sqrt(N).

    Solid and dashed: the measured floor; dots: the true floor of the proposed method (its
    learnt inputs replayed on the noise-free loop, column ``true_floor``).
    """
    fig, ax = plt.subplots(figsize=(7, 4.2))
    s = summary[(summary["variant"] == variant) & summary["condition"].isin(["noise", "noise_qfilter"])]
    for (method, cond), g in s.groupby(["method", "condition"], sort=True):
        q = " + Q-filter" if cond == "noise_qfilter" else ""
        gm = g.groupby("level")["floor"].mean()
        ax.plot(gm.index, gm.to_numpy(), marker="o", ls="-" if cond == "noise" else "--", label=f"{method}{q} (measured)")
        if "true_floor" in g and g["true_floor"].notna().any():
            gt = g.groupby("level")["true_floor"].mean()
            ax.plot(gt.index, gt.to_numpy(), marker="s", ls=":", label=f"{method}{q} (true error)")
    sig = np.array(sorted(s["level"].unique()))
    if sig.size:
        ax.plot(sig, sig * np.sqrt(N), "k:", label="sigma sqrt(N) (noise alone)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("noise sigma on q (rad/s)")
    ax.set_ylabel("floor of ||e_j|| (rad/s), mean over seeds")
    ax.set_title(f"{variant}: error floor against measurement noise")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def initial_condition_figure(runs, variant: str):
    """||e_j|| per seed under initial-condition error."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    seen = set()
    for spec, res, extra in runs:
        if spec.variant != variant or spec.condition != "initial_condition":
            continue
        color, _ = _STYLE.get((spec.method, spec.model), ("k", ":"))
        label = spec.method if spec.method not in seen else None
        seen.add(spec.method)
        ax.plot(res.experiments + extra, res.error_norms, color=color, alpha=0.8, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("plant experiments (trials + probes)")
    ax.set_ylabel("||e_j|| (rad/s)")
    ax.set_title(f"{variant}: initial state drawn about trim each trial (one line per seed)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def limits_figure(runs, setup, limits, variant: str):
    """Applied cavitator deflection of the last trial against its limits, and ||e_j||."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    t = setup.t_full[:-1]
    for spec, res, extra in runs:
        if spec.variant != variant or spec.condition != "input_limits" or res.plant_info is None:
            continue
        color, _ = _STYLE.get((spec.method, spec.model), ("k", ":"))
        if "trajectory" in res.plant_info:
            ax0.plot(t, res.plant_info["trajectory"]["delta_c"], color=color, label=spec.method)
        ax1.plot(res.experiments + extra, res.error_norms, color=color, label=spec.method)
    for sgn in (1, -1):
        ax0.axhline(sgn * limits.delta_c_max, color="k", ls=":", lw=1)
    ax0.set_xlabel("t (s)")
    ax0.set_ylabel("applied delta_c (rad)")
    ax0.set_title(f"{variant}: last trial's cavitator deflection, limit +-{limits.delta_c_max:g} rad")
    ax1.set_yscale("log")
    ax1.set_xlabel("plant experiments")
    ax1.set_ylabel("||e_j|| (rad/s)")
    ax1.set_title("error with the plant saturating")
    for ax in (ax0, ax1):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
