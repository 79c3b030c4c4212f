"""Deterministic matplotlib output.

Call :func:`apply_deterministic_style` once at the top of a notebook and
write every figure with :func:`save_figure`; re-running the notebook then
gives byte-identical PNG, SVG and PDF files (for the same matplotlib and
FreeType versions):

* SVG element ids come from a fixed ``svg.hashsalt``, and text is written
  as paths (``svg.fonttype = "path"``), so files do not depend on the fonts
  installed where they are viewed;
* the timestamp and software fields of PNG (``Software``), SVG (``Date``,
  ``Creator``) and PDF (``CreationDate``, ``ModDate``, ``Producer``,
  ``Creator``) metadata are removed;
* rcParams start from matplotlib's defaults, so a local ``matplotlibrc``
  does not change the output.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Iterable
from urllib.parse import quote

import matplotlib

from supercav.report.tables import WrittenFiles

__all__ = [
    "DETERMINISTIC_RC",
    "FORMAT_METADATA",
    "apply_deterministic_style",
    "has_display",
    "figure_reference",
    "save_figure",
    "show_by_reference",
]

#: rcParams set by :func:`apply_deterministic_style`.
DETERMINISTIC_RC: dict[str, Any] = {
    "svg.hashsalt": "supercav",
    "svg.fonttype": "path",
    "figure.dpi": 100,
    "savefig.dpi": 150,
    "savefig.format": "png",
    "pdf.fonttype": 42,
}

#: ``metadata`` passed to ``savefig`` per format: drops timestamps and software ids.
FORMAT_METADATA: dict[str, dict[str, None]] = {
    "png": {"Software": None},
    "svg": {"Date": None, "Creator": None},
    "pdf": {"CreationDate": None, "ModDate": None, "Producer": None, "Creator": None},
}


def has_display() -> bool:
    """Tell whether a GUI display may be available.

    Returns
    -------
    bool
        ``False`` on Linux/BSD without ``DISPLAY`` or ``WAYLAND_DISPLAY``,
        ``True`` otherwise (macOS and Windows always have one).
    """
    if sys.platform.startswith(("darwin", "win")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def apply_deterministic_style(reset: bool = True) -> dict[str, Any]:
    """Configure matplotlib for byte-reproducible output.

    Parameters
    ----------
    reset : bool
        Start from matplotlib's default rcParams (ignoring any local
        ``matplotlibrc``) before applying :data:`DETERMINISTIC_RC`.

    Returns
    -------
    dict
        The rcParams that were set.

    Notes
    -----
    Without a display the Agg backend is selected, except that the inline
    backend of a Jupyter kernel is kept so figures still show in notebooks.
    """
    if reset:
        matplotlib.rcdefaults()
    matplotlib.rcParams.update(DETERMINISTIC_RC)
    backend = matplotlib.get_backend().lower()
    if not has_display() and "inline" not in backend and backend != "agg":
        matplotlib.use("Agg")
    return dict(DETERMINISTIC_RC)


def _output_stem(path: Path) -> Path:
    """Drop a known figure-format suffix from ``path`` (``fig.png`` -> ``fig``)."""
    if path.suffix.lower().lstrip(".") in FORMAT_METADATA:
        return path.with_suffix("")
    return path


def save_figure(
    fig: Any, path: str | os.PathLike, formats: Iterable[str] = ("png",), **savefig_kwargs: Any
) -> list[Path]:
    """Write a figure in one or more formats without volatile metadata.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or path-like
        Output path without suffix (a ``.png``/``.svg``/``.pdf`` suffix is
        replaced by each format's). Parent directories are created.
    formats : iterable of str
        Any of ``"png"``, ``"svg"``, ``"pdf"``.
    **savefig_kwargs
        Passed to ``Figure.savefig`` (``metadata`` and ``format`` are set here
        and may not be given).

    Returns
    -------
    list of pathlib.Path
        The files written, in the order of ``formats`` (a
        :class:`~supercav.report.tables.WrittenFiles`: a notebook cell ending in
        ``save_figure(...)`` prints nothing).
    """
    formats = [str(f).lower().lstrip(".") for f in formats]
    if not formats:
        raise ValueError("save_figure: formats is empty; expected some of png, svg, pdf")
    unknown = [f for f in formats if f not in FORMAT_METADATA]
    if unknown:
        raise ValueError(
            f"save_figure: unsupported format(s) {unknown}; expected some of "
            + ", ".join(FORMAT_METADATA)
        )
    reserved = sorted({"metadata", "format"} & set(savefig_kwargs))
    if reserved:
        raise ValueError(f"save_figure: keyword(s) {reserved} are set by save_figure")
    stem = _output_stem(Path(path))
    stem.parent.mkdir(parents=True, exist_ok=True)
    written = WrittenFiles()
    for fmt in formats:
        target = stem.with_name(f"{stem.name}.{fmt}")
        fig.savefig(target, format=fmt, metadata=dict(FORMAT_METADATA[fmt]), **savefig_kwargs)
        written.append(target)
    if "png" in formats:
        show_by_reference(stem.with_name(f"{stem.name}.png"))
    return written


def figure_reference(path: str | os.PathLike) -> str | None:
    """Markdown image link to a saved figure, relative to the executed notebooks' folder.

    The batch runner writes figures to ``OUT/figures/`` and executed copies to
    ``OUT/notebooks/``, so a figure ``OUT/figures/name.png`` is ``../figures/name.png``
    as seen from an executed copy. Returns ``None`` for a file outside a ``figures/`` folder.

    Examples
    --------
    >>> figure_reference("reports/figures/fig3_error_norm.png")
    '![fig3_error_norm](../figures/fig3_error_norm.png)'
    """
    path = Path(path)
    if path.parent.name != "figures":
        return None
    return f"![{path.stem}](../figures/{quote(path.name)})"


def show_by_reference(path: str | os.PathLike) -> bool:
    """In a notebook kernel that does not draw inline, display a link to the saved figure.

    The batch runner starts its kernels with the Agg backend, so that the executed copies do
    not embed every figure as base64 (megabytes, and a diff whenever a pixel moves); the
    reader still sees each figure, through a Markdown image that refers to the saved PNG.
    With the inline backend (JupyterLab) the figure is already shown and nothing is added.

    Returns
    -------
    bool
        Whether a reference was displayed.
    """
    reference = figure_reference(path)
    if reference is None or "inline" in matplotlib.get_backend().lower():
        return False
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with ipykernel
        return False
    shell = get_ipython()
    if shell is None or not hasattr(shell, "kernel"):
        return False
    from IPython.display import Markdown, display

    display(Markdown(reference))
    return True
