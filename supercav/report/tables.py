"""Writing tables and data products of the notebooks deterministically.

Notebooks call :func:`output_dirs` once and then :func:`write_table` for each table: a CSV
(floats with 12 significant digits, so re-runs are byte-identical and platform noise in the
last bits does not show) plus, optionally, a Markdown copy that the reports summary inlines.
A table's columns are declared once, beside the study function that writes it, as a
:class:`Columns` (one attribute per column); the claims read the tables by those attributes.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["output_dirs", "write_table", "to_markdown", "markdown_table", "markdown_row", "escape_cell",
           "readable_norms", "glossary_table", "write_npz", "FLOAT_FORMAT", "CSV_DIGITS",
           "WrittenFiles", "bound_rounding", "value_or_bound", "ROUNDING_BOUND", "BOUND_SUFFIX",
           "significant", "round_significant", "digits_fixed", "quantized", "NPZ_DIGITS_KEY", "Columns",
           "column_attribute"]

#: Significant digits of a float in the CSV tables (and the sweeps' results): byte-identical re-runs.
CSV_DIGITS = 12
FLOAT_FORMAT = f"%.{CSV_DIGITS}g"

#: Relative size at or below which a residual, defect or error of an exact computation is rounding
#: noise (its digits depend on the CPU's vector kernels): written as this bound, not as a value.
ROUNDING_BOUND = 1e-13
#: Suffix of a bound column: ``x_below`` holds the bound where the value of ``x`` is rounding noise.
BOUND_SUFFIX = "_below"


def column_attribute(name: str) -> str:
    """The attribute name of the column ``name`` in :class:`Columns`.

    Every character that is not an ASCII letter, digit or underscore becomes ``_``, and a leading digit
    gets a ``_`` in front, so that ``trials_to_0.001`` is read as ``X.trials_to_0_001``.

    Parameters
    ----------
    name : str
        A column name as written in the table's header.

    Returns
    -------
    str
        A valid Python identifier.

    Examples
    --------
    >>> column_attribute("trials_to_0.001"), column_attribute("trials_to_1e-3"), column_attribute("H+H^T")
    ('trials_to_0_001', 'trials_to_1e_3', 'H_H_T')
    """
    attribute = re.sub(r"\W", "_", str(name), flags=re.ASCII)
    return f"_{attribute}" if attribute[:1].isdigit() else attribute


class Columns:
    """A table's columns, declared once beside the function that writes it; one attribute per column.

    ``X.worst_ratio == "worst_ratio"``: the readers (the claims) use the attribute, not the string, so a
    renamed column fails at import or in a test, not as a silently missing value. A name that is not an
    identifier gets the attribute :func:`column_attribute` gives (``trials_to_0.001`` ->
    ``trials_to_0_001``). Iterating, :attr:`names` and ``len`` give the columns in the table's order, so
    a writer can build its frame with ``pd.DataFrame(rows, columns=X.names)`` and cannot drift.

    Parameters
    ----------
    names : iterable of str
        The columns in the table's order (each once).
    table : str, optional
        The table's name (``tables/NAME.csv``, or ``sweep:NAME`` for a committed sweep), for messages.

    Examples
    --------
    >>> X = Columns(("variant", "worst_ratio", "trials_to_0.001"), table="example")
    >>> X.worst_ratio, X.trials_to_0_001
    ('worst_ratio', 'trials_to_0.001')
    >>> X.names, list(X) == list(X.names), "variant" in X, len(X)
    (('variant', 'worst_ratio', 'trials_to_0.001'), True, True, 3)
    >>> X.row(("paper", 0.5, 3))
    {'variant': 'paper', 'worst_ratio': 0.5, 'trials_to_0.001': 3}
    >>> X.frame([{"worst_ratio": 0.5, "variant": "paper", "trials_to_0.001": 3}]).columns.tolist()
    ['variant', 'worst_ratio', 'trials_to_0.001']
    >>> X.rises
    Traceback (most recent call last):
    ...
    AttributeError: table example has no column 'rises' (columns: variant, worst_ratio, trials_to_0.001)
    """

    __slots__ = ("names", "table", "_by_attribute")

    def __init__(self, names, table: str = ""):
        names = tuple(str(n) for n in names)
        by_attribute: dict[str, str] = {}
        for n in names:
            a = column_attribute(n)
            if a in by_attribute or a in Columns.__slots__ or hasattr(Columns, a):
                raise ValueError(f"table {table or '?'}: column {n!r} gives the attribute {a!r}, which is taken "
                                 f"(by {by_attribute.get(a, 'Columns itself')!r}); rename the column")
            by_attribute[a] = n
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "table", table)
        object.__setattr__(self, "_by_attribute", by_attribute)

    def __getattr__(self, attribute: str) -> str:
        try:
            return object.__getattribute__(self, "_by_attribute")[attribute]
        except KeyError:
            raise AttributeError(f"table {self.table or '?'} has no column {attribute!r} (columns: "
                                 f"{', '.join(self.names)})") from None

    def __setattr__(self, attribute, value):
        raise AttributeError(f"Columns of {self.table or '?'} are read-only")

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name) -> bool:
        return name in self.names

    def __repr__(self) -> str:
        return f"Columns({self.names!r}, table={self.table!r})"

    def __reduce__(self):
        return (Columns, (self.names, self.table))  # read-only: rebuilt, not set attribute by attribute

    def __dir__(self):
        return [*self._by_attribute, "names", "table", "row", "frame"]

    def row(self, values) -> dict:
        """A row of the table as a dict: ``values`` in the columns' order (as many as there are columns)."""
        values = tuple(values)
        if len(values) != len(self.names):
            raise ValueError(f"table {self.table or '?'}: expected {len(self.names)} values "
                             f"({', '.join(self.names)}), got {len(values)}")
        return dict(zip(self.names, values))

    def frame(self, rows) -> pd.DataFrame:
        """The table of ``rows`` (dicts), its columns in the declared order; a row with other keys is a
        ValueError naming the table and the keys, so that the writer and its declaration cannot drift."""
        rows = list(rows)
        declared = set(self.names)
        for i, r in enumerate(rows):
            if set(r) != declared:
                raise ValueError(f"table {self.table or '?'}: row {i} has the keys {sorted(set(r) - declared)} that "
                                 f"are not declared and lacks {sorted(declared - set(r))}")
        return pd.DataFrame(rows, columns=list(self.names))


class WrittenFiles(list):
    """The paths a writer returns: a plain list that a notebook does not display.

    As the last line of a cell, ``write_table(...)`` or ``save_figure(...)`` would otherwise
    print ``[PosixPath('/abs/path/...')]``, an absolute machine path in the executed copy.
    IPython calls :meth:`_ipython_display_` instead of showing the value.
    """

    def _ipython_display_(self) -> None:
        """Display nothing."""


def output_dirs(out_dir: str | Path) -> dict[str, Path]:
    """Create and return the output folders under ``out_dir``.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The output root (``reports/`` in a batch run).

    Returns
    -------
    dict of str to pathlib.Path
        ``tables``, ``figures``, ``data``, ``summary_sections`` (created) and ``root``.
    """
    root = Path(out_dir)
    dirs = {name: root / name for name in ("tables", "figures", "data", "summary_sections")}
    for p in dirs.values():
        p.mkdir(parents=True, exist_ok=True)
    dirs["root"] = root
    return dirs


def escape_cell(text) -> str:
    """Text safe inside one Markdown table cell: ``|`` escaped, line breaks as spaces.

    This is the only place where table cells are escaped; every Markdown table the
    repository writes goes through :func:`markdown_row`. Markdown inside the cell (bold,
    links, code spans) is kept; a pipe inside a code span must be escaped too in GitHub
    Markdown, so it is.

    Examples
    --------
    >>> print(escape_cell("||Delta|| < 1"))
    \\|\\|Delta\\|\\| < 1
    """
    text = str(text).replace("\r\n", " ").replace("\n", " ").replace("\r", " ")
    out, i = [], 0
    while i < len(text):  # keep an existing escape "\|" as it is, escape every bare "|"
        if text[i] == "\\" and i + 1 < len(text):
            out.append(text[i:i + 2])
            i += 2
            continue
        out.append("\\|" if text[i] == "|" else text[i])
        i += 1
    return "".join(out).strip()


def readable_norms(text) -> str:
    """Norm bars ``||x||`` as U+2016, ``‖x‖``: no pipe to escape, the Markdown source reads as the page."""
    return str(text).replace("||", "\u2016")


def markdown_row(cells) -> str:
    """One Markdown table row ``| a | b |`` with every cell's norms readable and the cell escaped."""
    return "| " + " | ".join(escape_cell(readable_norms(c)) for c in cells) + " |"


def markdown_table(header, rows) -> str:
    """A GitHub-flavoured Markdown table: header, delimiter row and rows, all cells escaped.

    Parameters
    ----------
    header : sequence of str
    rows : iterable of sequences
        Each row must have as many cells as the header.

    Raises
    ------
    ValueError
        If a row has a different number of cells than the header.
    """
    header = [str(h) for h in header]
    lines = [markdown_row(header), "|" + "|".join("---" for _ in header) + "|"]
    for i, row in enumerate(rows):
        row = list(row)
        if len(row) != len(header):
            raise ValueError(f"Markdown table row {i} has {len(row)} cells, the header has {len(header)}")
        lines.append(markdown_row(row))
    return "\n".join(lines) + "\n"


def glossary_table(path: str | Path) -> str:
    """The Markdown table (symbol, meaning) of a glossary TOML file of ``[[term]]`` entries.

    Raises ValueError naming the file, and the entry without a non-empty ``symbol`` and ``meaning``.
    """
    import tomllib

    from supercav.validation import InputFileError, load_toml

    try:  # a regular file of bounded size and nesting (a FIFO, a device, deep nesting: one line)
        terms = list(load_toml(path)["term"])
    except InputFileError:
        raise
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: expected a TOML file of [[term]] entries ({exc!r})") from None
    for i, term in enumerate(terms or [None], 1):  # no entry: entry 1 is missing
        if not (isinstance(term, dict) and set(term) == {"symbol", "meaning"}
                and all(isinstance(v, str) and v.strip() for v in term.values())):
            raise ValueError(f"{path} [[term]] {i}: expected the non-empty strings symbol and meaning, got {term!r}")
    return markdown_table(["symbol", "meaning"], ([t["symbol"], t["meaning"]] for t in terms))


def bound_rounding(frame: pd.DataFrame, columns, bound: float = ROUNDING_BOUND,
                   scale: str | None = None, trim_digits: bool = True) -> pd.DataFrame:
    """``frame`` with the rounding-level entries of ``columns`` written as bounds.

    An entry ``v`` of column ``c`` with ``|v| <= bound`` (times the row's value in the column
    ``scale``, e.g. ``"e_0"`` for error norms; ``None``: a relative quantity) is emptied, and the
    column ``c_below`` (placed after ``c``) holds the bound on that row, empty on the others. A
    column without such an entry keeps its values (no ``c_below``). ``trim_digits``: the other
    entries keep only the significant digits above the bound (``floor(log10(|v| / limit))``, at
    least 1), the digits that rounding noise of size ``limit`` leaves alone. A re-run on another
    CPU changes the digits of rounding noise, not the bound.

    Examples
    --------
    >>> t = bound_rounding(pd.DataFrame({"ratio": [0.5, 3.4567e-11, 3e-17]}), ["ratio"])
    >>> t.columns.tolist(), t["ratio"].tolist()[:2], t["ratio_below"].tolist()[2]
    (['ratio', 'ratio_below'], [0.5, 3.5e-11], 1e-13)
    """
    out = frame.copy()
    for c in columns:
        if c not in out:
            continue
        v = pd.to_numeric(out[c], errors="coerce").astype(float)
        limit = bound * (pd.to_numeric(out[scale], errors="coerce").abs().astype(float)
                         if scale is not None else pd.Series(1.0, index=out.index))
        at = (v.abs() <= limit) & (v != 0)
        if trim_digits:
            v = pd.Series([_trimmed(x, lim) for x, lim in zip(v, limit)], index=v.index, dtype=float)
        out[c] = v.where(~at)
        if at.any():
            out.insert(out.columns.get_loc(c) + 1, c + BOUND_SUFFIX,
                       pd.Series(np.where(at, limit, np.nan), index=out.index))
    return out


def _trimmed(value: float, limit: float) -> float:
    """``value`` to the significant digits above ``limit`` (12 at most: :data:`FLOAT_FORMAT`)."""
    if not (np.isfinite(value) and np.isfinite(limit) and limit > 0) or value == 0 or abs(value) <= limit:
        return value
    digits = int(min(12, max(1, np.floor(np.log10(abs(value) / limit)))))
    return float(f"{value:.{digits}g}")


def trimmed_above(values, limit):
    """``values`` (an array) each to the significant digits above the noise ``limit`` (a scalar or
    an array like ``values``): ``floor(log10(|v| / limit))`` digits, at least 1 and at most 12, as
    :func:`bound_rounding` keeps; entries at or below the limit, zeros and NaN unchanged.

    Examples
    --------
    >>> trimmed_above(np.array([0.123456789, 1.14243360134e-09, 1e-14]), 1e-13).tolist()
    [0.123456789, 1.142e-09, 1e-14]
    """
    v = np.asarray(values, dtype=float)
    lim = np.broadcast_to(np.asarray(limit, dtype=float), v.shape)
    return np.array([_trimmed(float(x), float(m)) for x, m in zip(v.ravel(), lim.ravel())],
                    dtype=float).reshape(v.shape)


def ratios_above(norms, level: float) -> np.ndarray:
    """The ratios ``norms[j+1] / norms[j]`` of the consecutive pairs whose both entries are above
    ``level`` (the rounding level of the run, absolute), each to the significant digits above the
    noise: ``floor(log10(min(norms[j], norms[j+1]) / level))``, at least 1 and at most 12, as
    :func:`trimmed_above` keeps for a norm (a ratio with a noise value is noise).

    Examples
    --------
    >>> ratios_above(np.array([1.0, 0.123456, 1.4e-9, 1e-13]), 1e-12).tolist()
    [0.123456, 1.13e-08]
    """
    en = np.asarray(norms, dtype=float)
    both = (en[:-1] > level) & (en[1:] > level)
    low = np.minimum(en[:-1], en[1:])[both]
    ratio = en[1:][both] / en[:-1][both]
    digits = [int(min(12, max(1, np.floor(np.log10(m / level))))) if np.isfinite(m) else 12 for m in low]
    return np.array([significant(float(q), d) for q, d in zip(ratio, digits)], dtype=float)


def bounded_pair(name: str, value, scale: float = 1.0, bound: float = ROUNDING_BOUND) -> dict:
    """``{name: value, name_below: None}``, or ``{name: None, name_below: bound * scale}`` when
    ``0 < |value| <= bound * scale``: one row of a table whose every row has both columns (a sweep's).

    Examples
    --------
    >>> bounded_pair("final_ratio", 0.25), bounded_pair("plateau", 2e-14, scale=10.0)
    ({'final_ratio': 0.25, 'final_ratio_below': None}, {'plateau': None, 'plateau_below': 1e-12})
    """
    v = None if value is None else float(value)
    low = v is not None and np.isfinite(v) and v != 0.0 and abs(v) <= bound * scale
    return {name: None if low else v, f"{name}{BOUND_SUFFIX}": float(f"{bound * scale:.3g}") if low else None}


def value_or_bound(frame: pd.DataFrame, column: str) -> pd.Series:
    """Column ``column`` of a table written by :func:`bound_rounding`: the value, or where it was
    rounding noise its bound (an upper bound on ``|value|``), as floats."""
    v = pd.to_numeric(frame[column], errors="coerce").astype(float)
    if column + BOUND_SUFFIX in frame:
        v = v.fillna(pd.to_numeric(frame[column + BOUND_SUFFIX], errors="coerce").astype(float))
    return v


def digits_fixed(kernel_difference: float, margin: float = 100.0) -> int:
    """Significant digits that a computation fixes when two CPUs' vector kernels give results
    differing by ``kernel_difference`` (relative), keeping a safety ``margin`` (a factor).

    ``floor(-log10(kernel_difference * margin))``, between 1 and 12 (:data:`FLOAT_FORMAT`). A value
    rounded to these digits changes from one kernel family to another only when it lies within
    ``kernel_difference`` of a rounding boundary, about once in ``margin`` values.

    Examples
    --------
    >>> digits_fixed(4.4e-9), digits_fixed(1e-11), digits_fixed(1e-16)
    (6, 9, 12)
    """
    if not (np.isfinite(kernel_difference) and kernel_difference > 0 and margin >= 1):
        raise ValueError(f"digits_fixed: expected kernel_difference > 0 and margin >= 1, "
                         f"got {kernel_difference!r}, {margin!r}")
    return int(min(12, max(1, np.floor(-np.log10(kernel_difference * margin)))))


def significant(values, digits: int):
    """``values`` (a float or an array) rounded to ``digits`` significant digits, elementwise;
    zeros, NaN and infinities unchanged, integer arrays returned as they are.

    Examples
    --------
    >>> significant(9.91158567233e-08, 6), significant(np.array([123456.0, 0.0, np.nan]), 3).tolist()
    (9.91159e-08, [123000.0, 0.0, nan])
    """
    if not (isinstance(digits, (int, np.integer)) and 1 <= digits <= 17):
        raise ValueError(f"significant: expected digits an integer in [1, 17], got {digits!r}")
    a = np.asarray(values)
    if a.dtype.kind not in "fc":
        return values
    if a.dtype.kind == "c":
        return significant(a.real, digits) + 1j * significant(a.imag, digits)
    # through the decimal string, so that the result is the float nearest the rounded decimal
    out = np.array([float(f"{x:.{digits}g}") if np.isfinite(x) and x != 0 else x for x in a.ravel()],
                   dtype=a.dtype).reshape(a.shape)
    return float(out) if np.ndim(values) == 0 else out


def quantized(values, digits: int):
    """``values`` (an array) on the grid of ``digits`` significant digits of its largest magnitude:
    every entry rounded to a multiple of ``10**(e - digits + 1)``, ``e`` the decimal exponent of
    ``max |values|`` (the same absolute step for all entries; NaN and infinities unchanged, integer
    arrays returned as they are).

    For an array whose entries' kernel-to-kernel differences are small against its largest entry
    (a matrix of Markov parameters, a trajectory), unlike :func:`significant`, which keeps
    ``digits`` of each entry, including the digits of entries at rounding level.

    Examples
    --------
    >>> quantized(np.array([2.5, 1.23456e-3, 4e-17]), 4).tolist()
    [2.5, 0.001, 0.0]
    """
    if not (isinstance(digits, (int, np.integer)) and 1 <= digits <= 17):
        raise ValueError(f"quantized: expected digits an integer in [1, 17], got {digits!r}")
    a = np.asarray(values)
    if a.dtype.kind not in "f" or a.size == 0:
        return values
    finite = np.isfinite(a)
    top = float(np.max(np.abs(a[finite]))) if finite.any() else 0.0
    if top == 0.0:
        return a.copy()
    exponent = int(np.floor(np.log10(top))) - digits + 1
    # IEEE-exact operations only (a division, rint, a multiplication): the same on every vector unit
    out = np.where(finite, np.rint(a / 10.0 ** exponent) * 10.0 ** exponent if exponent >= 0
                   else np.rint(a * 10.0 ** -exponent) / 10.0 ** -exponent, a)
    out[out == 0] = 0.0  # no -0.0
    return out.astype(a.dtype)


def round_significant(frame: pd.DataFrame, columns, digits: int) -> pd.DataFrame:
    """``frame`` with the numeric ``columns`` (those present) rounded to ``digits`` significant
    digits: for values whose later digits depend on the CPU's vector kernels (see :func:`digits_fixed`)."""
    out = frame.copy()
    for c in columns:
        if c in out:
            v = pd.to_numeric(out[c], errors="coerce").astype(float)
            out[c] = significant(v.to_numpy(), digits)
    return out


def _fmt_cell(x, digits: int) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (float, np.floating)):
        if np.isnan(x):
            return ""
        return f"{x:.{digits}g}"
    return str(x)


def to_markdown(df: pd.DataFrame, digits: int = 4) -> str:
    """A GitHub-style Markdown table of ``df`` (no extra dependency), floats to ``digits``.

    Headers and cells are escaped by :func:`markdown_table`.
    """
    return markdown_table([str(c) for c in df.columns],
                          ([_fmt_cell(x, digits) for x in row] for row in df.itertuples(index=False)))


def write_table(df: pd.DataFrame, out_dir: str | Path, name: str, markdown: bool = True,
                title: str | None = None, digits: int = 4, csv_digits: int | None = None) -> list[Path]:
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
    digits : int
        Significant digits of the Markdown copy.
    csv_digits : int, optional
        Significant digits of the CSV; default :data:`FLOAT_FORMAT` (12). Fewer for a table
        whose values end a long iteration, where the rounding of one CPU's kernels differs
        from another's beyond the 12th digit (``design_sensitivity``: 8).
    """
    if csv_digits is not None and not (isinstance(csv_digits, int) and 1 <= csv_digits <= 17):
        raise ValueError(f"csv_digits: expected an integer in [1, 17], got {csv_digits!r}")
    tables = Path(out_dir) / "tables"
    tables.mkdir(parents=True, exist_ok=True)
    csv = tables / f"{name}.csv"
    float_format = FLOAT_FORMAT if csv_digits is None else f"%.{csv_digits}g"
    df.to_csv(csv, index=False, float_format=float_format, lineterminator="\n")
    out = WrittenFiles([csv])
    if markdown:
        md = tables / f"{name}.md"
        text = (f"**{readable_norms(title)}**\n\n" if title else "") + to_markdown(df, digits)
        md.write_text(text, encoding="utf-8")
        out.append(md)
    return out


#: Key of a :func:`write_npz` file's stated precision: the significant digits of its largest
#: magnitude that each float array was rounded to (:func:`quantized`; absent: full precision).
NPZ_DIGITS_KEY = "significant_digits"


def write_npz(path: str | Path, significant_digits: int | None = None, **arrays) -> Path:
    """Write an uncompressed ``.npz`` whose bytes depend only on the arrays.

    ``numpy.savez`` writes through :mod:`zipfile` with ``force_zip64=True``, and
    what a ZIP64 entry's headers hold changed between CPython patch releases
    (3.11.2 writes "version made by" 2.0, 3.11.7 writes 4.5, for the same data).
    Here each array is serialised with :func:`numpy.lib.format.write_array` and
    stored with a fixed :class:`zipfile.ZipInfo` (1980-01-01 00:00, stored,
    Unix, mode 0600), so the file is plain ZIP 2.0 unless an entry needs ZIP64
    (4 GiB or more), whatever the Python release or the platform.

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write (its folder is created).
    significant_digits : int, optional
        Round every float array to these significant digits of its largest magnitude
        (:func:`quantized`) and store the number as the array :data:`NPZ_DIGITS_KEY`: for data
        whose later digits depend on the CPU's vector kernels, so that the file does not.
    **arrays : array_like
        The arrays, by name (each stored as ``name.npy``, as ``numpy.savez`` does).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile
    >>> p = write_npz(Path(tempfile.mkdtemp()) / "a.npz", x=[1.0, 2.0])
    >>> np.load(p)["x"].tolist()
    [1.0, 2.0]
    """
    import io
    import zipfile

    if significant_digits is not None:
        arrays = {k: quantized(np.asarray(v), significant_digits) for k, v in arrays.items()}
        arrays[NPZ_DIGITS_KEY] = np.int64(significant_digits)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, value in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=NPZ_DATE_TIME)
            info.compress_type = zipfile.ZIP_STORED
            info.create_system = 3  # Unix, whatever the platform (zipfile uses 0 on Windows)
            info.external_attr = 0o600 << 16
            zf.writestr(info, buffer.getvalue())
    return path


#: Time stamp of every entry of a :func:`write_npz` file (the earliest a ZIP file can hold).
NPZ_DATE_TIME = (1980, 1, 1, 0, 0, 0)
