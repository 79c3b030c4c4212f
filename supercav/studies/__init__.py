"""The studies: one module per paper section or study, the functions its notebook calls.

Modules
-------
notebook           The notebooks' set-up in one call: ``ctx = notebook_context(params)`` gives
                   the root, the output folders, the scenario and its vehicle (all notebooks).
experiments        Shared experiment set-ups: adaptive POILC from the scenario, Delta draws and
                   the uncertainty cases (:func:`run_uncertainty_cases`), convergence summaries
                   (notebooks 04, 05, 08).
section3           The ILC channel's definiteness map and the GI solver of Section 3 (02, 03).
case1              Case 1 (Section 4.1): the runs, tables and figures' data of notebook 04.
case2              Case 2 (Section 4.2): the size of Delta, the exact one-trial error and the
                   corrected Proposition 1's tables (05).
baselines          Case 1 (Section 4.1): P_j structure and the non-ILC baselines (04).
uncertainty        Case 2 (Section 4.2): causal Delta families, eq. (60), Proposition 1 (05).
delta_size         What "10 % uncertainty" means for ||Delta|| (eq. (63), notebook 05).
prop1_radius       The certified radius of a corrected Proposition 1 (05, 07).
nonlinear_vehicle  The same questions on the nonlinear vehicle: noise, initial-condition error,
                   input limits (08).
claims             The claims table, one package: the registry of rows C, P, B, O and F (each with the
                   tables it reads, its choices, its falsifier), the rows, the choice space (07, 10).
other_plants       Beyond the vehicle: the methods on plants from the ILC literature, their provenance,
                   the tables of claims O1-O7 (O5, O6 per horizon) (10).
verdict_grid       Every verdict over its space (issue 30): the Case 1 facts of one point of the
                   w x mu x P_0 x horizon grid at full precision, C11's peers, C9/C9b/P1c (sweeps, 09).
penalty            The gain penalty w of eq. (43) over seven decades, and the error-scaled penalty
                   w_j = w_0 ||e_j||^2 against the constant one (04, 10).
tuning             Peers tuned by a stated rule: the P-type band rule, the methods' families (11).
speed_robustness   Trials to 1e-3 of the learnable part against the rank-one radius of I + Delta (11).
nmp_family         A family of non-minimum-phase plants, each by a formula (11).
fair_comparison    Notebook 11's tables: the learnable part, tuned peers, the front, the family (11).
notebook_params    The notebooks and their parameters, declared once as pydantic models; the runner
                   checks them before a run, the notebook's first cell validates them (all).
sweep_tasks        The task kinds of the parameter sweeps, pure ``(spec, context) -> rows``.
sweep_report       Reading the committed sweeps' tables (05, 07, 09).
benchmarks         Implementations timed side by side: ``python -m supercav bench`` and the
                   scaling studies (06).

Imports: a study may import :mod:`supercav.vehicle`, :mod:`supercav.ilc`,
:mod:`supercav.report`, :mod:`supercav.validation` and other studies; never
:mod:`supercav.runner`. This ``__init__`` imports no study.
"""
