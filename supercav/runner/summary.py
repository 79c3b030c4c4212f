"""The summary page ``reports/README.md``, rendered from the files present in an output folder.

In order: a banner for a quick or non-default run; the claims sections of ``summary_sections/``;
Figures 2-7 of the paper inline; the errata tables; links to every table and figure by notebook;
package versions and SHA-256 of the parameter files; the timing tables. Deterministic: no
timestamps, sorted listings, relative links. :func:`render_summary` is pure."""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import platform
import re
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Mapping, Sequence
from urllib.parse import quote

from supercav.runner.publish import write_text
from supercav.runner.outputs_check import regular_files

SUMMARY_NAME = "README.md"
SUMMARY_SECTIONS_DIR = "summary_sections"  # Markdown the notebooks contribute (claims inlined)
KEY_PACKAGES = ("numpy", "scipy", "control", "matplotlib", "pandas", "papermill")
FIGURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".gif", ".svg", ".pdf")  # the one shown inline: the first present
#: Paper figures (``figures/fig<N>_*``) shown inline: 2-7 (Figure 1, the block diagram, is linked).
PAPER_FIGURE = re.compile(r"^figures/fig(\d+)_[^/]*$")
#: Columns of an errata table left to its full copy (the printed text, the numbers, the measured effect: the
#: summary keeps what is wrong, where, and its status or correction).
ERRATA_SUMMARY_DROP = ("printed", "effect_on_A_B", "poles_with_fix", "fin_to_q_zero_with_fix", "effect_in_this_run")
#: Timing tables written by ``python -m supercav bench`` (no notebook owns them).
BENCH_OUTPUTS = ("tables/benchmarks.csv", "tables/benchmarks.md")
#: Folders of ``data/`` whose ``*.toml`` the notebooks read (``data/sweeps/`` is the sweeps').
NOTEBOOK_INPUT_FOLDERS = ("data/vehicles", "data/scenarios")
SUMMARY_SIZE_LIMIT = 25_000  # bytes: a page read in a minute (tests/test_summary.py)


def python_series(version: str | None = None) -> str:
    """``"major.minor"`` of ``version`` (default: the running Python's): ``"3.11.2"`` -> ``"3.11"``.

    No output depends on the patch release, so the summary is one file on every 3.11."""
    return ".".join((platform.python_version() if version is None else version).split(".")[:2])


def package_versions(packages: Iterable[str] = KEY_PACKAGES) -> dict[str, str]:
    """Python's series and the versions of ``packages`` (``"not installed"`` if absent)."""
    versions = {"python": python_series()}
    for name in packages:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def parameter_file_hashes(repo: Path) -> dict[str, str]:
    """SHA-256 of each ``*.toml`` below :data:`NOTEBOOK_INPUT_FOLDERS`, by sorted relative path."""
    files = sorted(p.relative_to(repo).as_posix() for folder in NOTEBOOK_INPUT_FOLDERS
                   for p in (repo / folder).rglob("*.toml") if p.is_file())
    return {rel: hashlib.sha256((repo / rel).read_bytes()).hexdigest() for rel in files}


def _link(rel: str) -> str:
    return quote(rel, safe="/-_.~")


def _stem(rel: str) -> str:
    return str(PurePosixPath(rel).with_suffix(""))


def _present(out_dir: Path, folder: str) -> list[str]:
    """Regular files below ``out_dir/folder`` (:func:`~.outputs_check.regular_files`), sorted."""
    return sorted(f"{folder}/{rel}" for rel in regular_files(out_dir / folder))


def _parameters(out_dir: Path, nb: Any) -> dict[str, Any] | None:
    """Parameters injected into a notebook's executed copy (without ``out_dir``); None: not run."""
    executed = out_dir / nb.executed_path
    try:
        params = dict(json.loads(executed.read_text(encoding="utf-8"))["metadata"]["papermill"]["parameters"])
    except (OSError, ValueError, KeyError, TypeError, RecursionError):  # an untrusted file
        return {} if executed.is_file() else None
    return {key: value for key, value in params.items() if key != "out_dir"}


def _markdown_of(path: Path, rel: str) -> str:
    """A Markdown file's text; a note instead if it is not readable UTF-8."""
    try:
        return path.read_bytes().decode("utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        return f"(`{rel}` is not shown: it is not readable UTF-8 text, {exc})"


def _banner(out_dir: Path, notebooks: Sequence[Any], quick: bool) -> list[str]:
    """A warning when notebooks ran with ``--quick`` or other non-default parameters."""
    changed = ", ".join(f"`{nb.name}`" for nb in notebooks if _parameters(out_dir, nb))
    if changed and quick:
        return [f"> **Quick run (`--quick`).** {changed} ran with reduced parameters (fewer "
                "trials, draws and grid points, shorter horizons): a smoke test, not the reproduction. "
                "Run `python -m supercav reproduce` for the full results.", ""]
    return [f"> **Non-default parameters:** {changed} (listed under "
            "[Notebooks, tables and figures](#notebooks-tables-and-figures)).", ""] if changed else []


def _reproducibility_note(timing: Iterable[str]) -> list[str]:
    from supercav.report.tables import CSV_DIGITS
    return [f"CSV floats: at most {CSV_DIGITS} significant digits, fewer where the CPU's vector kernels would "
            "change the last ones (docs/reproducibility.md); Markdown copies: 4. With `requirements-lock.txt` a "
            "rerun reproduces every file byte for byte (`python -m supercav reproduce --check`) except the "
            "wall-clock timings: "
            + ", ".join(f"`{rel}`" for rel in sorted(set(timing))) + ".", ""]


def _claims_sections(out_dir: Path, notebooks: Sequence[Any]) -> list[Path]:
    """``summary_sections/*claims*.md``: in notebook order, then sorted."""
    folder = out_dir / SUMMARY_SECTIONS_DIR
    ordered = [folder / f"{nb.name}.md" for nb in notebooks]
    others = sorted(p for p in folder.glob("*.md") if p not in ordered) if folder.is_dir() else []
    return [p for p in [*ordered, *others] if p.is_file() and "claims" in p.stem]


def _figure_number(rel: str) -> int | None:
    return int(match.group(1)) if (match := PAPER_FIGURE.match(rel)) else None


def _paper_figures(out_dir: Path) -> list[str]:
    """Figures 2-7 of the paper inline (one image per figure, PNG preferred), in figure order."""
    by_stem: dict[str, list[str]] = {}
    for rel in _present(out_dir, "figures"):
        if _figure_number(rel) in range(2, 8) and rel.lower().endswith(FIGURE_SUFFIXES):
            by_stem.setdefault(_stem(rel), []).append(rel)
    if not by_stem:
        return []
    lines = ["## Figures of the paper", "",
             "As reproduced (both variants where they differ).", ""]
    # in figure order; the printed model ("paper") before the consistent one
    for stem in sorted(by_stem, key=lambda st: (_figure_number(st + ".x"), "consistent" in st, st)):
        files = by_stem[stem]
        shown = next((f for s in FIGURE_SUFFIXES for f in files if f.lower().endswith(s)), files[0])
        name = PurePosixPath(stem).name
        lines += [f"**Figure {_figure_number(shown)}** · `{name}`", "",
                  f'<img src="{_link(shown)}" alt="Figure {_figure_number(shown)}" width="600">', ""]
    return lines


def _errata_markdown(out_dir: Path, rel: str) -> str:
    """An errata table from its CSV without :data:`ERRATA_SUMMARY_DROP`, else as written."""
    md = _markdown_of(out_dir / rel, rel)
    try:
        import pandas as pd
        from supercav.report.tables import to_markdown
        df = pd.read_csv(out_dir / (rel[:-3] + ".csv"), dtype=str, keep_default_na=False)
    except (OSError, ValueError, UnicodeDecodeError):
        return md
    title = md.splitlines()[0] + "\n\n" if md.startswith("**") else ""
    return title + to_markdown(df[[c for c in df.columns if c not in ERRATA_SUMMARY_DROP]]).strip()


def _errata(out_dir: Path, stems: Sequence[str]) -> list[str]:
    """Every ``tables/*errata*.md`` inline, in the order of the notebooks that write them."""
    tables = [rel for rel in _present(out_dir, "tables")
              if rel.endswith(".md") and "errata" in PurePosixPath(rel).stem]
    order = {stem: i for i, stem in enumerate(stems)}
    lines = ["## Errata", ""] if tables else []
    for rel in sorted(tables, key=lambda rel: (order.get(_stem(rel), len(order)), rel)):
        lines += [_errata_markdown(out_dir, rel), "", f"Full table: [{rel}]({_link(rel)})", ""]
    return lines


def _group(files: Iterable[str]) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for rel in sorted(files):
        groups.setdefault(_stem(rel), []).append(rel)
    return groups


def _entry(stem: str, files: Sequence[str]) -> str:
    """A table's name linked to its Markdown copy (else its CSV); a figure's to each of its files."""
    name = PurePosixPath(stem).name
    if stem.startswith("tables/") or len(files) == 1:
        main = next((f for suffix in (".md", ".csv") for f in files if f.endswith(suffix)), files[0])
        return f"[{name}]({_link(main if stem.startswith('tables/') else files[0])})"
    return f"{name} (" + ", ".join(f"[{PurePosixPath(f).suffix[1:]}]({_link(f)})" for f in files) + ")"


def _index_lines(stems: Sequence[str], groups: Mapping[str, list[str]], list_figures: bool = False,
                 n_timing: int = 0) -> list[str]:
    tables, figures, sections = ([st for st in stems if st.startswith(f"{kind}/") and st in groups]
                                 for kind in ("tables", "figures", SUMMARY_SECTIONS_DIR))
    lines = []
    if tables:  # one line: the page stays a summary
        lines += ["Tables: " + " · ".join(_entry(st, groups[st]) for st in tables), ""]
    if figures or n_timing:  # a notebook's are counted (its executed copy shows each, timing ones too)
        lines += ["Figures: " + " · ".join(_entry(st, groups[st]) for st in figures) if list_figures else
                  f"Figures: {len(figures) + n_timing}.", ""]
    if sections:
        lines += ["Summary: " + " · ".join(_entry(st, groups[st]) for st in sections), ""]
    return lines


def _index(out_dir: Path, notebooks: Sequence[Any], timing: set[str], inlined: set[str], quick: bool) -> list[str]:
    """Links to every table and figure, grouped by the notebook that writes it."""
    present = [rel for rel in _present(out_dir, "tables") + _present(out_dir, "figures") if _stem(rel) not in timing]
    groups = _group(present + [rel for rel in _present(out_dir, SUMMARY_SECTIONS_DIR) if rel not in inlined])
    lines = ["## Notebooks, tables and figures", "",
             "Every table, by the notebook that writes it: Markdown (the CSV beside it; long tables CSV only); "
             "its figures are counted, each shown in its executed copy.", ""]
    claimed: set[str] = set()
    figures = {_stem(rel) for rel in _present(out_dir, "figures")}
    for nb in notebooks:
        stems = list(dict.fromkeys(_stem(rel) for rel in nb.outputs if _stem(rel) not in timing))
        claimed.update(stems)
        params = _parameters(out_dir, nb)
        description = nb.description.replace("|", "\\|")
        lines += [f"### {nb.name}", ""]
        if params is None:
            lines += [f"{description}. Not run into this folder.", ""]
        else:
            shown = ", ".join(f"`{k}={v!r}`" for k, v in sorted(params.items()))
            label = " (`--quick`)" if quick else ""
            lines += [f"{description}. [Executed copy]({_link(nb.executed_path)})"
                      + (f"; parameters: {shown}{label}." if shown else "."), ""]  # defaults: the banner says otherwise
        lines += _index_lines(stems, groups, n_timing=len({_stem(rel) for rel in nb.timing_outputs
                                                           if rel.startswith("figures/")} & figures))
    others = [st for st in groups if st not in claimed]
    if others:
        lines += ["### Other outputs", "", *_index_lines(others, groups, list_figures=True)]
    return lines


def _environment(repo: Path) -> list[str]:
    from supercav.report.tables import markdown_table  # the one table writer (escapes every cell)
    hashes = parameter_file_hashes(repo)
    hash_table = markdown_table(["File", "SHA-256"], ([f"`{rel}`", f"`{digest}`"] for rel, digest in hashes.items()))
    return ["## Environment", "", markdown_table(["Package", "Version"], package_versions().items()).rstrip("\n"),
            "", "## Parameter files", "", hash_table.rstrip("\n") if hashes else "(no data/**/*.toml files)", ""]


def _timing(out_dir: Path, notebooks: Sequence[Any], timing: set[str]) -> list[str]:
    """Links to the timing tables and figures (the bench command's first, then by notebook)."""
    groups = _group(rel for rel in _present(out_dir, "tables") + _present(out_dir, "figures") if _stem(rel) in timing)
    if not groups:
        return []
    owners = {"tables/benchmarks": "`python -m supercav bench --large`", **{_stem(rel): nb.name for nb in notebooks for rel in nb.timing_outputs}}
    order = {nb.name: i for i, nb in enumerate(notebooks)}
    lines = ["## Timing tables", "",
             "Wall-clock measurements: they change on every run.", ""]
    for stem in sorted(groups, key=lambda st: (order.get(owners.get(st, ""), -1), st)):
        lines.append(f"{_entry(stem, groups[stem])} — from {owners.get(stem, 'unknown')}")
    return [*lines, ""]


def render_summary(out_dir: Path, notebooks: Sequence[Any], repo: Path, *, quick: bool = False) -> str:
    """The summary Markdown of ``out_dir`` (see the module docstring).

    Parameters
    ----------
    notebooks : sequence of supercav.studies.notebook_params.Notebook
        All the notebooks, run now or earlier (``name``, ``outputs``, ``timing_outputs``,
        ``description``, ``executed_path``); ``repo`` is the root holding ``data/``.
    quick : bool
        The run used ``--quick``: the notebooks with injected parameters ran reduced.
    """
    timing = {_stem(rel) for rel in (*BENCH_OUTPUTS, *(rel for nb in notebooks for rel in nb.timing_outputs))}
    claims = [path.relative_to(out_dir).as_posix() for path in _claims_sections(out_dir, notebooks)]
    stems = list(dict.fromkeys(_stem(rel) for nb in notebooks for rel in (*nb.outputs, *nb.timing_outputs)))
    lines = [
        "# Reproduction report", "",
        *_banner(out_dir, notebooks, quick),
        "Generated by `python -m supercav reproduce`; regenerate rather than edit. Claims, the "
        "paper's figures and the errata first; every table in full is linked below, by notebook.", "",
        *_reproducibility_note(rel for nb in notebooks for rel in nb.timing_outputs),
        *(line for rel in claims for line in (f"<!-- from {rel} -->", _markdown_of(out_dir / rel, rel), "")),
        *_paper_figures(out_dir),
        *_errata(out_dir, stems),
        *_index(out_dir, notebooks, timing, set(claims), quick),
        *_environment(repo),
        *_timing(out_dir, notebooks, timing),
    ]
    return re.sub(r"\n{3,}", "\n\n", "\n".join(lines)).rstrip() + "\n"


def write_summary(out_dir: Path, notebooks: Sequence[Any], repo: Path, *, quick: bool = False) -> Path:
    """Write ``out_dir/README.md`` (:func:`render_summary`) through mkstemp and os.replace."""
    target = Path(out_dir) / SUMMARY_NAME
    write_text(target, render_summary(Path(out_dir), notebooks, Path(repo), quick=quick))
    return target
