"""Reports a control engineer can read without the paper (issue 25), and Section 3's figures in
the report wing (issue 26): each test checks the data a figure draws or the text a table shows.
"""

import json
import re
import tomllib
import types

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap, to_rgb  # noqa: E402

from supercav.report import plots, plots_nonlinear  # noqa: E402
from supercav.report.tables import markdown_table  # noqa: E402
from supercav.studies.claims import claims_markdown  # noqa: E402

from conftest import ROOT  # noqa: E402
from markdown_check import markdown_tables  # noqa: E402

GLOSSARY = ROOT / "data" / "glossary.toml"
#: Symbols and abbreviations a reader of the claims table meets (issue 25).
REQUIRED_SYMBOLS = ("H", "Delta", "kappa", "r_cert", "POILC", "GI", "Q_d", "P_0", "e_j", "u_j", "mu",
                    "sigma_min/sigma_max", "rho", "LQR", "N", "relative degree", "h_l", "H + H^T", "w",
                    "alpha", "causal", "monotone", "stall", "norm-optimal", "Arimoto")


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _claims_frame():
    return pd.DataFrame([{"claim_id": "C9", "claim": "holds for ||Delta|| < 1", "verdict_paper": "fails",
                          "verdict_consistent": "fails", "evidence_paper": "||e_(j+1)|| > ||e_j|| at trial 3",
                          "evidence_consistent": "|x| rises; 2 of 3"}])


# --- glossary ------------------------------------------------------------------------------
def test_the_glossary_defines_every_symbol_of_the_claims_table():
    terms = tomllib.loads(GLOSSARY.read_text(encoding="utf-8"))["term"]
    symbols = " ".join(t["symbol"] for t in terms).replace("`", "")
    missing = [s for s in REQUIRED_SYMBOLS if not re.search(rf"(?<![\w/]){re.escape(s)}(?![\w/])", symbols)]
    assert missing == []
    assert all(t["meaning"].strip() for t in terms)


def test_the_claims_section_links_the_glossary_it_carries():
    text = claims_markdown(_claims_frame())
    assert "[Glossary](#glossary)" in text.split("| id |")[0]  # linked above the claims table
    claims, glossary = markdown_tables(text)
    assert "## Glossary" in text and glossary["header"] == ["symbol", "meaning"]
    assert len(glossary["rows"]) == len(tomllib.loads(GLOSSARY.read_text(encoding="utf-8"))["term"])
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(reports/README.md#glossary)" in readme


def test_the_full_claims_table_links_the_glossary(tmp_path):
    from supercav.report.tables import output_dirs
    from supercav.studies.claims import write_claims

    out = output_dirs(tmp_path)
    write_claims(_claims_frame().assign(where="eq. (59)", criterion="c", figure="figures/f.png"), out)
    full = (out["tables"] / "claims.md").read_text(encoding="utf-8")
    assert "[Glossary](../README.md#glossary)" in full.split("| claim_id |")[0]
    assert "## Glossary" in (out["summary_sections"] / "07_claims.md").read_text(encoding="utf-8")


def test_a_bad_glossary_entry_is_named(tmp_path):
    from supercav.report.tables import glossary_table

    bad = tmp_path / "g.toml"
    bad.write_text('[[term]]\nsymbol = "H"\nmeaning = "lifted plant"\n[[term]]\nsymbol = "mu"\n')
    with pytest.raises(ValueError, match=r"g.toml \[\[term\]\] 2: expected the non-empty strings symbol and meaning"):
        glossary_table(bad)


# --- norms in the Markdown source ----------------------------------------------------------
def test_norms_are_written_without_escaped_pipes():
    text = claims_markdown(_claims_frame())
    assert "\\|\\|" not in text
    assert "‖Delta‖ < 1" in text and "‖e_(j+1)‖ > ‖e_j‖" in text
    assert "\\|x\\| rises" in text  # a single bar is still escaped
    assert markdown_table(["||P_1 - P_0||_2"], [["||e|| | x"]]).splitlines()[::2] == ["| ‖P_1 - P_0‖_2 |",
                                                                                      "| ‖e‖ \\| x |"]


# --- 02_definiteness_map -------------------------------------------------------------------
def test_definiteness_map_counts_have_discrete_colours_and_a_legend():
    rows = [{"variant": "paper", "q_pitch_rate": q, "dt_s": 0.01, "n_positive": n} for q, n in
            ((0.001, 2), (0.01, 1), (1.0, 0))]
    fig = plots.definiteness_map_plot(pd.DataFrame(rows))
    (image,) = fig.axes[0].get_images()
    assert isinstance(image.cmap, ListedColormap) and image.cmap.N == 3
    assert isinstance(image.norm, BoundaryNorm) and list(image.norm.boundaries) == [-0.5, 0.5, 1.5, 2.5]
    assert len(fig.axes) == 1  # no colour bar
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert [t.split(":")[0] for t in legend] == ["def", "1+", "2+"]
    assert {t.get_text() for t in fig.axes[0].texts} == {"def", "1+", "2+"}
    fig = plots.definiteness_map_plot(pd.DataFrame([rows[0], rows[2]]))  # the legend: counts present only
    assert [t.get_text().split(":")[0] for t in fig.legends[0].get_texts()] == ["def", "2+"]


# --- fig1 and fig2 -------------------------------------------------------------------------
def test_block_diagram_labels_cross_no_arrow_or_line():
    fig = plots.block_diagram(np.array([1.5, 0.13]), -6.0, "paper")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    strokes = [a.arrow_patch.get_window_extent(renderer) for a in ax.texts if getattr(a, "arrow_patch", None)]
    strokes += [line.get_window_extent(renderer) for line in ax.lines]
    labels = [t for t in ax.texts if t.get_text()]
    assert "delta_c = u_j (cavitator)" in [t.get_text() for t in labels]
    crossed = [t.get_text() for t in labels for s in strokes if t.get_window_extent(renderer).overlaps(s)]
    assert crossed == []


def _contrast_on_white(color) -> float:
    """WCAG 2.1 contrast ratio of a colour against white."""
    c = np.array(to_rgb(color))
    c = np.where(c <= 0.03928, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return 1.05 / (0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2] + 0.05)


def test_tracking_plot_lines_are_readable():
    t = np.linspace(0, 1, 5)
    outs = [{"q": t * k, "label": f"trial {k}"} for k in (0, 1, 2, 5, 20, 200)]
    command, *lines = plots.tracking_plot(t, t, outs, "Figure 2").axes[0].get_lines()
    assert len(lines) == 6 and min(_contrast_on_white(line.get_color()) for line in lines) >= 3.0  # WCAG, graphics
    assert command.get_zorder() > max(line.get_zorder() for line in lines)  # the command stays visible


def test_tracking_plot_says_which_trials_it_does_not_draw():
    t = np.linspace(0, 1, 5)
    fig = plots.tracking_plot(t, t, [{"q": t, "label": "trial 0"}], "Figure 2", note="figure2_trials [300] not drawn")
    assert "figure2_trials [300] not drawn" in [text.get_text() for text in fig.texts]


@pytest.mark.notebook
def test_notebook_04_says_which_figure2_trials_it_drops(quick_reports):
    # the quick parameters ask for trial 200 of a 20-trial run: its executed copy must say so
    from supercav.studies.notebook_params import notebook

    quick = notebook("04_case1").quick
    assert 200 in quick["figure2_trials"] and quick["n_trials"] < 200
    nb = json.loads((quick_reports / "notebooks" / "04_case1.ipynb").read_text(encoding="utf-8"))
    printed = "".join("".join(o.get("text", "")) for c in nb["cells"] for o in c.get("outputs", []))
    for variant in ("paper", "consistent"):
        assert f"{variant}: figure2_trials [200] not drawn: the run has trials 0-{quick['n_trials']}" in printed


# --- 08: runs that left the domain on trial 0 ------------------------------------------------
def _exited_run(method, level, exit_k=54, seed=1, condition="nominal"):
    x = np.zeros((301, 2))
    x[:, 0] = 1e-3 * np.exp(0.15 * np.arange(301))
    x[exit_k:] = np.nan
    spec = types.SimpleNamespace(variant="paper", method=method, model="lti", level=level, seed=seed,
                                 condition=condition)
    res = types.SimpleNamespace(diverged_at=0, error_norms=np.array([13.6]), experiments=np.array([1]),
                                plant_info={"trajectory": {"x": x}})
    return spec, res, 0


def test_nominal_figure_shows_where_trial_0_leaves_the_domain():
    runs = [_exited_run(m, a, exit_k=54 if a == 0.005 else 46) for a in (0.005, 0.075)
            for m in ("proposed", "norm-optimal")]
    fig = plots_nonlinear.nominal_figure(runs, [0.005, 0.075], "paper", 0.01, 0.35)
    for ax, k in zip(fig.axes, (54, 46)):
        response = ax.get_lines()[0]
        assert np.isfinite(response.get_ydata()).sum() == k >= 2  # trial 0 up to its exit
        exit_line = ax.get_lines()[1]
        assert list(exit_line.get_xdata()) == [pytest.approx(k * 0.01)] * 2
        assert f"sample {k} (t = {k * 0.01:.3g} s)" in ax.get_title()
    assert any("no ILC update ran" in t.get_text() for t in fig.texts)


def test_initial_condition_figure_shows_each_run_leaving_the_domain():
    runs = [_exited_run(m, 1.0, exit_k=k, seed=s, condition="initial_condition")
            for (m, s), k in zip([("proposed", 1), ("norm-optimal", 1), ("proposed", 2)], (31, 37, 33))]
    fig = plots_nonlinear.initial_condition_figure(runs, "paper", 0.01, 0.35)
    ax = fig.axes[0]
    drawn = [line for line in ax.get_lines() if line.get_label().endswith(("seed 1", "seed 2"))]
    assert sorted(len(line.get_xdata()) for line in drawn) == [31, 33, 37]
    assert "samples 31-37 (t = 0.31-0.37 s)" in ax.get_title()


# --- the summary's figure counts -----------------------------------------------------------
def test_summary_figure_counts_match_the_executed_copies():
    from supercav.studies.notebook_params import NOTEBOOKS
    from supercav.runner.summary import render_summary

    text = render_summary(ROOT / "reports", NOTEBOOKS, ROOT)
    sections = dict(re.findall(r"^### (\S+)\n(.*?)(?=^### |^## )", text, re.S | re.M))
    for nb in NOTEBOOKS:
        executed = ROOT / "reports" / nb.executed_path
        if not executed.is_file():
            continue
        cells = json.loads(executed.read_text(encoding="utf-8"))["cells"]
        shown = {m for c in cells for o in c.get("outputs", []) for m in
                 re.findall(r"\]\(\.\./figures/([^)]+)\)", "".join(o.get("data", {}).get("text/markdown", "")))}
        count = re.search(r"^Figures: (\d+)\.$", sections.get(nb.name, ""), re.M)
        assert (int(count.group(1)) if count else 0) == len(shown), nb.name


# --- issue 26: Section 3's figures live in the report wing ----------------------------------
def test_section3_figures_are_in_report_plots():
    from supercav.studies import section3

    names = ("eigenvalue_figure", "rayleigh_figure", "gi_residual_figure", "p0_effect_figure")
    assert all(callable(getattr(plots, n)) for n in names)
    assert not any(hasattr(section3, n) for n in names)
    for nb in ("02_ilc_channel", "03_gi_solver"):
        source = (ROOT / "notebooks" / f"{nb}.py").read_text(encoding="utf-8")
        assert not re.search(r"s3\.(eigenvalue|rayleigh|gi_residual|p0_effect)_figure", source)


def test_summary_evidence_says_once_what_both_variants_or_an_earlier_row_said():
    import pandas as pd
    from supercav.studies.claims import claims_markdown

    df = pd.DataFrame({"claim_id": ["X1", "X2", "X3"], "claim": ["a", "b", "c"],
                       "verdict_paper": ["holds", "not testable", "fails"],
                       "verdict_consistent": ["holds", "not testable", "holds"],
                       "evidence_paper": ["same; detail", "no run; n = 2", "no run; n = 5"],
                       "evidence_consistent": ["same; other detail", "no run", "other"]})
    lines = [line for line in claims_markdown(df).splitlines() if line.startswith("- **X")]
    assert lines == ["- **X1** *both*: same", "- **X2** *both*: no run",
                     "- **X3** paper: *as X2* · consistent: other"]
