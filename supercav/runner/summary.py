"""The summary page ``reports/README.md``: claims first, then the paper's figures, the errata,
an index of every table and figure, timings and the environment.

:func:`render_summary` is pure (the output folder in, Markdown out);
:func:`write_summary` writes it atomically. Used by :mod:`supercav.runner.reproduce` when a run
commits, and by ``reproduce --check`` through the same code.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import platform
import re
import tempfile
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence
from urllib.parse import quote

from supercav.paths import repo_root
from supercav.runner import staging
from supercav.runner.staging import COMMIT_MARKER

if TYPE_CHECKING:  # annotations only: the summary reads the specs, the runner owns them
    from supercav.runner.reproduce import NotebookSpec


#: Prefix of the temporary files :func:`write_summary` creates in ``out_dir``.
SUMMARY_TMP_PREFIX = ".README-"
#: Folder of Markdown sections that notebooks contribute to the summary.
SUMMARY_SECTIONS_DIR = "summary_sections"
SUMMARY_NAME = "README.md"
#: Distributions whose versions the summary records (besides Python).
KEY_PACKAGES = ("numpy", "scipy", "control", "matplotlib", "pandas", "papermill")
FIGURE_SUFFIXES = (".png", ".svg", ".pdf", ".jpg", ".jpeg", ".gif")
THUMBNAIL_SUFFIXES = (".png", ".jpg", ".jpeg", ".gif", ".svg")
#: Paper figures (``figures/fig<N>_*``) shown inline in the summary; Figure 1, the block
#: diagram, is linked with notebook 04's outputs.
PAPER_FIGURE = re.compile(r"^figures/fig(\d+)_[^/]*$")
INLINE_PAPER_FIGURES = range(2, 8)
INLINE_FIGURE_WIDTH = 600
#: Tables whose name contains this are inlined in the summary's errata section.
ERRATA_MARK = "errata"
#: Timing tables written by ``python -m supercav bench`` (no notebook owns them).
BENCH_OUTPUTS = ("tables/benchmarks.csv", "tables/benchmarks.md",
                 "tables/benchmarks_large.csv", "tables/benchmarks_large.md")
#: Upper bound of the summary's size in bytes (checked by tests/test_summary.py).
SUMMARY_SIZE_LIMIT = 25_000



def read_commit_marker(
    out_dir: str | os.PathLike, notebooks: Sequence[NotebookSpec] = ()
) -> list[str] | None:
    """Notebooks listed by ``out_dir``'s commit marker (see the module docstring).

    Parameters
    ----------
    out_dir : path-like
        Output root.
    notebooks : sequence of NotebookSpec
        All known notebooks: an unreadable or malformed marker lists them all.

    Returns
    -------
    list of str or None
        ``None`` when there is no marker (the last commit completed).
    """
    raw = staging.marker_bytes(Path(out_dir))
    if raw is None:
        return None
    try:
        names = json.loads(raw.decode("utf-8"))["notebooks"]
        if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
            return names
    except (ValueError, KeyError, TypeError):
        pass
    return [nb.name for nb in notebooks] or ["(unknown notebooks)"]


def python_series(version: str | None = None) -> str:
    """``"major.minor"`` of a Python version string (default: the running interpreter's).

    Examples
    --------
    >>> python_series("3.11.2")
    '3.11'
    """
    version = platform.python_version() if version is None else version
    return ".".join(version.split(".")[:2])


def package_versions(packages: Iterable[str] = KEY_PACKAGES) -> dict[str, str]:
    """Versions of Python and the given distributions (``"not installed"`` if absent).

    Python is given as its release series (``"3.11"``): the outputs do not depend
    on the patch release (``reproduce --check`` passes on 3.11.2 and on 3.11.7),
    and the summary must be the same file on every Python the project admits.
    """
    versions = {"python": python_series()}
    for name in packages:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


#: Folders of ``data/`` that the notebooks read. ``data/sweeps/`` is the sweep command's: each
#: sweep's manifest records its file's hash, and notebook 09 reports whether it is current.
NOTEBOOK_INPUT_FOLDERS = ("data/vehicles", "data/scenarios")


def parameter_file_hashes(repo: Path) -> dict[str, str]:
    """SHA-256 of every parameter file the notebooks read (``*.toml`` below
    :data:`NOTEBOOK_INPUT_FOLDERS`), by path relative to ``repo`` (sorted)."""
    files = [p for folder in NOTEBOOK_INPUT_FOLDERS for p in (repo / folder).rglob("*.toml") if p.is_file()]
    return {
        rel: hashlib.sha256((repo / rel).read_bytes()).hexdigest()
        for rel in sorted(p.relative_to(repo).as_posix() for p in files)
    }


def _link(rel: str) -> str:
    return quote(rel, safe="/-_.~")


def _injected_parameters(executed: Path) -> dict[str, Any]:
    """Parameters recorded in an executed copy (without ``out_dir``)."""
    try:
        meta = json.loads(executed.read_text(encoding="utf-8"))["metadata"]["papermill"]
        params = dict(meta.get("parameters", {}))
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    params.pop("out_dir", None)
    return params


def _run_kind(out_dir: Path, nb: NotebookSpec) -> str | None:
    """How a notebook's executed copy ran: "quick", "custom", "default", or None (not run)."""
    executed = out_dir / nb.executed_path
    if not executed.is_file():
        return None
    params = _injected_parameters(executed)
    if not params:
        return "default"
    return "quick" if nb.quick_parameters and params == dict(nb.quick_parameters) else "custom"


def _reproducibility_note(notebooks: Sequence[NotebookSpec]) -> list[str]:
    """What a rerun reproduces byte for byte, and what it does not (the timing outputs)."""
    from supercav.report.tables import FLOAT_FORMAT

    digits = FLOAT_FORMAT.strip("%g").lstrip(".")
    timing = sorted({rel for nb in notebooks for rel in nb.timing_outputs})
    return [
        f"Floats in the CSV tables have {digits} significant digits (`design_sensitivity` 8: its "
        "values end a long iteration whose rounding differs between CPUs), in the Markdown copies 4. "
        "In the environment of `requirements-lock.txt` a rerun reproduces every file byte for "
        "byte (`python -m supercav reproduce --check` shows it) except the wall-clock timings: "
        + ", ".join(f"`{rel}`" for rel in timing) + ".", ""]


def _banner(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    """A warning at the top when notebooks ran with ``--quick`` or other non-default parameters."""
    kinds = {nb.name: _run_kind(out_dir, nb) for nb in notebooks}
    quick = [name for name, kind in kinds.items() if kind == "quick"]
    custom = [name for name, kind in kinds.items() if kind == "custom"]
    lines = []
    if quick:
        lines += [
            f"> **Quick run (`--quick`).** {', '.join(f'`{n}`' for n in quick)} ran with reduced "
            "parameters (fewer trials, draws and grid points, shorter horizons): a smoke test, "
            "not the reproduction. Run `python -m supercav reproduce` for the full results.", ""]
    if custom:
        lines += [
            f"> **Non-default parameters:** {', '.join(f'`{n}`' for n in custom)} (listed under "
            "[Notebooks, tables and figures](#notebooks-tables-and-figures)).", ""]
    return lines


def _summary_sections(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    """The claims sections of ``summary_sections/`` inline (notebook order, then sorted).

    Other summary sections (for example notebook 09's sweep summary) are linked from the
    index under the notebook that writes them, not inlined, so the page stays short.
    """
    lines = []
    for path in _claims_sections(out_dir, notebooks):
        rel = path.relative_to(out_dir).as_posix()
        lines += [f"<!-- from {rel} -->", _markdown_of(path, rel), ""]
    return lines


def _claims_sections(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[Path]:
    folder = out_dir / SUMMARY_SECTIONS_DIR
    if not folder.is_dir():
        return []
    ordered = [folder / f"{nb.name}.md" for nb in notebooks]
    others = sorted(p for p in folder.glob("*.md") if p not in ordered)
    return [p for p in [*ordered, *others] if p.is_file() and "claims" in p.stem]


def _markdown_of(path: Path, rel: str) -> str:
    """A Markdown file's text for the summary; a note instead if it is not readable UTF-8."""
    try:
        return path.read_bytes().decode("utf-8").strip()
    except UnicodeDecodeError as exc:
        return f"(`{rel}` is not shown: it is not UTF-8 text, {exc.reason} at byte {exc.start})"
    except OSError as exc:
        return f"(`{rel}` is not shown: it cannot be read, {exc.strerror or exc})"


def _present(out_dir: Path, folder: str) -> list[str]:
    """Files below ``out_dir/folder`` as sorted output-relative POSIX paths."""
    if not (out_dir / folder).is_dir():
        return []
    return [f"{folder}/{rel}" for rel in sorted(staging.snapshot(out_dir / folder))]


def _paper_figure_number(rel: str) -> int | None:
    match = PAPER_FIGURE.match(rel)
    return int(match.group(1)) if match else None


def _paper_figures_section(out_dir: Path) -> list[str]:
    """Figures 2-7 of the paper inline (one image per file, PNG preferred), in figure order."""
    by_stem: dict[str, list[str]] = {}
    for rel in _present(out_dir, "figures"):
        number = _paper_figure_number(rel)
        if number in INLINE_PAPER_FIGURES and rel.lower().endswith(FIGURE_SUFFIXES):
            by_stem.setdefault(str(PurePosixPath(rel).with_suffix("")), []).append(rel)
    if not by_stem:
        return []
    lines = ["## Figures of the paper", "",
             "As reproduced here (both model variants where they differ); each image links to its "
             "file.", ""]
    # in figure order; the printed model ("paper") before the consistent one
    for stem in sorted(by_stem, key=lambda st: (_paper_figure_number(st + ".x"), "consistent" in st, st)):
        files = by_stem[stem]
        shown = next((f for suffix in THUMBNAIL_SUFFIXES for f in files if f.lower().endswith(suffix)),
                     files[0])
        name = PurePosixPath(stem).name
        lines += [f"**Figure {_paper_figure_number(shown)}** · `{name}`", "",
                  f'<a href="{_link(shown)}"><img src="{_link(shown)}" alt="{name}" '
                  f'width="{INLINE_FIGURE_WIDTH}"></a>', ""]
    return lines


def _errata_section(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    """Every ``tables/*errata*.md`` inline, in the order of the notebooks that write them."""
    tables = [rel for rel in _present(out_dir, "tables")
              if rel.endswith(".md") and ERRATA_MARK in PurePosixPath(rel).stem]
    if not tables:
        return []
    order = {rel: i for i, rel in enumerate(_owned_stems(notebooks))}
    tables.sort(key=lambda rel: (order.get(_stem(rel), len(order)), rel))
    lines = ["## Errata", ""]
    for rel in tables:
        lines += [_errata_markdown(out_dir, rel), "",
                  f"Full table: [{rel}]({_link(rel)})", ""]
    return lines


#: Columns of an errata table left to its full copy in the summary, to keep the page short:
#: the printed text (the correction column says what is meant) and the numbers of the fixed
#: model that the claims and the fin-zero column already summarise.
ERRATA_SUMMARY_DROP = ("printed", "effect_on_A_B", "poles_with_fix")


def _errata_markdown(out_dir: Path, rel: str) -> str:
    """An errata table for the summary: from its CSV without :data:`ERRATA_SUMMARY_DROP`, else as written."""
    csv = out_dir / (rel[:-3] + ".csv")
    md = _markdown_of(out_dir / rel, rel)
    try:
        import pandas as pd

        from supercav.report.tables import to_markdown

        df = pd.read_csv(csv, dtype=str, keep_default_na=False)
    except (OSError, ValueError, UnicodeDecodeError):
        return md
    kept = df[[c for c in df.columns if c not in ERRATA_SUMMARY_DROP]]
    first = md.splitlines()[0] if md else ""
    title = f"{first}\n\n" if first.startswith("**") else ""
    return title + to_markdown(kept).strip()


def _stem(rel: str) -> str:
    return str(PurePosixPath(rel).with_suffix(""))


def _owned_stems(notebooks: Sequence[NotebookSpec]) -> list[str]:
    """Output stems (``tables/x``, ``figures/y``) in notebook order."""
    stems: dict[str, None] = {}
    for nb in notebooks:
        for rel in (*nb.expected_outputs, *nb.timing_outputs):
            stems[_stem(rel)] = None
    return list(stems)


def _table_entry(out_dir: Path, stem: str, files: Sequence[str]) -> str:
    """A table's name linked to its Markdown copy, else to its CSV."""
    md = next((f for f in files if f.endswith(".md")), None)
    main = md or next((f for f in files if f.endswith(".csv")), files[0])
    return f"[{PurePosixPath(stem).name}]({_link(main)})"


def _figure_entry(stem: str, files: Sequence[str]) -> str:
    name = PurePosixPath(stem).name
    if len(files) == 1:
        return f"[{name}]({_link(files[0])})"
    return f"{name} (" + ", ".join(f"[{PurePosixPath(f).suffix[1:]}]({_link(f)})" for f in files) + ")"


def _group(files: Iterable[str]) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for rel in sorted(files):
        groups.setdefault(_stem(rel), []).append(rel)
    return groups


def _index_lines(out_dir: Path, stems: Sequence[str], groups: Mapping[str, list[str]],
                 list_figures: bool = False) -> list[str]:
    tables = [st for st in stems if st.startswith("tables/") and st in groups]
    figures = [st for st in stems if st.startswith("figures/") and st in groups]
    sections = [st for st in stems if st.startswith(f"{SUMMARY_SECTIONS_DIR}/") and st in groups]
    lines = []
    if tables:  # one line, like the figures: the page stays a summary (issue: under 25 KB)
        lines += ["Tables: " + " · ".join(_table_entry(out_dir, st, groups[st]) for st in tables), ""]
    if figures and list_figures:  # no executed copy shows these: link each
        lines += ["Figures: " + " · ".join(_figure_entry(st, groups[st]) for st in figures), ""]
    elif figures:  # counted, not listed: the executed copy shows each one (the page stays short)
        lines += [f"Figures: {len(figures)}, shown in the executed copy (files in `figures/`).", ""]
    if sections:
        lines += ["Summary: " + " · ".join(f"[{PurePosixPath(st).name}]({_link(groups[st][0])})"
                                           for st in sections), ""]
    return lines


def _timing_files(notebooks: Sequence[NotebookSpec]) -> set[str]:
    return {*BENCH_OUTPUTS, *(rel for nb in notebooks for rel in nb.timing_outputs)}


def _index_section(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    """Links to every table and figure, grouped by the notebook that writes it (not inlined)."""
    timing = {_stem(rel) for rel in _timing_files(notebooks)}
    present = [rel for rel in _present(out_dir, "tables") + _present(out_dir, "figures")
               if _stem(rel) not in timing]
    inlined = {p.relative_to(out_dir).as_posix() for p in _claims_sections(out_dir, notebooks)}
    present += [rel for rel in _present(out_dir, SUMMARY_SECTIONS_DIR) if rel not in inlined]
    groups = _group(present)
    lines = ["## Notebooks, tables and figures", "",
             "Every table in full, by the notebook that writes it: each link opens the Markdown copy "
             "(the CSV of the same name sits beside it; tables of hundreds of rows are CSV only).", ""]
    claimed: set[str] = set()
    for nb in notebooks:
        stems = [_stem(rel) for rel in nb.expected_outputs]
        stems = list(dict.fromkeys(st for st in stems if st not in timing))
        # files of the same stem family the notebook did not declare (e.g. the .md of a .csv)
        claimed.update(stems)
        kind = _run_kind(out_dir, nb)
        description = nb.description.replace("|", "\\|")
        lines += [f"### {nb.name}", ""]
        if kind is None:
            lines += [f"{description}. Not run into this folder.", ""]
        else:
            params = _injected_parameters(out_dir / nb.executed_path)
            shown = ", ".join(f"`{k}={v!r}`" for k, v in sorted(params.items()))
            label = " (`--quick`)" if kind == "quick" else ""
            lines += [f"{description}. Executed copy: [{nb.executed_path}]({_link(nb.executed_path)})"
                      + (f"; parameters: {shown}{label}." if shown else " (default parameters)."), ""]
        lines += _index_lines(out_dir, stems, groups)
    others = [st for st in groups if st not in claimed]
    if others:
        lines += ["### Other outputs", "", *_index_lines(out_dir, others, groups, list_figures=True)]
    return lines


def _timing_section(out_dir: Path, notebooks: Sequence[NotebookSpec]) -> list[str]:
    """Links to the timing tables and figures (wall-clock; they differ from run to run)."""
    timing = _timing_files(notebooks)
    present = [rel for rel in _present(out_dir, "tables") + _present(out_dir, "figures")
               if rel in timing or _stem(rel) in {_stem(t) for t in timing}]
    if not present:
        return []
    groups = _group(present)
    owners = {"tables/benchmarks": "`python -m supercav bench`",
              "tables/benchmarks_large": "`python -m supercav bench --large`"}
    for nb in notebooks:
        owners.update({_stem(rel): nb.name for rel in nb.timing_outputs})
    lines = ["## Timing tables", "",
             "Wall-clock measurements: not deterministic, they change on every run (speed ratios "
             "are measured side by side in one run).", ""]
    order = {name: i for i, name in enumerate(nb.name for nb in notebooks)}
    # the benchmark command's tables first, then the notebooks' in notebook order
    for stem in sorted(groups, key=lambda st: (order.get(owners.get(st, ""), -1), st)):
        entry = (_table_entry(out_dir, stem, groups[stem]) if stem.startswith("tables/")
                 else _figure_entry(stem, groups[stem]))
        lines.append(f"{entry} — from {owners.get(stem, 'unknown')}")
    return [*lines, ""]


def _environment_section(repo: Path) -> list[str]:
    from supercav.report.tables import markdown_table  # the one table writer (escapes every cell)

    lines = ["## Environment", "", markdown_table(["Package", "Version"], package_versions().items()).rstrip("\n")]
    lines += ["", "## Parameter files", ""]
    hashes = parameter_file_hashes(repo)
    if hashes:
        lines.append(markdown_table(["File", "SHA-256"], ([f"`{rel}`", f"`{digest}`"] for rel, digest
                                                         in hashes.items())).rstrip("\n"))
    else:
        lines.append("(no data/**/*.toml files)")
    return [*lines, ""]


def _interrupted_section(names: Sequence[str]) -> list[str]:
    if not names:
        return []
    listed = ", ".join(f"`{n}`" for n in names)
    return [
        f"> **Warning: this folder may be inconsistent.** A regeneration was interrupted while "
        f"moving its outputs here (marker `{COMMIT_MARKER}`). The outputs of {listed} may mix "
        "two runs. Re-run `python -m supercav reproduce` for them before relying on them.",
        "",
    ]


def render_summary(
    out_dir: Path,
    notebooks: Sequence[NotebookSpec],
    repo: Path,
    *,
    interrupted: Sequence[str] | None = None,
) -> str:
    """Return the summary Markdown for ``out_dir`` (see :func:`write_summary`)."""
    if interrupted is None:
        interrupted = read_commit_marker(out_dir, notebooks) or []
    lines = [
        "# Reproduction report",
        "",
        *_banner(out_dir, notebooks),
        *_interrupted_section(interrupted),
        "Generated by `python -m supercav reproduce`; regenerate rather than edit. Claims, the "
        "paper's figures and the errata first; every table in full is linked below, by notebook.",
        "",
        *_reproducibility_note(notebooks),
        *_summary_sections(out_dir, notebooks),
        *_paper_figures_section(out_dir),
        *_errata_section(out_dir, notebooks),
        *_index_section(out_dir, notebooks),
        *_environment_section(repo),
        *_timing_section(out_dir, notebooks),
    ]
    text = re.sub(r"\n{3,}", "\n\n", "\n".join(lines))
    return text.rstrip() + "\n"


def write_summary(
    out_dir: str | os.PathLike,
    notebooks: Sequence[NotebookSpec],
    repo: str | os.PathLike | None = None,
    *,
    interrupted: Sequence[str] | None = None,
) -> Path:
    """Write ``<out_dir>/README.md`` describing the outputs present in ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Output root.
    notebooks : sequence of NotebookSpec
        The notebooks to describe (all known ones, whether run now or earlier);
        each is listed with its executed copy and injected overrides if present.
    repo : path-like, optional
        Repository root (for ``data/**/*.toml``); default :func:`repo_root`.
    interrupted : sequence of str, optional
        Notebooks whose outputs may mix two runs (an interrupted commit);
        default: those listed by ``out_dir``'s commit marker, if any. When
        non-empty, a warning naming them opens the summary.

    Returns
    -------
    pathlib.Path
        The summary file.

    Notes
    -----
    A page a reader scans in a minute (well under :data:`SUMMARY_SIZE_LIMIT`
    bytes), built from the registry and the files present, so that a new
    notebook or table appears without changes here. In order: a banner if
    notebooks ran with ``--quick`` (or other non-default parameters); the
    interrupted-commit warning, if any; ``summary_sections/<name>.md``
    contributed by the notebooks (the claims first, then in notebook order,
    then any others sorted); Figures 2-7 of the paper inline
    (``figures/fig<N>_*``, :data:`INLINE_PAPER_FIGURES`); every
    ``tables/*errata*.md`` inline; links to every other table (Markdown, CSV,
    row count) and figure, grouped by the notebook whose ``expected_outputs``
    name it (others under "Other outputs"); package versions and SHA-256 of
    ``data/**/*.toml``; last, links to the timing tables
    (``NotebookSpec.timing_outputs`` and :data:`BENCH_OUTPUTS`). The content
    is deterministic: no timestamps, sorted listings, relative links. The
    file is replaced atomically.
    """
    out_dir = Path(out_dir)
    repo = Path(repo) if repo is not None else repo_root()
    text = render_summary(out_dir, notebooks, repo, interrupted=interrupted)
    target = out_dir / SUMMARY_NAME
    fd, tmp = tempfile.mkstemp(prefix=SUMMARY_TMP_PREFIX, suffix=".md", dir=out_dir)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 is for the temporary file only
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


# --------------------------------------------------------------------------- driver


