"""Each table's columns declared once, beside its writer, and imported by the claims (issue 34, item 1).

Two checks that can fail: no claims module names a column by a string literal (an AST walk over
``supercav/studies/claims/*.py``, with an explicit allowlist of the literals that are not column names
of a written table), and every declared :class:`~supercav.report.tables.Columns` is exactly the header
of the table its writer committed (``reports/tables/NAME.csv``, ``reports/sweeps/NAME/results.csv``).
(case1_convergence, case1_p_structure, case2_convergence, ilc_method_comparison and other_plants_methods
gained ``rises_beyond_rounding`` in e0266b9: their six declarations fail against reports/ until it is
regenerated; they equal the regenerated tables.)
"""

from __future__ import annotations

import ast
import csv
import importlib
import pkgutil
from pathlib import Path

import pytest

import supercav.studies
from supercav.report.tables import Columns, column_attribute

ROOT = Path(__file__).resolve().parents[1]
CLAIMS = ROOT / "supercav" / "studies" / "claims"
REPORTS = ROOT / "reports"

#: String literals in the claims modules that look like a column access but are not a column of a
#: written table, each with its reason: (module, function, literal) -> reason.
ALLOWED = {
    ("base.py", "tables_read", ":"): "a table's name: 'sweep:NAME' has a colon",
    ("registry.py", "load_tables", "sweep_status"): "the dict of tables keyed by table name, not a column",
    ("render.py", "where_label", ": "): "a substring test on a where-text, not a column",
    ("render.py", "where_label", "premise"): "a substring test on a where-text, not a column",
    ("render.py", "where_label", "none"): "a substring test on a where-text, not a column",
    ("render.py", "write_claims", "root"): "a key of supercav.report.tables.output_dirs (a folder), not a column",
    ("render.py", "write_claims", "tables"): "a key of supercav.report.tables.output_dirs (a folder), not a column",
    ("render.py", "write_claims", "summary_sections"): "a key of supercav.report.tables.output_dirs, not a column",
    ("nonlinear.py", "_noise_floor_filtered", "true_floor_q"):
        "built in the function: the filtered runs' true_floor after merge(suffixes=('', '_q'))",
    ("space.py", "region", "true_floor_q"):
        "built in the function: the filtered runs' true_floor after merge(suffixes=('', '_q'))",
    ("space.py", "_prop1_region", "n"): "built in the function by agg(n=...): runs per (w, horizon)",
    ("space.py", "_prop1_region", "bad"): "built in the function by agg(bad=...): rising runs per (w, horizon)",
    ("other_plants.py", "_adaptive_where_classical_stalls", "adaptive POILC (P0 = 0)"):
        "a method label (data), a column of the function's own pivot_table(columns=method)",
    ("other_plants.py", "_adaptive_where_classical_stalls", "classical POILC"):
        "a method label (data), a column of the function's own pivot_table(columns=method)",
    ("space.py", "_penalty_region", "P0"): "built in the function by assign(P0=...): P_0 read off the method label",
    ("space.py", "_peers_region", "t"): "built in the function by assign(t=...): trials to 1e-3 as numbers",
}
#: A subscript or ``.get`` of the dict of loaded tables (``tables["sweep:design_map"]``) names a table.
TABLES_DICT = "tables"


def _functions(tree):
    """(function name, node) of every def, innermost name for nested ones; module level as '<module>'."""
    out = [("<module>", tree)]
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.append((node.name, node))
    return out


def _owner(tree) -> dict:
    """id(node) -> the innermost function's name that contains it."""
    owner = {}

    def visit(node, name):
        for child in ast.iter_child_nodes(node):
            inner = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else name
            owner[id(child)] = inner
            visit(child, inner)
    visit(tree, "<module>")
    return owner


def _text(node) -> str:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _is_tables_dict(node) -> bool:
    return isinstance(node, ast.Name) and node.id == TABLES_DICT


def column_literals(source: str) -> list[tuple[str, str, str, int]]:
    """Every string literal of ``source`` used as a column: (function, literal, how, line).

    Kinds: ``x["col"]`` and ``x[["a", "b"]]`` (subscript), ``x.get("col")``, ``"col" in x`` (also
    ``x.columns`` / ``x.index``), ``getattr(row, "col")``, and ``row.col`` on a row of ``itertuples()``
    (``for row in df.itertuples()`` and comprehensions), and the axes and units of
    :func:`~supercav.studies.claims.space.region_text`. A subscript or ``.get`` of the dict of tables
    (``tables["sweep:NAME"]``) is a table's name and is not reported.
    """
    tree = ast.parse(source)
    owner = _owner(tree)
    found = []

    def add(node, literal, how):
        found.append((owner.get(id(node), "<module>"), literal, how, node.lineno))

    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and not _is_tables_dict(node.value):
            items = node.slice.elts if isinstance(node.slice, (ast.List, ast.Tuple)) else [node.slice]
            for item in items:
                if _text(item) is not None:
                    add(node, _text(item), "subscript")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" \
                and node.args and _text(node.args[0]) is not None and not _is_tables_dict(node.func.value):
            add(node, _text(node.args[0]), ".get")
        elif isinstance(node, ast.Compare) and _text(node.left) is not None \
                and isinstance(node.ops[0], (ast.In, ast.NotIn)):
            add(node, _text(node.left), "in")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "getattr" \
                and len(node.args) >= 2 and _text(node.args[1]) is not None:
            add(node, _text(node.args[1]), "getattr")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "region_text":
            axes = node.args[2].elts if len(node.args) > 2 and isinstance(node.args[2], (ast.List, ast.Tuple)) else []
            units = node.args[3].keys if len(node.args) > 3 and isinstance(node.args[3], ast.Dict) else []
            for item in [*axes, *units]:
                if _text(item) is not None:
                    add(node, _text(item), "region_text axis")
        loops = []
        if isinstance(node, ast.For):
            loops = [(node.target, node.iter, node)]
        elif isinstance(node, (ast.ListComp, ast.SetComp, ast.GeneratorExp, ast.DictComp)):
            loops = [(g.target, g.iter, node) for g in node.generators]
        for target, it, scope in loops:
            if isinstance(it, ast.Call) and isinstance(it.func, ast.Attribute) and it.func.attr == "itertuples" \
                    and isinstance(target, ast.Name):
                for sub in ast.walk(scope):
                    if isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Name) \
                            and sub.value.id == target.id:
                        add(sub, sub.attr, "itertuples attribute")
    return found


def _claims_literals() -> dict:
    out = {}
    for path in sorted(CLAIMS.glob("*.py")):
        for fn, literal, how, line in column_literals(path.read_text(encoding="utf-8")):
            out.setdefault((path.name, fn, literal), []).append(f"{path.name}:{line} ({how})")
    return out


def test_the_finder_finds_each_kind_of_column_literal():
    source = '''
def f(df, tables):
    a = df["x"] + df[["y", "z"]].sum() + df.get("w", 0)
    ok = "v" in df.columns and tables["sweep:grid"] is not None and tables.get("t") is None
    b = [r.u for r in df.itertuples()] + [getattr(r, "s", 0) for r in df.to_dict("records")]
    for row in df.itertuples(index=False):
        print(row.q)
    region_text(df, ok, ["a", COLS.b], {"c": " s"})
    return df[COLS.x]
'''
    got = sorted((lit, how) for _, lit, how, _ in column_literals(source))
    assert got == [("a", "region_text axis"), ("c", "region_text axis"), ("q", "itertuples attribute"),
                   ("s", "getattr"), ("u", "itertuples attribute"), ("v", "in"), ("w", ".get"), ("x", "subscript"),
                   ("y", "subscript"), ("z", "subscript")]


def test_the_claims_name_no_column_by_a_string():
    """Columns are the writers' declarations (``CASE1_SETUP.HHt_verdict``), never a literal ``"HHt_verdict"``."""
    found = _claims_literals()
    left = {k: v for k, v in found.items() if k not in ALLOWED}
    assert not left, "string column literals in supercav/studies/claims (use the writer's Columns): " + "; ".join(
        f"{lit!r} in {fn} at {', '.join(where)}" for (_, fn, lit), where in sorted(left.items()))
    stale = sorted(k for k in ALLOWED if k not in found)
    assert not stale, f"allowlist entries that no longer occur (remove them): {stale}"


def _declared() -> dict[str, list[tuple[str, Columns]]]:
    """Every :class:`Columns` of the studies' modules, by table: [(module.NAME, columns)]."""
    out: dict[str, list] = {}
    for info in pkgutil.walk_packages(supercav.studies.__path__, "supercav.studies."):
        module = importlib.import_module(info.name)
        tree = ast.parse(Path(module.__file__).read_text(encoding="utf-8"))
        defined = {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
                   if isinstance(t, ast.Name)}  # declared here, not imported
        for name, value in vars(module).items():
            if isinstance(value, Columns) and name in defined:
                out.setdefault(value.table, []).append((f"{info.name}.{name}", value))
    return out


#: Declarations that are a part of their table, in its order (the rest of the header is the caller's).
PARTS = {"supercav.studies.experiments.CONVERGENCE": "the computed columns of a convergence_summary row; the "
                                                      "labels, peaks and e_<trial> are the caller's"}
#: Other tables written by the same writer (the same task in another sweep).
ALSO = {"supercav.studies.sweep_tasks.CASE2_DRAWS": ("sweep:case2_n2000",)}
#: How the claims name a table that a notebook writes under another name.
READ_AS = {"sweep_status": "sweeps_status"}


def _header(table: str) -> tuple[str, ...]:
    path = (REPORTS / "sweeps" / table.split(":", 1)[1] / "results.csv" if table.startswith("sweep:")
            else REPORTS / "tables" / f"{table}.csv")
    with open(path, newline="", encoding="utf-8") as f:
        return tuple(next(csv.reader(f)))


DECLARED = _declared()
CASES = [(table, where, cols) for table, entries in sorted(DECLARED.items()) for where, cols in entries]


@pytest.mark.parametrize("table, where, cols", CASES, ids=[w for _, w, _ in CASES])
def test_each_declaration_is_its_committed_tables_header(table, where, cols):
    header = _header(table)
    if where in PARTS:
        positions = [header.index(c) for c in cols if c in header]
        assert len(positions) == len(cols) and positions == sorted(positions), (
            f"{where}: {cols.names} not all in {table}'s header, in order: {header}")
        return
    for name in (table, *ALSO.get(where, ())):
        header = _header(name)
        assert header == cols.names, (f"{where} declares {cols.names}; the committed {name} has {header} (missing "
                                      f"{sorted(set(header) - set(cols))}, extra {sorted(set(cols) - set(header))})")


def test_every_table_the_claims_read_has_its_columns_declared():
    from supercav.studies.claims.registry import ROWS
    from supercav.studies.claims.space import REGION_SWEEPS, REGION_TABLES

    read = {n for r in ROWS for n in r.reads} | set(REGION_TABLES) | {f"sweep:{s}" for s in REGION_SWEEPS}
    read |= {"case2_proposition1_summary", "gi_p0_effect", "gi_exact_comparison"}  # the errata's effects (paper.py)
    missing = sorted(READ_AS.get(n, n) for n in read if READ_AS.get(n, n) not in DECLARED)
    assert not missing, f"tables the claims read without a Columns declaration beside their writer: {missing}"
    twice = {t: [w for w, _ in e] for t, e in DECLARED.items()
             if len([w for w, _ in e if w not in PARTS]) > 1}
    assert not twice, f"tables declared more than once: {twice}"


def test_columns_give_attributes_in_the_tables_order_and_refuse_clashes():
    cols = Columns(("variant", "trials_to_0.001", "H+H^T", "e_final/e_0"), table="t")
    assert (cols.variant, cols.trials_to_0_001, cols.H_H_T, cols.e_final_e_0) == tuple(cols) == cols.names
    assert [column_attribute(c) for c in cols] == ["variant", "trials_to_0_001", "H_H_T", "e_final_e_0"]
    with pytest.raises(AttributeError, match="table t has no column 'worst_ratio'"):
        cols.worst_ratio
    with pytest.raises(ValueError, match="'trials_to_0_001'"):
        Columns(("trials_to_0.001", "trials_to_0_001"), table="t")
    with pytest.raises(ValueError, match="'names'"):
        Columns(("names",), table="t")
    with pytest.raises(AttributeError, match="read-only"):
        cols.variant = "x"
    with pytest.raises(ValueError, match="expected 4 values"):
        cols.row((1, 2))
    import copy
    import pickle

    assert pickle.loads(pickle.dumps(cols)).names == copy.deepcopy(cols).names == cols.names
    with pytest.raises(ValueError, match="row 0 has the keys \\['extra'\\].*lacks \\['H\\+H\\^T'"):
        cols.frame([{"variant": "p", "trials_to_0.001": 1, "e_final/e_0": 2, "extra": 3}])
