"""Figures of notebook 08 (the ILC on the nonlinear vehicle)."""

from __future__ import annotations

import textwrap

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["nominal_figure", "noise_floor_figure", "initial_condition_figure", "limits_figure",
           "no_data_note", "EXITED_AT_TRIAL_0"]

_STYLE = {("proposed", "lti"): ("C0", "-"), ("proposed", "ltv"): ("C0", "--"),
          ("norm-optimal", "lti"): ("C1", "-"), ("norm-optimal", "ltv"): ("C1", "--"),
          ("model-free gradient", "none"): ("C2", "-"),
          ("constrained norm-optimal", "lti"): ("C3", "-"),
          ("constrained norm-optimal (box + rate, QP)", "lti"): ("C3", "-"),
          ("proposed (clipped)", "lti"): ("C0", ":"), ("norm-optimal (clipped)", "lti"): ("C1", ":")}


def _exit_panel(ax, runs, dt: float, alpha_bound: float, title: str, label=None) -> None:
    """Trial 0's |alpha| of each run (``label(spec)``; None: the first run, for runs sharing trial 0)
    up to the sample where it leaves the model's domain |alpha| <= alpha_bound (NaN from there on)."""
    exits = []
    for i, (spec, res, _) in enumerate(runs if label else runs[:1]):
        alpha = np.asarray(res.plant_info["trajectory"]["x"], dtype=float)[:, 0]
        bad = ~np.isfinite(alpha)
        exits.append(k := int(np.argmax(bad)) if bad.any() else alpha.size)
        ax.plot(dt * np.arange(k), np.abs(alpha[:k]), color=f"C{i % 10}",
                label=label(spec) if label else "trial 0 (u_0 = 0)")
        ax.axvline(k * dt, color=f"C{i % 10}", ls=":", lw=1)
    ax.axhline(alpha_bound, color="k", ls="--", lw=1, label=f"domain |alpha| <= {alpha_bound:g} rad", gid="reference")
    k0, k1 = min(exits), max(exits)
    ax.set(xlabel="t (s) of trial 0; dotted: the sample where it leaves the domain", ylabel="|alpha| (rad)")
    ks, ts = (f"{k0}", f"{k0 * dt:.3g}") if k0 == k1 else (f"{k0}-{k1}", f"{k0 * dt:.3g}-{k1 * dt:.3g}")
    ax.set_title(f"{title}:\ntrial 0 leaves the model's domain at sample{'s' * (k0 < k1)} {ks} (t = {ts} s)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _exit_note(fig) -> float:
    """Why every run left the domain on trial 0, below the axes; returns the layout's bottom."""
    text = textwrap.fill("Every run left the model's domain on trial 0, which applies no ILC input (u_0 = 0): the fin "
                         "LQR loop alone diverges, so no ILC update ran (row B0).", int(15 * fig.get_figwidth()))
    fig.text(0.01, 0.01, text, fontsize=8, color="tab:red", va="bottom")
    return (0.3 + 0.15 * text.count("\n")) / fig.get_figheight()


def nominal_figure(runs, amplitudes, variant: str, dt: float, alpha_bound: float, rounding: float = 1e-12):
    """||e_j|| against plant experiments (probes counted) per method and model, one panel per amplitude;
    trial 0's |alpha| where every run of a panel left the domain there (dt in s, alpha_bound in rad).

    A norm at or below the rounding level ``rounding`` ||e_0|| (relative; the studies' NONLINEAR_ROUNDING)
    is rounding noise: it is drawn at that level, and the band below it is shaded, so that no CPU's
    digits of the noise are drawn as data.
    """
    fig, axes = plt.subplots(1, len(amplitudes), figsize=(11, 4.2), squeeze=False)
    exited = False
    for ax, amp in zip(axes[0], amplitudes):
        panel = [run for run in runs if run[0].variant == variant and run[0].level == amp]
        if panel and all(res.diverged_at == 0 for _, res, _ in panel):
            exited = True
            _exit_panel(ax, panel, dt, alpha_bound, f"{variant}, {amp:g} rad/s")
            continue
        level = max((rounding * float(res.error_norms[0]) for _, res, _ in panel), default=0.0)
        for spec, res, extra in panel:
            color, ls = _STYLE.get((spec.method, spec.model), ("k", ":"))
            ax.plot(res.experiments + extra, np.maximum(res.error_norms, level), color=color, ls=ls,
                    label=f"{spec.method} ({spec.model})" + (" diverged" if res.diverged_at is not None else ""))
        if level > 0:
            ax.axhspan(level / 10, level, color="0.85", zorder=0, gid="reference",
                       label=f"rounding level ({rounding:g} ||e_0||): noise drawn at it")
        ax.set(yscale="log", xlabel="plant experiments (trials + probes)", ylabel="||e_j|| (rad/s)",
               title=f"{variant}: command amplitude {amp:g} rad/s")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout(rect=(0, _exit_note(fig) if exited else 0, 1, 1))
    return fig


def no_data_note(ax, text: str) -> None:
    """Write why the axes ``ax`` holds no data, inside it (an empty axes never goes unexplained).

    Reference lines (limits, sigma sqrt(N)) are not data: they carry ``gid="reference"``.
    """
    ax.text(0.5, 0.5, textwrap.fill(text, 48), transform=ax.transAxes, ha="center", va="center",
            fontsize=8, color="tab:red", gid="no-data-note",
            bbox={"facecolor": "white", "edgecolor": "tab:red", "alpha": 0.9, "boxstyle": "round"})


#: Why an axes of a paper-variant figure is empty: trial 0 already left the domain (row B0).
EXITED_AT_TRIAL_0 = ("No data: every run left the model's domain on trial 0, which applies no ILC input "
                     "(u_0 = 0): the fin LQR loop alone diverges, so no ILC update ran (row B0).")

#: Colour of each condition and line style of each floor in :func:`noise_floor_figure`.
_CONDITION_COLORS = {"noise": "C0", "noise_qfilter": "C1"}


def noise_floor_figure(summary, variant: str, N: int):
    """Error floor against sigma, with and without the Q-filter, next to sigma sqrt(N): one panel
    per method (small multiples: at most five series each).

    Colour: without (C0) or with (C1) the Q-filter; solid: the measured floor; dotted with squares:
    the true floor (the learnt inputs replayed on the noise-free loop, column ``true_floor``). A panel
    without a finite floor says why in the axes.
    """
    s = summary[(summary["variant"] == variant) & summary["condition"].isin(["noise", "noise_qfilter"])]
    methods = sorted(s["method"].unique()) or ["(no runs)"]
    fig, axes = plt.subplots(1, len(methods), figsize=(3.9 * len(methods) + 0.6, 4.4), squeeze=False,
                             sharey=True)
    sig = np.array(sorted(s["level"].unique()))
    for ax, method in zip(axes[0], methods):
        drawn = False
        for cond, g in s[s["method"] == method].groupby("condition", sort=True):
            color, q = _CONDITION_COLORS.get(cond, "k"), " + Q-filter" if cond == "noise_qfilter" else ""
            gm = g.groupby("level")["floor"].mean()
            if np.isfinite(gm.to_numpy()).any():
                ax.plot(gm.index, gm.to_numpy(), color=color, marker="o", ls="-", label=f"measured{q}")
                drawn = True
            if "true_floor" in g and g["true_floor"].notna().any():
                gt = g.groupby("level")["true_floor"].mean()
                ax.plot(gt.index, gt.to_numpy(), color=color, marker="s", ls=":", label=f"true error{q}")
        if sig.size:
            ax.plot(sig, sig * np.sqrt(N), "k--", lw=1, label="sigma sqrt(N) (noise alone)", gid="reference")
        if not drawn:
            exited = (s[s["method"] == method]["diverged_at"] == 0).all() and len(s)
            no_data_note(ax, EXITED_AT_TRIAL_0 if exited else "No data: no finite error floor in these runs.")
        ax.set(xscale="log", yscale="log", xlabel="noise sigma on q (rad/s)", title=method)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("floor of ||e_j|| (rad/s), mean over seeds")
    fig.suptitle(f"{variant}: error floor against measurement noise", fontsize=11)
    fig.tight_layout()
    return fig


def initial_condition_figure(runs, variant: str, dt: float, alpha_bound: float):
    """||e_j|| per seed under initial-condition error; trial 0's |alpha| if every run left the domain there."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    runs = [run for run in runs if run[0].variant == variant and run[0].condition == "initial_condition"]
    if runs and all(res.diverged_at == 0 for _, res, _ in runs):
        _exit_panel(ax, runs, dt, alpha_bound, f"{variant}, initial state drawn about trim",
                    label=lambda spec: f"{spec.method}, seed {spec.seed}")
        fig.tight_layout(rect=(0, _exit_note(fig), 1, 1))
        return fig
    seen = set()
    for spec, res, extra in runs:
        color, _ = _STYLE.get((spec.method, spec.model), ("k", ":"))
        label = spec.method if spec.method not in seen else None
        seen.add(spec.method)
        ax.plot(res.experiments + extra, res.error_norms, color=color, alpha=0.8, label=label)
    ax.set(yscale="log", xlabel="plant experiments (trials + probes)", ylabel="||e_j|| (rad/s)",
           title=f"{variant}: initial state drawn about trim each trial (one line per seed)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def limits_figure(runs, setup, limits, variant: str):
    """Applied cavitator deflection of the last trial against its limits, and ||e_j||.

    A method and its clipped run share a colour; the clipped one is dashed. Where every run left the
    model's domain on trial 0 (no ILC trial ran), each axes says so instead of showing trial 0.
    """
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.4))
    t = setup.t_full[:-1]
    mine = [run for run in runs if run[0].variant == variant and run[0].condition == "input_limits"
            and run[1].plant_info is not None]
    exited = bool(mine) and all(res.diverged_at == 0 for _, res, _ in mine)
    for spec, res, extra in ([] if exited else mine):
        color, ls = _STYLE.get((spec.method, spec.model), ("k", "-"))
        ls = "--" if spec.method.endswith("(clipped)") else "-"
        if "trajectory" in res.plant_info:
            ax0.plot(t, res.plant_info["trajectory"]["delta_c"], color=color, ls=ls, label=spec.method)
        ax1.plot(res.experiments + extra, res.error_norms, color=color, ls=ls, label=spec.method)
    for sgn in (1, -1):
        ax0.axhline(sgn * limits.delta_c_max, color="k", ls=":", lw=1, gid="reference")
    ax0.set(xlabel="t (s)", ylabel="applied delta_c (rad)",
            title=f"{variant}: last trial's cavitator deflection,\nlimit +-{limits.delta_c_max:g} rad (dotted)")
    ax1.set(xlabel="plant experiments", ylabel="||e_j|| (rad/s)", title="error with the plant saturating")
    if len(t):
        ax0.set_xlim(t[0], t[-1])
    for ax in (ax0, ax1):
        ax.grid(alpha=0.3, which="both")
        if exited or not mine:
            no_data_note(ax, EXITED_AT_TRIAL_0 if exited else "No data: no input-limit runs of this variant.")
    if ax1.lines:
        ax1.set_yscale("log")
    if ax1.lines:  # one legend for both panels (same colours and styles), outside the data
        ax1.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    return fig
