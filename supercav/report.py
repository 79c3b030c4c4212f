"""Writing tables and data products of the notebooks deterministically.

Notebooks call :func:`output_dirs` once and then :func:`write_table` for each table: a CSV
(floats with 12 significant digits, so re-runs are byte-identical and platform noise in the
last bits does not show) plus, optionally, a Markdown copy that the reports summary inlines.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["output_dirs", "write_table", "to_markdown", "write_npz", "FLOAT_FORMAT", "WrittenFiles"]

FLOAT_FORMAT = "%.12g"


class WrittenFiles(list):
    """The paths a writer returns: a plain list that a notebook does not display.

    As the last line of a cell, ``write_table(...)`` or ``save_figure(...)`` would otherwise
    print ``[PosixPath('/abs/path/...')]``, an absolute machine path in the executed copy.
    IPython calls :meth:`_ipython_display_` instead of showing the value.
    """

    def _ipython_display_(self) -> None:
        """Display nothing."""


def output_dirs(out_dir: str | Path) -> dict[str, Path]:
    """Create and return ``tables/``, ``figures/``, ``data/`` and ``summary_sections/`` under out_dir."""
    root = Path(out_dir)
    dirs = {name: root / name for name in ("tables", "figures", "data", "summary_sections")}
    for p in dirs.values():
        p.mkdir(parents=True, exist_ok=True)
    dirs["root"] = root
    return dirs


def _fmt_cell(x, digits: int) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (float, np.floating)):
        if np.isnan(x):
            return ""
        return f"{x:.{digits}g}"
    return str(x).replace("|", "\\|").replace("\n", " ")


def to_markdown(df: pd.DataFrame, digits: int = 4) -> str:
    """A GitHub-style Markdown table of ``df`` (no extra dependency), floats to ``digits``."""
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_fmt_cell(x, digits) for x in row) + " |")
    return "\n".join(lines) + "\n"


def write_table(df: pd.DataFrame, out_dir: str | Path, name: str, markdown: bool = True,
                title: str | None = None, digits: int = 4) -> list[Path]:
    """Write ``tables/<name>.csv`` (and ``tables/<name>.md``); return the paths written.

    Parameters
    ----------
    df : DataFrame
    out_dir : path
        Output root (the notebook's ``out_dir`` parameter).
    name : str
        File stem.
    markdown : bool
        Also write a Markdown copy, which the reports summary includes.
    title : str, optional
        Heading line of the Markdown copy.
    """
    tables = Path(out_dir) / "tables"
    tables.mkdir(parents=True, exist_ok=True)
    csv = tables / f"{name}.csv"
    df.to_csv(csv, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
    out = WrittenFiles([csv])
    if markdown:
        md = tables / f"{name}.md"
        text = (f"**{title}**\n\n" if title else "") + to_markdown(df, digits)
        md.write_text(text, encoding="utf-8")
        out.append(md)
    return out


def write_npz(path: str | Path, **arrays) -> Path:
    """Write an uncompressed ``.npz`` (deterministic bytes for identical arrays)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})
    return path
