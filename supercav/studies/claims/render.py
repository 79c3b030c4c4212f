"""The claims table as text: ``tables/claims.csv`` and ``.md``, and the summary's section (``07_claims.md``)."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from supercav.report.tables import markdown_table
from supercav.studies.claims.base import CLAIMS_TABLE, NOT_EVALUATED, NOT_TESTABLE, headline

__all__ = ["compact_where", "where_label", "claims_markdown", "write_claims"]


def _verdict_cell(verdict: str) -> str:
    """Bold for holds / fails / partly; italic for the verdicts that are not a result."""
    return f"*{verdict}*" if verdict in (NOT_TESTABLE, NOT_EVALUATED) else f"**{verdict}**"


def compact_where(text: str) -> str:
    """A "where it holds" text without its grids' spans: ``(M = 90 points: w ... )`` becomes ``(M = 90)``.

    Examples
    --------
    >>> compact_where("holds for w <= 1e-08, fails above (M = 6 points: w 1e-09 to 1e-07, mu 0.5 to 0.9)")
    'holds for w <= 1e-08, fails above (M = 6)'
    """
    out, i = [], 0
    while (k := text.find(" (M = ", i)) >= 0:
        depth, j = 0, k + 1
        while j < len(text):
            depth += {"(": 1, ")": -1}.get(text[j], 0)
            if depth == 0:
                break
            j += 1
        m = re.match(r" \(M = (\d+)", text[k:])
        out.append(text[i:k] + f" (M = {m.group(1)})")
        i = j + 1
    text = "".join(out) + text[i:]
    return "reproduction point only" if text.startswith("at the reproduction point only") else text


def _top_level_parts(text: str) -> list[str]:
    """``text`` split at its top-level ``"; "`` (not inside brackets)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += {"(": 1, "[": 1, "{": 1, ")": -1, "]": -1, "}": -1}.get(ch, 0)
        if ch == ";" and depth == 0 and text[i + 1:i + 2] == " ":
            parts.append(text[start:i])
            start = i + 2
    return parts + [text[start:]]


#: Short names of the sub-grids a where-text may name (supercav.studies.claims.space).
_PART_NAMES = {"design map": "design", "horizon": "horizon", "monotone and near zero": "", "monotone (partly)":
               "monotone", "notebook 08's runs": "", "(plant, horizon) cases": "", "the runs": "",
               "largest ||Delta|| of the draws per horizon": "horizons",
               "32 causal shifts c S^k (|c| < 1) per (w, horizon)": "", "no conventional method first": ""}


def where_label(text: str) -> str:
    """A few words for a where-text of :func:`supercav.studies.claims.space.region_text`: where the row holds.

    Examples
    --------
    >>> where_label("holds on the whole grid (M = 180 points: w 2.5e-12 to 2.5e-05)")
    'all 180'
    >>> where_label("design map: holds for q_pitch_rate <= t, fails above, with t from 0.1 to 0.3 over the other "
    ...             "choices (tightest at dt = 0.02 s) (M = 27 points: ...); horizon: holds for horizon_s >= 1.5 s, "
    ...             "fails below (M = 7 points: ...)")
    'design: q_pitch_rate <= 0.1-0.3 (27); horizon: horizon_s >= 1.5 s (7)'
    >>> where_label("(plant, horizon) cases: holds for horizon_s <= t, fails above, with t = 0.25 s over the other "
    ...             "choices (at plant = p4); for no horizon_s at 3 of the 4 (plant) (M = 16 points: ...)")
    'horizon_s <= 0.25 s (16), never at 3 of the 4 (plant)'
    """
    labels, at = [], 0
    for part in _top_level_parts(text):
        at = text.index(part, at)
        name, _, body = part.partition(": ") if ": " in part.split(" (M = ")[0] else ("", "", part)
        if name and not body.startswith(("holds", "fails", "the premise")):
            name, body = "", part  # a colon inside the sentence, not a sub-grid's name
        if name.startswith("against the best of"):
            name = ""
        m = re.search(r"\(M = (\d+)", text[at:])  # this part's grid, or the sentence's when it continues
        n = m.group(1) if m else ""
        if body.startswith("holds on the whole grid"):
            lab = f"all {n}"
        elif body.startswith("fails on the whole grid"):
            lab = f"none of {n}"
        elif mm := re.match(r"holds for (\S+) (<=|>=) t, fails \w+, with t from (\S+) to ([^ ]+(?: s)?) over", body):
            lab = f"{mm.group(1)} {mm.group(2)} {mm.group(3)}-{mm.group(4)} ({n})"
        elif mm := re.match(r"holds for (\S+) (<=|>=) t, fails \w+, with t = ([^ ]+(?: s)?) over", body):
            lab = f"{mm.group(1)} {mm.group(2)} {mm.group(3)} ({n})"
        elif (mm := re.match(r"for (no|every) \S+ at (\d+ of the \d+ \([^)]*\))", body)) and labels:
            labels[-1] += f", {'never' if mm.group(1) == 'no' else 'always'} at {mm.group(2)}"
            continue
        elif mm := re.match(r"holds for (\S+) (<=|>=) ([^,]+), fails", body):
            lab = f"{mm.group(1)} {mm.group(2)} {mm.group(3)} ({n})"
        elif mm := re.match(r"holds for (\S+) in (\{[^}]*\}[^,]*), fails", body):
            lab = f"{mm.group(1)} in {mm.group(2)} ({n})"
        elif mm := re.match(r"holds at (\d+) of (\d+) points", body):
            lab = f"{mm.group(1)} of {mm.group(2)}"
        elif body.startswith("independent of the open choices"):
            lab = "no open choice"
        elif "premise" in body and "none" in body:
            lab = "premise absent"
        else:
            continue
        short = _PART_NAMES.get(name, re.sub(r"^\d+ ", "", name))
        if short == "monotone" and labels and labels[0].startswith("all "):
            continue  # holds everywhere, so its monotone half does too
        labels.append(f"{short}: {lab}" if short else lab)
    return "; ".join(labels)


def claims_markdown(df: pd.DataFrame, glossary: Path | None = None) -> str:
    """The claims section of ``reports/README.md``: id, claim and the two verdicts; then one
    evidence line per row (the first clause of each evidence) and the glossary
    (``data/glossary.toml``, or the file ``glossary``). The criteria, where each claim is made,
    the full evidence and the figures are in ``tables/claims.md``. Norms are written ‖x‖.
    """
    from supercav.paths import repo_root
    from supercav.report.tables import glossary_table, readable_norms

    lines = ["## Claims of the paper, checked", "",
             "`paper`: eqs. 27-28 as printed; `consistent`: the Jacobian of the printed nonlinear model; *same*: as "
             "`paper`. B, P rows: beyond the paper; O rows: beyond the vehicle, F rows: other plants judged fairly "
             "(one verdict). *not testable*: the experiment could not "
             "exercise the claim; *true by construction*: the row cannot fail (why: its evidence). Verdicts at the "
             "reproduction point; in brackets: where the row holds on the grid of the open choices (M points). "
             "Choices, falsifiers, full evidence: [tables/claims.md](tables/claims.md). Symbols: "
             "[Glossary](#glossary).", ""]
    said: dict[str, str] = {}  # a long label -> the first row that gave it

    def cell(r, v):
        label = where_label(str(r.get(f"where_{v}", ""))) if f"where_{v}" in r.index else ""
        if len(label) > 30:
            label = f"as {said[label]}" if said.setdefault(label, r[CLAIMS_TABLE.claim_id]) != r[CLAIMS_TABLE.claim_id] else label
        return _verdict_cell(str(r.get(f"verdict_{v}", ""))) + (f" ({label})" if label else "")
    def row(r):
        paper, consistent = cell(r, "paper"), cell(r, "consistent")
        claim = re.sub(r"^(Beyond the paper|Beyond the vehicle|Judged fairly): ", "", str(r[CLAIMS_TABLE.claim]))  # the group says it
        claim = claim[:1].upper() + claim[1:]
        return [r[CLAIMS_TABLE.claim_id], claim, paper, "*same*" if consistent == paper else consistent]
    rows = [row(r) for _, r in df.iterrows()]
    lines.append(markdown_table(["id", "claim", "paper", "consistent"], rows).rstrip("\n"))
    lines += ["", "**Evidence** (first clause; *both*: both variants; *as X*: as row X)", ""]
    first: dict[str, str] = {}  # headline -> the first row that gave it
    for _, r in df.iterrows():
        p, c = headline(str(r.get(CLAIMS_TABLE.evidence_paper, ""))), headline(str(r.get(CLAIMS_TABLE.evidence_consistent, "")))
        said = {h: f"*as {first[h]}*" if first.get(h, r[CLAIMS_TABLE.claim_id]) != r[CLAIMS_TABLE.claim_id] else h for h in (p, c)}
        first.update({h: first.get(h, r[CLAIMS_TABLE.claim_id]) for h in (p, c)})
        text = f"*both*: {said[p]}" if p == c else f"paper: {said[p]} · consistent: {said[c]}"
        lines.append(readable_norms(f"- **{r[CLAIMS_TABLE.claim_id]}** {text}").replace("|", "\\|"))
    glossary = repo_root() / "data" / "glossary.toml" if glossary is None else glossary
    lines += ["", "## Glossary", "", glossary_table(glossary).rstrip("\n")]
    return "\n".join(lines) + "\n"


def write_claims(df: pd.DataFrame, out: dict) -> list[Path]:
    """Write the claims: ``tables/claims.csv``, ``tables/claims.md`` (every column, figures
    linked) and the summary section ``summary_sections/07_claims.md``.

    Parameters
    ----------
    df : pandas.DataFrame
        From :func:`evaluate_claims` (and any rows appended to it).
    out : dict
        The folders of :func:`supercav.report.tables.output_dirs`.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    from supercav.report.tables import to_markdown, write_table

    written = list(write_table(df, out["root"], "claims", markdown=False))
    full = df.copy()
    full[CLAIMS_TABLE.figure] = [f"[{Path(f).name}](../{f})" for f in full[CLAIMS_TABLE.figure]]
    md = out["tables"] / "claims.md"
    md.write_text("**Claims of the paper, checked (every column)**\n\nSymbols: [Glossary](../README.md#glossary)\n\n"
                  + to_markdown(full), encoding="utf-8")
    section = out["summary_sections"] / "07_claims.md"
    section.write_text(claims_markdown(df), encoding="utf-8")
    return [*written, md, section]
