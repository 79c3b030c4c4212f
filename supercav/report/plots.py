"""Figures of the reproduction. Each function takes computed data and returns a Figure.

Notebooks call these and save the result with :func:`supercav.report.figures.save_figure`; no
computation happens here beyond what drawing needs.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.patches import Patch

__all__ = ["pole_zero_map", "step_responses", "error_norms", "definiteness_map_plot", "tracking_plot", "block_diagram",
           "lqr_vs_ilc_plot", "eigenvalue_figure", "rayleigh_figure", "gi_residual_figure", "p0_effect_figure",
           "w_sensitivity_figure", "legend_off_data", "coinciding", "mark_coinciding", "methods_figure",
           "baselines_figure", "delta_histogram", "delta_horizon_figure", "cost_figure", "dt_convergence_figure"]

VARIANT_COLORS = {"paper": "tab:red", "consistent": "tab:blue"}
CHANNEL_MARKERS = {"cavitator": "s", "fin": "o"}


def pole_zero_map(pz: dict):
    """Pole-zero map: pz[(variant, channel)] = {"poles": array, "zeros": array} (1/s)."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    seen = set()
    for (variant, channel), d in pz.items():
        c = VARIANT_COLORS.get(variant, "k")
        if variant not in seen:
            ax.plot(d["poles"].real, d["poles"].imag, "x", color=c, ms=10, mew=2,
                    label=f"{variant}: poles")
            seen.add(variant)
        ax.plot(d["zeros"].real, d["zeros"].imag, CHANNEL_MARKERS[channel], mfc="none", color=c,
                ms=9, mew=1.5, label=f"{variant}: zero of {channel} -> q")
    ax.axvline(0.0, color="0.5", lw=0.8)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set(xlabel="Re s (1/s)", ylabel="Im s (1/s)", title="Poles and zeros of delta_c -> q and delta_f -> q")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def step_responses(curves: list[dict], title: str):
    """Step responses; curves: dicts with t (s), y, label, variant, optional ls."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for cv in curves:
        ax.plot(cv["t"], cv["y"], color=VARIANT_COLORS.get(cv.get("variant"), None),
                ls=cv.get("ls", "-"), label=cv["label"])
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set(xlabel="time (s)", ylabel="pitch rate q (rad/s)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def singular_values_figure(singular_values: dict, title: str, true_min: dict | None = None):
    """sigma_i / sigma_max against i / N (log axis); ``singular_values``: label -> descending sigma_i.

    Values at or below the double-precision floor ``N eps sigma_max`` are rounding noise and are not
    drawn: the band below the floor is shaded and each curve stops at it. ``true_min``: label ->
    the true sigma_min / sigma_max (extended precision) of a curve that reaches the floor, given in
    its legend entry (it lies far below the axes).
    """
    true_min = true_min or {}
    fig, ax = plt.subplots(figsize=(10.5, 4.4))
    floors = []
    for label, sv in singular_values.items():
        sv = np.asarray(sv, dtype=float)
        floor = sv.size * np.finfo(float).eps  # relative to sigma_max
        floors.append(floor)
        ratio = sv / sv[0]
        shown = np.where(ratio > floor, ratio, np.nan)
        n_below = int(np.sum(ratio <= floor))
        extra = ""
        if n_below:
            extra = f" ({n_below} below the floor"
            if label in true_min and np.isfinite(true_min[label]):
                extra += f"; true sigma_min/sigma_max = {true_min[label]:.2g}"
            extra += ")"
        ax.semilogy(np.arange(1, sv.size + 1) / sv.size, shown, label=label + extra)
    top = max(floors) if floors else np.finfo(float).eps
    ax.axhspan(top * 1e-3, top, color="0.85", zorder=0)
    ax.axhline(top, color="0.4", lw=0.8, ls=":")
    ax.text(0.01, top * 1.6, f"double-precision floor N eps (N <= {round(top / np.finfo(float).eps)}): "
            "below it, rounding noise, not drawn", fontsize=7, color="0.3", transform=ax.get_yaxis_transform())
    ax.set_ylim(bottom=top * 1e-3)
    ax.set(xlabel="i / N", ylabel="sigma_i(H) / sigma_max(H)", title=title)
    legend_off_data(ax, fontsize=7)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def error_norms(series: list[dict], title: str, ylabel: str = "||e_j|| (rad/s)", logy: bool = True,
                xlabel: str = "trial j", unlabelled_lw: float | None = None, legend_outside: bool = False):
    """||e_j|| against trial; series: dicts with trial, value, label, optional color/ls/marker
    (and ``markevery``).

    ``unlabelled_lw``: line width of the series whose label is None (for example many
    parameter draws drawn thin under the labelled cases); None keeps the default width.
    ``legend_outside``: the legend to the right of the axes, off the data.
    """
    fig, ax = plt.subplots(figsize=(10.5, 4.4) if legend_outside else (7, 4.2))
    for s in series:
        ax.plot(s["trial"], s["value"], label=s["label"], color=s.get("color"), ls=s.get("ls", "-"),
                marker=s.get("marker"), ms=4, markevery=s.get("markevery"))
    if logy:
        ax.set_yscale("log")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    legend_off_data(ax, fontsize=8) if legend_outside else ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    if unlabelled_lw is not None:
        for line in ax.lines:
            if line.get_label().startswith("_"):
                line.set_linewidth(unlabelled_lw)
    return fig


def legend_off_data(ax, fontsize: float = 8) -> None:
    """The axes' legend to its right, outside the data (the figure must leave room: tight_layout)."""
    ax.legend(fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


#: Two curves coincide on a log axis when they are within this many decades at nearly every trial.
COINCIDE_DECADES = 0.02
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "<", ">", "*", "h", "d")


def coinciding(a, b, decades: float = COINCIDE_DECADES, share: float = 0.9) -> bool:
    """Whether the positive curves ``a`` and ``b`` (same trials) lie within ``decades`` of each
    other on a log axis at ``share`` or more of the trials where both are finite.

    Examples
    --------
    >>> coinciding([1.0, 0.5, 0.25], [1.0, 0.51, 0.25]), coinciding([1.0, 0.5], [1.0, 0.1])
    (True, False)
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        n = min(a.size, b.size)
        a, b = a[:n], b[:n]
    both = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    if not both.any():
        return False
    close = np.abs(np.log10(a[both]) - np.log10(b[both])) <= decades
    return bool(close.mean() >= share)


def mark_coinciding(series: list[dict], n_marks: int = 8) -> list[dict]:
    """The series with markers staggered along each line (so lines drawn on top of each other
    still show) and, for a line that coincides with an earlier one (:func:`coinciding`), the label
    ending "= same as <name>" (``name``: the earlier series' ``name`` key, else its label)."""
    out = []
    for i, s in enumerate(series):
        n = len(np.asarray(s["value"]))
        step = max(1, n // n_marks)
        s = {**s, "marker": s.get("marker", _MARKERS[i % len(_MARKERS)]),
             "markevery": (min(max(n - 1, 0), (i * step) // max(1, len(series))), step)}
        same = [t.get("name", t["label"]) for t in out if coinciding(t["value"], s["value"])]
        if same:
            s["label"] = f"{s['label']} = same as {same[0]}"
        out.append(s)
    return out


def floor_band(ax, floor: float, label: str) -> None:
    """A grey band from the bottom of the log axes ``ax`` up to ``floor``: the level below which the
    drawn values are not resolved (they are drawn at ``floor``), labelled ``label`` in the legend."""
    ax.axhspan(floor / 10.0, floor, color="0.85", zorder=0, label=label)
    ax.set_ylim(bottom=floor / 10.0)


def methods_figure(series: list[dict], title: str, ylabel: str, floor: tuple[float, str] | None = None):
    """:func:`error_norms` of several methods on one plant: markers staggered along the lines, a
    note on lines that coincide, the legend outside the data. ``floor``: (level, label) of a
    :func:`floor_band` under the lines (values below it drawn at it by the caller)."""
    fig = error_norms([{k: v for k, v in s.items() if k != "name"} for s in mark_coinciding(series)],
                      title, ylabel=ylabel, legend_outside=True)
    if floor is not None:
        floor_band(fig.axes[0], *floor)
    legend_off_data(fig.axes[0], fontsize=7)
    fig.set_size_inches(12, 4.6)
    fig.tight_layout()
    return fig


def baselines_figure(series: list[dict], baselines: list[tuple], title: str):
    """:func:`error_norms` with each baseline's error as a horizontal line (``baselines``: tuples
    (value, label, color, line style)); the legend outside the data."""
    fig = error_norms(series, title, legend_outside=True)
    ax = fig.axes[0]
    for value, label, color, ls in baselines:
        ax.axhline(value, color=color, ls=ls, lw=0.9, label=label)
    legend_off_data(ax, fontsize=7)
    fig.set_size_inches(11.5, 4.6)
    fig.tight_layout()
    return fig


def definiteness_map_plot(df, chosen: tuple[float, float] | None = None, design=None):
    """Map over q-weight and dt, one column of panels per variant.

    Top row: n_positive (eigenvalues of H + H^T > 0). With ``design`` (the rows of
    :func:`supercav.studies.section3.design_point`: q_pitch_rate, dt, classical_final_ratio,
    stalls), a second row shows classical POILC's ||e_n|| / ||e_0|| with "stall" marked.
    """
    variants = list(dict.fromkeys(df["variant"]))
    n_rows = 1 if design is None else 2
    fig, axes = plt.subplots(n_rows, len(variants), figsize=(5.5 * len(variants), 4.2 * n_rows), squeeze=False)

    def axes_grid(ax, sub, qcol, dtcol):
        qs, dts = np.sort(sub[qcol].unique()), np.sort(sub[dtcol].unique())
        ax.set_xticks(range(len(qs)), [f"{q:g}" for q in qs], rotation=45)
        ax.set_yticks(range(len(dts)), [f"{d:g}" for d in dts])
        ax.set(xlabel="fin LQR weight on q (s^2/rad^2)", ylabel="dt (s)")
        if chosen is not None and chosen[0] in qs and chosen[1] in dts:
            ax.plot(np.searchsorted(qs, chosen[0]), np.searchsorted(dts, chosen[1]), "s",
                    mfc="none", mec="r", ms=22, mew=2)
        return qs, dts

    # a count is a category: one colour per count 0..n_max (a colour bar would read 0.25, 0.75, ...)
    n_max = max(1, int(df["n_positive"].max()))
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 1.0, n_max + 1))
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(n_max + 2) - 0.5, cmap.N)
    labels = {0: "def: 0 positive, H + H^T negative definite"} | {
        k: f"{k}+: {k} positive eigenvalue{'s' * (k > 1)}, indefinite" for k in range(1, n_max + 1)}
    for ax, variant in zip(axes[0], variants):
        sub = df[df["variant"] == variant]
        qs, dts = axes_grid(ax, sub, "q_pitch_rate", "dt_s")
        grid = np.zeros((len(dts), len(qs)), dtype=int)
        for _, row in sub.iterrows():
            grid[np.searchsorted(dts, row["dt_s"]), np.searchsorted(qs, row["q_pitch_rate"])] = row["n_positive"]
        ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap, norm=norm)
        for i in range(len(dts)):
            for j in range(len(qs)):
                ax.text(j, i, "def" if grid[i, j] == 0 else f"{grid[i, j]}+", ha="center",
                        va="center", color="w" if grid[i, j] < 0.5 * n_max else "k", fontsize=8)
        ax.set_title(f"{variant}: positive eigenvalues of H + H^T")
    present = sorted({int(n) for n in df["n_positive"]})
    fig.legend(handles=[Patch(fc=colors[k], ec="k", label=labels[k]) for k in present], loc="upper center",
               ncol=len(present), fontsize=8, title="cell label: count of positive eigenvalues of H + H^T")
    if design is not None:
        for ax, variant in zip(axes[1], variants):
            sub = design[design["variant"] == variant]
            qs, dts = axes_grid(ax, sub, "q_pitch_rate", "dt")
            grid = np.full((len(dts), len(qs)), np.nan)
            stall = np.zeros_like(grid, dtype=bool)
            for _, row in sub.iterrows():
                i, j = np.searchsorted(dts, row["dt"]), np.searchsorted(qs, row["q_pitch_rate"])
                grid[i, j] = np.log10(max(row["classical_final_ratio"], 1e-16))
                stall[i, j] = bool(row["stalls"])
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="magma", vmin=-8, vmax=0)
            for i in range(len(dts)):
                for j in range(len(qs)):
                    ax.text(j, i, "stall" if stall[i, j] else f"{grid[i, j]:.0f}", ha="center", va="center",
                            color="k" if grid[i, j] > -4 else "w", fontsize=7)
            ax.set_title(f"{variant}: classical POILC log10 ||e_n||/||e_0||")
            fig.colorbar(im, ax=ax, label="log10 final ratio")
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.5 / fig.get_figheight()))  # room for the legend
    return fig


def tracking_plot(t, r, outputs: list[dict], title: str, note: str | None = None):
    """Pitch rate against the command for several trials (Figure 2); ``note`` is printed below the axes."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(t, r, "k--", lw=1.5, label="command q_com", zorder=3)  # on top of the converged trials
    # plasma up to 0.6: dark blue to orange-red, each line >= 3:1 contrast on white (viridis ends yellow)
    colors = plt.get_cmap("plasma")(np.linspace(0.0, 0.6, max(2, len(outputs))))
    for o, color in zip(outputs, colors):
        ax.plot(t, o["q"], color=color, lw=1.6, label=o["label"])
    ax.set(xlabel="time (s)", ylabel="pitch rate q (rad/s)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if note:
        fig.text(0.01, 0.01, note, fontsize=8, color="tab:red", va="bottom")
    fig.tight_layout(rect=(0, 0.05 if note else 0, 1, 1))
    return fig


def lqr_vs_ilc_plot(t, r, runs: list[dict], title: str):
    """Figure 5: q against the command, and the fin / cavitator inputs, for each run."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    axes[0].plot(t, r, "k--", lw=2, label="command")
    for run in runs:
        axes[0].plot(t, run["q"], label=run["label"], ls=run.get("ls", "-"))
        axes[1].plot(t, run["delta_f"], label=run["label"], ls=run.get("ls", "-"))
        axes[2].plot(t, run["delta_c"], label=run["label"], ls=run.get("ls", "-"))
    axes[0].set_ylabel("q (rad/s)")
    axes[1].set_ylabel("fin delta_f (rad)")
    axes[2].set_ylabel("cavitator delta_c (rad)")
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# Section 3 (notebooks 02 and 03)
def eigenvalue_figure(eigs: dict, title: str, n_top: int = 12):
    """Sorted eigenvalues of H + H^T per label (``eigs[label]``, count > 0 in the legend), zoom on the top ``n_top``."""
    fig, (ax, az) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    styles = ["-", "--", "-.", ":"]
    for i, (label, ev) in enumerate(eigs.items()):
        ev = np.sort(np.asarray(ev))
        npos = int(np.sum(ev > 0))
        ax.plot(np.arange(ev.size), ev, ls=styles[i % 4], lw=1.5, label=f"{label} ({npos} > 0)")
        top = ev[-n_top:]
        az.plot(np.arange(ev.size - top.size, ev.size) - ev.size + 1, top, marker="o", ms=4,
                ls=styles[i % 4], label=label)
    for a in (ax, az):
        a.axhline(0.0, color="k", lw=0.8)
        a.grid(alpha=0.3)
    ax.set(xlabel="index (ascending)", ylabel="eigenvalue of H + H^T", title=title)
    ax.legend(fontsize=8)
    az.set(xlabel=f"index from the largest (0 = largest), top {n_top}", title="zoom: largest eigenvalues")
    az.legend(fontsize=7)
    fig.tight_layout()
    return fig


def rayleigh_figure(series: list[dict], title: str, floor: tuple[float, str] | None = None):
    """|e^T M e| / ||e||^2 against trial, by magnitude (log axis); series: trial, value, label, color, ls.
    ``floor``: (level, label): magnitudes below the level are drawn at it, over a :func:`floor_band`."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for s in series:
        v = np.abs(np.asarray(s["value"], dtype=float))
        if floor is not None:
            v = np.where(np.isnan(v), v, np.maximum(v, floor[0]))
        ax.plot(s["trial"], v, label=s["label"], color=s.get("color"), ls=s.get("ls", "-"))
    if floor is not None:
        floor_band(ax, *floor)
    ax.set(yscale="log", xlabel="trial j (error e_j)", ylabel="|e_j^T M e_j| / ||e_j||^2", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def gi_residual_figure(histories: dict, norm_qd: float, title: str):
    """Relative GI residual ||Q_d - H P - P^T H^T||_F / ||Q_d||_F per mu fraction (log)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    cmap = plt.get_cmap("viridis")
    keys = list(histories)
    n_bad = 0
    for i, f in enumerate(keys):
        h = np.asarray(histories[f]) / norm_qd
        if f >= 1:
            color, ls = ("tab:red", "tab:orange", "tab:brown", "tab:pink")[n_bad % 4], ("--", ":", "-.")[n_bad % 3]
            n_bad += 1
        else:
            color, ls = cmap(0.85 * i / max(1, len(keys) - 1)), "-"
        ax.plot(np.arange(h.size), h, color=color, ls=ls, lw=1.6, label=f"mu = {f:g} x bound (56)")
    ax.set(yscale="log", xlabel="GI iteration j", ylabel="relative residual of eq. (52)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def p0_effect_figure(gi_histories: dict, norm_qd: float, ilc_runs: dict, title: str):
    """Left: GI residual histories per P0; right: ||e_j|| of the ILC runs (log)."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for p0, h in gi_histories.items():
        a1.plot(np.arange(len(h)), np.asarray(h) / norm_qd, label=f"P0 = {p0}")
    a1.set(yscale="log", xlabel="GI iteration j", ylabel="relative residual of eq. (52)",
           title="GI on H P + P^T H^T = Qd")
    for label, r in ilc_runs.items():
        a2.plot(r.table["trial"], r.error_norms, label=r.method, ls="--" if label == "classical" else "-")
    a2.set(yscale="log", xlabel="trial j", ylabel="||e_j|| (rad/s)", title="ILC on the vehicle channel")
    for a in (a1, a2):
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def block_diagram(K, N_r: float, variant: str):
    """Figure 1 drawn from the implemented loop: LQR fin loop plus cavitator ILC."""
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.set_xlim(0, 10)
    ax.set_ylim(0, 5)
    ax.axis("off")

    def box(x, y, w, h, text, fc="#e8eef7"):
        ax.add_patch(plt.Rectangle((x, y), w, h, fc=fc, ec="k"))
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=9)

    def arrow(x0, y0, x1, y1, text=None, dy=0.15):
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0), arrowprops=dict(arrowstyle="->", lw=1.2))
        if text:
            ax.text((x0 + x1) / 2, (y0 + y1) / 2 + dy, text, ha="center", fontsize=8)

    k = np.ravel(K)
    box(0.3, 3.4, 1.6, 0.9, "ILC memory\nu_j (trial j)", "#f7efe0")
    box(2.6, 3.4, 2.2, 0.9, "update (48)-(51)\nu_{j+1}=u_j+a P e_j", "#f7efe0")
    box(1.6, 1.2, 1.3, 0.9, f"N_r = {N_r:.3g}")
    box(5.3, 1.0, 2.2, 1.6, f"vehicle ({variant})\nZOH, x=[alpha, q]\ninputs delta_c, delta_f")
    box(3.6, 0.05, 1.9, 0.7, f"-K = [{-k[0]:.3g}, {-k[1]:.3g}]")
    ax.text(0.2, 1.65, "r = q_com", fontsize=9)
    arrow(1.1, 1.65, 1.6, 1.65)
    ax.text(3.1, 1.72, "+", fontsize=12, va="bottom")  # beside the junction, off the lines
    arrow(2.9, 1.65, 5.3, 1.65, "delta_f (fin)")
    arrow(1.1, 3.4, 1.1, 2.9)
    ax.plot([1.1, 6.4], [2.9, 2.9], "k", lw=1.2)  # u_j runs above the loop, down into the vehicle
    ax.text(3.0, 2.95, "delta_c = u_j (cavitator)", ha="center", va="bottom", fontsize=8)
    arrow(6.4, 2.9, 6.4, 2.6)
    arrow(7.5, 1.8, 9.5, 1.8, "q")
    ax.plot([8.6, 8.6], [1.8, 0.4], "k", lw=1.2)
    arrow(8.6, 0.4, 5.5, 0.4, "x (state feedback)")
    ax.plot([3.6, 3.4], [0.4, 0.4], "k", lw=1.2)
    arrow(3.4, 0.4, 3.4, 1.55)
    ax.plot([9.2, 9.2], [1.8, 4.6], "k", lw=1.2)
    ax.plot([9.2, 3.7], [4.6, 4.6], "k", lw=1.2)
    ax.text(6.4, 4.7, "e_j = q_com - q_j (recorded over trial j)", ha="center", fontsize=8)
    arrow(3.7, 4.6, 3.7, 4.3)
    arrow(2.6, 3.85, 1.9, 3.85)
    ax.set_title("Figure 1 (as implemented): fin LQR loop with cavitator ILC feed-forward")
    fig.tight_layout()
    return fig


def prop1_radius_figure(radius: dict, counterexamples, bracket_top: dict):
    """Corrected Proposition 1: radius against trial, one panel per variant.

    ``radius[variant]`` is :func:`supercav.studies.prop1_radius.radius_table`; ``counterexamples`` a
    DataFrame with variant, first_rise_trial, delta_norm, condition (the adversarial sweep's
    rows that found one); ``bracket_top[variant]`` the smallest causal counterexample.
    """
    import matplotlib.pyplot as plt

    variants = list(radius)
    fig, axes = plt.subplots(1, len(variants), figsize=(5.6 * len(variants), 4.2), squeeze=False, sharey=True)
    marks = {"causal_one_step": "o", "causal_history": "s", "lti_fir": "^"}
    for ax, v in zip(axes[0], variants):
        R = radius[v]
        t = R["trial"]
        ax.plot(t, R["r_cert"], color="C0", lw=2, label="certified 1/sqrt(kappa_t) (any fixed Delta)")
        ax.plot(t, R["r_unstructured_exact"], color="C1", ls="--", label="unstructured exact, one step (nominal e)")
        ax.plot(t, R["r_causal_one_step"], color="C2", ls=":", label="causal exact, one step (nominal e): upper bracket")
        ce = counterexamples[counterexamples["variant"] == v]
        for fam, g in ce.groupby("condition"):
            ax.plot(g["first_rise_trial"], g["delta_norm"], marks.get(fam, "x"), color="C3", ms=5, ls="none",
                    alpha=0.7, label=f"fixed causal counterexample ({fam}), run from trial 1, at its first rise")
        if np.isfinite(bracket_top.get(v, np.nan)):
            ax.axhline(bracket_top[v], color="C3", lw=0.8, ls="-.", label="smallest fixed causal counterexample found")
            ax.text(t[-1], bracket_top[v], f"{bracket_top[v]:.3g}", color="C3", ha="right", va="bottom", fontsize=8)
        ax.axhline(1.0, color="k", lw=0.8, ls=":", label="||Delta|| = 1 (Proposition 1 as printed)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("trial t")
        ax.set_title(f"{v}: radius of monotone convergence")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("||Delta||_2")
    axes[0, -1].legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    return fig


#: Marker and line style of each POILC method in :func:`w_sensitivity_figure`.
W_METHOD_STYLES = {"classical POILC": ("o", "--"), "adaptive POILC (P0 = 0)": ("s", "-"),
                   "adaptive POILC (P0 = I)": ("^", ":")}


def w_sensitivity_figure(table, w_default: float, n_trials: int, title: str):
    """Trials to 1e-3 of ||e_0|| against the gain penalty w (log x), one line per variant and method.

    ``table``: the ``w_sensitivity`` table (variant, method, w, trials_to_1e-3; NaN where the run
    never got there). Such a point is drawn hollow in a grey band above ``n_trials`` (one row per
    line that has one, so that lines never reaching 1e-3 do not hide each other); the scenario's
    ``w_default`` is a vertical line.
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    groups = list(table.groupby(["variant", "method"], sort=False))
    step = 0.05 * n_trials
    n_never = sum(bool(g["trials_to_1e-3"].isna().any()) for _, g in groups)
    rows = iter(n_trials + step * (1.5 + np.arange(n_never)))
    for (variant, method), g in groups:
        color = VARIANT_COLORS.get(variant, "k")
        marker, ls = W_METHOD_STYLES.get(method, ("x", "-"))
        w, trials = g["w"].to_numpy(float), g["trials_to_1e-3"].to_numpy(float)
        never = ~np.isfinite(trials)
        ax.plot(w, np.where(never, np.nan, trials), color=color, ls=ls, marker=marker, ms=5,
                label=f"{variant}: {method}")
        if never.any():
            ax.plot(w[never], np.full(never.sum(), next(rows)), ls="none", marker=marker, ms=5, mfc="none", color=color)
    top = n_trials + step * (1.0 + max(n_never, 1))
    if n_never:
        ax.axhspan(n_trials + 0.5 * step, top, color="0.93", zorder=0)
        ax.text(0.01, (n_trials + 0.5 * step) / top, f"hollow, in the band: never reaches 1e-3 ||e_0|| in {n_trials} "
                "trials", transform=ax.transAxes, fontsize=7, va="top", color="0.3")
    ax.axvline(w_default, color="k", lw=0.9, ls="-.", label=f"scenario's w = {w_default:g}")
    ax.set_xscale("log")
    ax.set_ylim(0, top)
    ax.set(xlabel="gain penalty w (eq. (43))", ylabel="trials to ||e_j|| <= 1e-3 ||e_0||", title=title)
    ax.legend(fontsize=7, loc="center left")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


# ======================================================================================
# notebook 11: the fair comparison (appended)
# ======================================================================================
def speed_robustness_front(df, title: str, speed: str = "trials_to_0.001", robust: str = "radius_min"):
    """Trials to 1e-3 of the learnable part against the one-step radius, one point per (method, tuning).

    ``df`` has ``method``, ``tuning``, ``speed``, ``robust`` and a boolean ``pareto`` column; the
    Pareto-optimal points are ringed and joined. Runs that never reach the target are drawn at the
    right edge (open markers).
    """
    fig, ax = plt.subplots(figsize=(7.2, 4.6))
    reached = df[speed].notna()
    xmax = float(np.nanmax(df[speed])) if reached.any() else 1.0
    edge = 2.0 * max(xmax, 1.0)
    for i, (method, g) in enumerate(df.groupby("method", sort=False)):
        x = np.where(g[speed].notna(), g[speed], edge)
        y = np.clip(g[robust].to_numpy(float), 1e-6, None)
        ax.scatter(x, y, s=22, marker="os^vDP*Xph"[i % 10], facecolors=np.where(g[speed].notna(), f"C{i}", "none"),
                   edgecolors=f"C{i}", label=method, zorder=3)
    front = df[df["pareto"].astype(bool)].sort_values(speed)
    if not front.empty:
        ax.plot(front[speed], np.clip(front[robust], 1e-6, None), color="k", lw=1, zorder=2)
        ax.scatter(front[speed], np.clip(front[robust], 1e-6, None), s=110, facecolors="none", edgecolors="k",
                   lw=1.2, zorder=4, label="Pareto-optimal")
    ax.axvline(edge, color="0.6", lw=0.8, ls=":")
    ax.text(edge, ax.get_ylim()[0], " not reached", rotation=90, va="bottom", ha="right", fontsize=7, color="0.4")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("trials to 1e-3 of the learnable part")
    ax.set_ylabel(f"{robust} (||Delta||_2 that makes a trial rise; clipped at 1e-6)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    return fig


def family_figure(df, value: str, ylabel: str, title: str, logy: bool = True, by_method: bool = True):
    """``value`` against the zero's position (z / omega_b or rho), one panel per family kind, one line per
    (method, N) (``by_method`` False: one line per N, the first method's rows)."""
    from matplotlib.ticker import FuncFormatter

    kinds = list(dict.fromkeys(df["kind"]))
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.4 * len(kinds), 3.8), squeeze=False, sharey=True)
    for ax, kind in zip(axes[0], kinds):
        d = df[df["kind"] == kind]
        groups = d.groupby("method", sort=False) if by_method else [("", d[d["method"] == d["method"].iloc[0]])]
        for i, (method, g) in enumerate(groups):
            for j, (N, h) in enumerate(g.groupby("N")):
                h = h.sort_values("position")
                label = (f"{method}, N = {N}" if by_method else f"N = {N}") if ax is axes[0, -1] else None
                ax.plot(h["position"], h[value], color=f"C{i if by_method else j}", ls=("-", "--", ":")[j % 3],
                        marker="o", ms=3, label=label)
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda x, _: ""))
        if logy:
            ax.set_yscale("log")
        ax.set_xlabel("rho (zero of G(z))" if kind == "discrete" else "z / omega_b (right-half-plane zero)")
        ax.set_title(kind, fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel(ylabel)
    axes[0, -1].legend(fontsize=5 if by_method else 7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


# ======================================================================================
# notebook 05: the size of Delta under "10 % parameter uncertainty"
# ======================================================================================
def snap_axes(fig, step: float = 1e-3) -> None:
    """Every axes of ``fig`` moved to the grid of ``step`` (figure fraction, about a pixel): the
    layout that ``tight_layout`` computes from tick labels placed by the data limits moves by
    rounding-level amounts from one CPU's kernels to another's, and would move a spine across a
    pixel's edge now and then; on the grid it does not."""
    for ax in fig.axes:
        p = ax.get_position()
        x0, y0, x1, y1 = (round(c / step) * step for c in (p.x0, p.y0, p.x1, p.y1))
        ax.set_position([x0, y0, x1 - x0, y1 - y0])


def delta_histogram(delta_norms: dict, bound_small: float, title: str):
    """Histogram of ||Delta||_2 per variant (``{variant: sequence of norms}``, 20 bins), with the
    0.2 of eq. (63) (``bound_small``) and the 1 of eq. (59) as vertical lines."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for v, norms in delta_norms.items():
        ax.hist(list(norms), bins=20, alpha=0.6, label=v, color=VARIANT_COLORS[v])
    ax.axvline(bound_small, color="k", ls="--", label="0.2 (eq. 63)")
    ax.axvline(1.0, color="k", ls=":", label="1 (eq. 59)")
    ax.set_xlabel("||Delta||_2"); ax.set_ylabel("draws"); ax.legend(); ax.set_title(title)  # noqa: E702
    fig.tight_layout()
    snap_axes(fig)
    return fig


def delta_horizon_figure(table, bound_small: float, title: str):
    """Median and largest ||Delta||_2 against the trial length (log y), one pair of lines per variant.

    ``table``: the ``case2_delta_horizon`` table (variant, horizon_s, delta_median, delta_max); the
    0.2 of eq. (63) (``bound_small``) and the 1 of eq. (59) are horizontal lines.
    """
    fig, ax = plt.subplots(figsize=(7, 4))
    for v, sub in table.groupby("variant", sort=False):
        ax.plot(sub["horizon_s"], sub["delta_median"], "o-", color=VARIANT_COLORS[v], label=f"{v}: median")
        ax.plot(sub["horizon_s"], sub["delta_max"], "s--", color=VARIANT_COLORS[v], label=f"{v}: max")
    ax.axhline(bound_small, color="k", ls="--", lw=0.8, label="0.2 (eq. 63)")
    ax.axhline(1.0, color="k", ls=":", lw=0.8, label="1 (eq. 59)")
    ax.set_yscale("log"); ax.set_xlabel("horizon (s)"); ax.set_ylabel("||Delta||_2"); ax.legend(fontsize=8)  # noqa: E702
    ax.set_title(title)
    fig.tight_layout()
    snap_axes(fig)
    return fig


# ======================================================================================
# notebook 06: cost and convergence against the problem size
# ======================================================================================
def cost_figure(cost, exponents, n_trials: int):
    """Seconds per trial (left) and of the set-up (right, adaptive POILC) against N, log-log.

    ``cost``: the ``scaling_cost`` table (method, implementation, N, per_trial_seconds,
    setup_seconds); ``exponents``: the fitted exponents per (method, implementation)
    (exponent_per_trial, exponent_setup), shown in the legend; ``n_trials``: trials per timed run.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharex=True)
    for (method, impl), g in cost.groupby(["method", "implementation"], sort=False):
        p = exponents[(exponents["method"] == method) & (exponents["implementation"] == impl)].iloc[0]
        ls = "-" if method.startswith("adaptive") else "--"
        axes[0].loglog(g["N"], g["per_trial_seconds"], ls, marker="o",
                       label=f"{method}: {impl} (~N^{p['exponent_per_trial']:.2f})")
        if method.startswith("adaptive"):
            axes[1].loglog(g["N"], g["setup_seconds"], ls, marker="o",
                           label=f"{impl} (~N^{p['exponent_setup']:.2f})")
    axes[0].set_ylabel(f"seconds per trial (mean of {n_trials})")
    axes[1].set_ylabel("seconds of set-up (reset)")
    axes[0].set_title("Per trial")
    axes[1].set_title("Set-up, adaptive POILC")
    for ax in axes:
        ax.set_xlabel("N (learnable samples)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Cost against N, fitted exponents")
    fig.tight_layout()
    return fig


def dt_convergence_figure(table, horizon_s: float, n_trials: int):
    """Final ||e_n|| / ||e_0|| (left) and trials to 1e-2 (right) against dt (s, log x), adaptive and
    classical POILC, from the ``scaling_dt_convergence`` table (``{method}_final_ratio``,
    ``{method}_trials_to_1e-2``) of one ``horizon_s`` manoeuvre run for ``n_trials`` trials."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for col, label, ls in (("adaptive", "adaptive POILC", "-"), ("classical", "classical POILC", "--")):
        axes[0].semilogy(table["dt_s"], table[f"{col}_final_ratio"], ls, marker="o", label=label)
        axes[1].plot(table["dt_s"], table[f"{col}_trials_to_1e-2"], ls, marker="o", label=label)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("dt (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel(f"||e_n|| / ||e_0||, n = {n_trials}")
    axes[1].set_ylabel("trials to ||e|| <= 1e-2 ||e_0||")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Same {horizon_s:g} s manoeuvre, finer sampling")
    fig.tight_layout()
    return fig
