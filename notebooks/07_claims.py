# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     notebook_metadata_filter: -jupytext.text_representation.jupytext_version
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 07 · Claims of the paper, checked against this run
#
# Each verdict is taken at the reproduction point (the scenario's choices), and each row also says
# which of the choices the paper leaves open it depends on (`choices`), the outcome that would make
# it fail (`falsifier`) and where on the committed grids of those choices it holds (`where_paper`,
# `where_consistent`: notebook 09's sweeps and the notebooks' own maps). A row that cannot fail is
# "true by construction", with the reason.
#
# Each claim is evaluated from the tables that notebooks 01–05 (and 08, 10 and 11, for the rows B1, B2, ...,
# O1, O2, ... and F1, F2, F3 that go beyond the paper) wrote into `out_dir/tables`. One registry holds every row
# (`supercav/studies/claims/registry.py`): the tables it reads, its choices, its falsifier; each row
# is evaluated once. A missing table gives "not evaluated", never a silent pass; a verdict that would rest on a NaN is "not evaluated" with the reason; a row
# whose experiment could not exercise the claim is "not testable" (reason in its evidence).
# Verdicts are given for both model variants: `paper` (eqs. (27)–(28) as printed) and
# `consistent` (Jacobian of the printed nonlinear model). Rows C3c and C8 also read the
# committed sweeps (`sweeps_dir`, never run here) and say when their inputs changed.

# %% tags=["parameters"]
sweeps_dir: str = "reports/sweeps"  # committed sweep results read by the claims C3c and C8
out_dir: str = "scratch"  # output root for tables/, figures/, data/ (relative to the repository root; reproduce sets reports)

# %%
from supercav.studies.notebook_params import validate_parameters
params = validate_parameters(globals(), "07_claims")

# %%
import pandas as pd
from supercav.studies.claims import evaluate_rows, paper_errata_table, write_claims
from supercav.report.tables import write_table
from supercav.studies.notebook import notebook_context

ctx = notebook_context(params)  # root, output folders, the sweeps' folder (no scenario: the claims read the tables)
# every row of the registry (supercav/studies/claims/registry.py), C, P, B, O and F, evaluated once: its verdict, the
# choices it depends on, how it could fail, and where on the committed grids it holds
claims = evaluate_rows(ctx.out["tables"], sweeps_dir=ctx.sweeps, root=ctx.root)
_ = write_claims(claims, ctx.out)  # tables/claims.csv and .md, summary_sections/07_claims.md
pd.set_option("display.max_colwidth", 120)
claims[["claim_id", "claim", "verdict_paper", "verdict_consistent"]]

# %%
claims[["claim_id", "evidence_paper", "evidence_consistent"]]

# %% [markdown]
# ## Errata outside the linearisation
# The model's errata (eqs. (5)–(28)) are in `linearization_errata.csv` (notebook 01). These are
# the other places where the paper's text or equations are wrong or incomplete, with their
# effect measured in this run where there is one.

# %%
errata = paper_errata_table(ctx.out["tables"])
write_table(errata, ctx.out["root"], "paper_errata", title="Errata of Sections 1, 3 and 4 (effect measured in this run)")
errata
