"""A Markdown table checker for the tests: every table under a folder renders with the columns
its header announces (GitHub's rules: cells split on unescaped ``|``, a delimiter row of dashes).

Test machinery, not the package's: the package writes tables (:mod:`supercav.report.tables`);
the tests check what it wrote.
"""

import re
from pathlib import Path


def split_markdown_row(line: str) -> list[str]:
    """Cells of one Markdown table row, split on unescaped ``|`` (GitHub's rule).

    Examples
    --------
    >>> split_markdown_row(r"| a \\| b | c |") == [r"a \\| b", "c"]
    True
    """
    s = line.strip()
    cells, cur, i = [], [], 0
    while i < len(s):
        if s[i] == "\\" and i + 1 < len(s):
            cur.append(s[i:i + 2])
            i += 2
            continue
        if s[i] == "|":
            cells.append("".join(cur))
            cur = []
        else:
            cur.append(s[i])
        i += 1
    cells.append("".join(cur))
    if s.startswith("|"):
        cells = cells[1:]
    if s.endswith("|") and not s.endswith("\\|"):
        cells = cells[:-1]
    return [c.strip() for c in cells]


_DELIMITER_CELL = re.compile(r"^:?-{3,}:?$")


def markdown_tables(text: str) -> list[dict]:
    """Every table in a Markdown text: its header line number, header cells and rows.

    A table is a row line followed by a delimiter row (``|---|---|``), then the row lines
    up to the first blank or non-table line. Returns dicts with ``line`` (1-based line of
    the header), ``header`` (cells) and ``rows`` (list of (line, cells)).
    """
    lines = text.splitlines()
    tables, i = [], 0
    while i < len(lines) - 1:
        head, delim = lines[i].strip(), lines[i + 1].strip()
        if head.startswith("|") and delim.startswith("|"):
            dcells = split_markdown_row(delim)
            if dcells and all(_DELIMITER_CELL.match(c) for c in dcells):
                table = {"line": i + 1, "header": split_markdown_row(head), "delimiter": dcells, "rows": []}
                j = i + 2
                while j < len(lines) and lines[j].strip().startswith("|"):
                    table["rows"].append((j + 1, split_markdown_row(lines[j])))
                    j += 1
                tables.append(table)
                i = j
                continue
        i += 1
    return tables


def markdown_table_problems(folder: str | Path) -> list[str]:
    """Rows of Markdown tables under ``folder`` whose cell count differs from their header's.

    Checks every ``*.md`` file below ``folder`` (recursively) with :func:`markdown_tables`.
    Returns one message per bad row (file relative to ``folder``, line, counts); an empty
    list means every table renders with the columns its header announces.
    """
    folder = Path(folder)
    problems = []
    for path in sorted(folder.rglob("*.md")):
        rel = path.relative_to(folder).as_posix()
        for table in markdown_tables(path.read_text(encoding="utf-8")):
            n = len(table["header"])
            if len(table["delimiter"]) != n:
                problems.append(f"{rel}:{table['line'] + 1}: delimiter row has {len(table['delimiter'])} "
                                f"cells, header {n}")
            for line, cells in table["rows"]:
                if len(cells) != n:
                    problems.append(f"{rel}:{line}: {len(cells)} cells, header (line {table['line']}) has {n}")
    return problems
