"""Tests for supercav.figures: byte-reproducible figure files."""

import matplotlib
import numpy as np
import pytest

from supercav.figures import apply_deterministic_style, save_figure

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _figure():
    fig, ax = plt.subplots(figsize=(4, 3))
    x = np.linspace(0.0, 1.0, 40)
    ax.plot(x, np.sin(6 * x), label=r"$\sin(6x)$")
    ax.set_title("trial error")
    ax.legend()
    return fig


@pytest.fixture(autouse=True)
def style():
    with matplotlib.rc_context():
        apply_deterministic_style()
        yield
    plt.close("all")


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
