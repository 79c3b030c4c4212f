"""Tests for supercav.report.figures: byte-reproducible figure files."""

import matplotlib
import numpy as np
import pytest

from supercav.report.figures import save_figure

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _figure():
    fig, ax = plt.subplots(figsize=(4, 3))
    x = np.linspace(0.0, 1.0, 40)
    ax.plot(x, np.sin(6 * x), label=r"$\sin(6x)$")
    ax.set_title("trial error")
    ax.legend()
    return fig


pytestmark = pytest.mark.usefixtures("deterministic_style")  # tests/conftest.py


def test_style_sets_fixed_svg_salt():
    assert matplotlib.rcParams["svg.hashsalt"] == "supercav"
    assert matplotlib.rcParams["svg.fonttype"] == "path"


def test_same_figure_twice_is_byte_identical(tmp_path):
    written = []
    for run in ("a", "b"):
        fig = _figure()
        written.append(save_figure(fig, tmp_path / run / "fig", formats=("png", "svg", "pdf")))
        plt.close(fig)
    for first, second in zip(*written):
        assert first.read_bytes() == second.read_bytes(), first.suffix


def test_no_volatile_metadata(tmp_path):
    png, svg, pdf = save_figure(_figure(), tmp_path / "f", formats=("png", "svg", "pdf"))
    assert b"Software" not in png.read_bytes()
    text = svg.read_text()
    assert "<dc:date>" not in text and "Matplotlib v" not in text
    assert b"CreationDate" not in pdf.read_bytes() and b"Producer" not in pdf.read_bytes()


def test_paths_parent_dirs_and_suffix(tmp_path):
    paths = save_figure(_figure(), tmp_path / "deep" / "dir" / "f.png", formats=("svg", "png"))
    assert paths == [tmp_path / "deep" / "dir" / "f.svg", tmp_path / "deep" / "dir" / "f.png"]
    assert all(p.stat().st_size > 0 for p in paths)


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unsupported format.*'jpg'"):
        save_figure(_figure(), tmp_path / "f", formats=("jpg",))
    with pytest.raises(ValueError, match="set by save_figure"):
        save_figure(_figure(), tmp_path / "f", metadata={})


def test_figure_reference_is_relative_to_the_executed_copies(tmp_path):
    from supercav.report.figures import figure_reference
    assert figure_reference(tmp_path / "reports" / "figures" / "fig 3.png") == "![fig 3](../figures/fig%203.png)"
    assert figure_reference(tmp_path / "elsewhere" / "fig.png") is None


@pytest.mark.notebook
def test_executed_copies_refer_to_figures_instead_of_embedding_them(quick_reports):
    # the kernels' Agg backend (as reproduce starts them): each saved figure shown by reference
    import json

    shown = []
    for path in sorted((quick_reports / "notebooks").glob("*.ipynb")):
        for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
            for output in cell.get("outputs", []):
                assert "image/png" not in output.get("data", {}), path.name
                text = output.get("data", {}).get("text/markdown", "")
                text = "".join(text) if isinstance(text, list) else text
                shown += [text] if "](../figures/" in text else []
    assert len(shown) >= 9 and all(t.startswith("![") for t in shown)
