"""Figures show what they say (issue 32): no axes without data and without a note saying why;
clipped and unclipped runs of a method share a colour; legends outside the data; lines that
coincide both visible (markers) and named ("same as ...").

The figures are built by the plotting functions from the committed tables where they are the
source (notebook 08's ``nonlinear_summary.csv``) and from small inputs otherwise.
"""

from types import SimpleNamespace

import matplotlib
import numpy as np
import pandas as pd
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import to_hex  # noqa: E402

from supercav.report import plots, plots_nonlinear as pn  # noqa: E402

N = 300


pytestmark = pytest.mark.usefixtures("deterministic_style")  # tests/conftest.py


def _has_data(ax) -> bool:
    """A line with a finite point that is not a reference (a limit, sigma sqrt(N): gid "reference")."""
    lines = any(np.isfinite(np.asarray(line.get_ydata(), dtype=float)).any() for line in ax.lines
                if line.get_gid() != "reference")
    return lines or bool(ax.collections) or bool(ax.images) or bool(ax.patches)


def _has_note(ax) -> bool:
    return any(t.get_gid() == "no-data-note" and t.get_text() for t in ax.texts)


def _data_lines(ax):
    return [line for line in ax.lines if not line.get_label().startswith("_") and line.get_gid() != "reference"]


def unexplained_empty_axes(fig) -> list[str]:
    """Titles of the axes of ``fig`` that show no data and carry no note saying why."""
    return [ax.get_title() or f"axes {i}" for i, ax in enumerate(fig.axes)
            if not _has_data(ax) and not _has_note(ax)]


def _legend_outside(ax) -> bool:
    fig = ax.figure
    fig.canvas.draw()
    legend = ax.get_legend()
    return legend is not None and legend.get_window_extent().x0 >= ax.get_window_extent().x1 - 1


def test_the_check_finds_an_empty_axes():
    fig, (a, b) = plt.subplots(1, 2)
    a.plot([0, 1], [1, 2])
    b.plot([0, 1], [np.nan, np.nan])
    b.plot([0, 1], [1e-3, 1e-1], gid="reference")  # a reference line alone is no data
    b.set_title("empty")
    assert unexplained_empty_axes(fig) == ["empty"]
    pn.no_data_note(b, "No data: because.")
    assert unexplained_empty_axes(fig) == []


@pytest.mark.parametrize("variant", ["paper", "consistent"])
def test_noise_floor_figure_from_the_committed_summary(root, variant):
    summary = pd.read_csv(root / "reports" / "tables" / "nonlinear_summary.csv")
    fig = pn.noise_floor_figure(summary, variant, N)
    assert unexplained_empty_axes(fig) == []
    for ax in fig.axes:  # small multiples: at most ten series per axes
        assert len(_data_lines(ax)) <= 10
    noted = [_has_note(ax) for ax in fig.axes]
    s = summary[(summary.variant == variant) & summary.condition.isin(["noise", "noise_qfilter"])]
    # the paper variant's runs all leave the domain at trial 0: every panel says so
    assert all(noted) == bool((s["diverged_at"] == 0).all())


def _limit_runs(variant, exited: bool):
    t = np.arange(11) * 0.1
    runs = []
    for i, method in enumerate(["proposed", "norm-optimal", "proposed (clipped)", "norm-optimal (clipped)",
                                "constrained norm-optimal (box + rate, QP)"]):
        spec = SimpleNamespace(variant=variant, condition="input_limits", method=method, model="lti")
        en = np.array([2.0]) if exited else 2.0 * 0.5 ** np.arange(6) + 0.1 * i
        res = SimpleNamespace(diverged_at=0 if exited else None, experiments=np.arange(en.size) + 1.0,
                              error_norms=en,
                              plant_info={"trajectory": {"delta_c": np.zeros(t.size - 1) if exited
                                                         else 0.01 * np.sin(t[:-1] + i)}})
        runs.append((spec, res, 0))
    return runs, SimpleNamespace(t_full=t), SimpleNamespace(delta_c_max=0.02)


def test_limits_figure_where_every_run_left_the_domain_says_why():
    runs, setup, limits = _limit_runs("paper", exited=True)
    fig = pn.limits_figure(runs, setup, limits, "paper")
    assert all(_has_note(ax) for ax in fig.axes)
    assert unexplained_empty_axes(fig) == []
    assert not _data_lines(fig.axes[1])  # trial 0's zeros are not shown as a result


def test_limits_figure_clipped_runs_share_the_colour_and_differ_in_style():
    runs, setup, limits = _limit_runs("consistent", exited=False)
    fig = pn.limits_figure(runs, setup, limits, "consistent")
    assert unexplained_empty_axes(fig) == []
    for ax in fig.axes:
        style = {line.get_label(): (to_hex(line.get_color()), line.get_linestyle()) for line in _data_lines(ax)}
        for method in ("proposed", "norm-optimal"):
            assert style[method][0] == style[f"{method} (clipped)"][0]
            assert style[method][1] != style[f"{method} (clipped)"][1]
        assert len({c for c, _ in style.values()}) == 3
    assert _legend_outside(fig.axes[1])


def test_methods_figure_names_and_shows_coinciding_lines():
    trial = np.arange(41)
    base = 0.9 ** trial
    series = [{"trial": trial, "value": base, "label": "Arimoto", "name": "Arimoto"},
              {"trial": trial, "value": base * (1 + 1e-3), "label": "Q-filtered", "name": "Q-filtered"},
              {"trial": trial, "value": 0.5 ** trial + 1e-13, "label": "gradient", "name": "gradient"}]
    fig = plots.methods_figure(series, "plant", "ratio")
    ax = fig.axes[0]
    labels = [line.get_label() for line in _data_lines(ax)]
    assert labels == ["Arimoto", "Q-filtered = same as Arimoto", "gradient"]
    lines = _data_lines(ax)
    assert lines[0].get_marker() != lines[1].get_marker()
    assert lines[0].get_markevery() != lines[1].get_markevery()  # marks at other trials: both show
    assert _legend_outside(ax)
    assert unexplained_empty_axes(fig) == []


def test_coinciding():
    assert plots.coinciding([1.0, 0.1, 0.01], [1.0, 0.101, 0.0101])
    assert not plots.coinciding([1.0, 0.1, 0.01], [1.0, 0.2, 0.04])
    assert not plots.coinciding([np.nan], [np.nan])


def test_baselines_figure_legend_outside_the_data():
    trial = np.arange(21)
    fig = plots.baselines_figure([{"trial": trial, "value": 0.8 ** trial, "label": "adaptive POILC"}],
                                 [(0.5, "zero output", "tab:red", "--"), (1e-3, "preview", "tab:blue", ":")],
                                 "baselines")
    ax = fig.axes[0]
    assert _legend_outside(ax)
    assert {line.get_label() for line in _data_lines(ax)} == {"adaptive POILC", "zero output", "preview"}
    assert unexplained_empty_axes(fig) == []
