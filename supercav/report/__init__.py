"""Figures and tables: deterministic writers and the plots of the reproduction.

Modules
-------
tables           Deterministic CSV and Markdown tables (12 significant digits; every cell
                 escaped), data files, the output folders, a table's columns by name (Columns).
figures          Deterministic matplotlib style and :func:`save_figure` (byte-identical PNGs,
                 shown by reference in the executed notebooks).
plots            The figures of the paper's Sections 2-4 (each takes computed data, returns a
                 Figure).
plots_nonlinear  The figures of the nonlinear-vehicle study (notebook 08).

Imports: numpy, pandas, matplotlib and the base modules only; a plot receives data and never
computes a study.

Examples
--------
>>> import pandas as pd, tempfile, pathlib
>>> from supercav.report import output_dirs, write_table
>>> out = output_dirs(pathlib.Path(tempfile.mkdtemp()))
>>> written = write_table(pd.DataFrame({"x": [0.1 + 0.2]}), out["root"], "demo")
>>> (out["tables"] / "demo.csv").read_text().splitlines()[1]
'0.3'
"""

from supercav.report.figures import apply_deterministic_style, save_figure
from supercav.report.tables import markdown_table, output_dirs, write_npz, write_table

__all__ = ["apply_deterministic_style", "save_figure", "markdown_table", "output_dirs", "write_npz",
           "write_table"]
