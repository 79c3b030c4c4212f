"""Every number in the notebooks' prose is either mathematics, an input, or a checked result (issue 34).

The notebooks' markdown quotes results ("reaches 10⁻³ ||e_0|| at trial 94", "16 of 16 cases"). Each
such sentence is rebuilt here from the committed table it comes from (``RESULTS``: one function per
notebook that reads the tables and formats the phrases as the prose does) and must appear in the
notebook's markdown: changing a result without changing the text fails. Every other number in the
markdown must be declared as what it is: a reference (equation, section, figure, notebook, claim
id; matched by :data:`REFERENCE`), mathematics (0, 1, 2 in formulas), or a paper constant or an input
of the run (``INPUTS``, phrases quoted from the markdown). A number that is none of these fails
:func:`test_every_number_in_the_prose_is_classified`, so new prose cannot quote an unchecked result.

``python tests/test_prose_numbers.py`` prints the counts per notebook.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
TABLES = ROOT / "reports" / "tables"
NOTEBOOKS = ("01", "02", "03", "04", "05", "06", "07", "08", "09", "10", "11", "README")

#: A number as the prose writes it: 94, 0.658, 2.5e−7, 10⁻³, 4.4e−14, 1,218.
NUMBER = re.compile(r"(?<![\w.^_])[-−]?\d+(?:[.,]\d+)*(?:\s?(?:[eE]|×\s?10\^?)[-−⁻]?[\d⁰¹²³⁴⁵⁶⁷⁸⁹]+)?"
                    r"(?:⁻?[⁰¹²³⁴⁵⁶⁷⁸⁹]+)?(?![\w])")
#: References, not results: equation, section, figure and notebook numbers, citations, claim ids.
REFERENCE = re.compile(
    r"(?:eqs?\.\s*|[Ee]quations?\s+|bound\s+|identity\s+|§|\b(?:Sections?|Figures?|Fig\.|Tables?|notebooks?|Notebook|"
    r"issues?|Proposition|Case)\s*)\(?\d+(?:\.\d+)?[a-z]?\)?(?:\s*(?:[–-]|to|and|,|or)\s*\(?\d+(?:\.\d+)?\)?)*"
    r"|\(\d{2}\)(?:–\(\d{2}\))?"                                   # (27)–(28): the paper's equation numbers
    r"|\b[A-Z][a-z]+(?: & [A-Z][a-z]+| et al\.)? \(?\d{4}\)?"      # Owens & Chu (2010)
    r"|\b[CPBOE]\d+[a-z]?\b"                                       # claim and erratum ids
    r"|^\s*# \d\d ·|\s\d\. (?=\*)")                                # a notebook's title, a numbered item
#: Mathematics, not results: 0, 1 and 2 as they appear in formulas (e_{j+1}, 1 − 2x, P_0 = 0, trial 1).
MATHEMATICS = re.compile(r"^[-−]?[012]$")


def markdown(nb: str) -> str:
    """The markdown cells of notebook ``nb`` (its py:percent source), whitespace collapsed; for
    ``nb = "README"`` the README's findings (the section ``## What we found``)."""
    if nb == "README":
        readme = (ROOT / "README.md").read_text(encoding="utf-8")
        return re.sub(r"\s+", " ", readme.split("## What we found")[1].split("\n## ")[0])
    path = next((ROOT / "notebooks").glob(f"{nb}_*.py"))
    cells, cur = [], None
    for line in path.read_text(encoding="utf-8").split("\n"):
        if line.startswith("# %%"):
            if cur is not None:
                cells.append(" ".join(cur))
            cur = [] if "[markdown]" in line else None
        elif cur is not None:
            cur.append(line[2:] if line.startswith("# ") else line.lstrip("#"))
    if cur is not None:
        cells.append(" ".join(cur))
    return re.sub(r"\s+", " ", " ".join(cells))


@lru_cache(maxsize=None)
def table(name: str) -> pd.DataFrame:
    """A committed table of ``reports/tables``."""
    return pd.read_csv(TABLES / f"{name}.csv")


def sig(x: float, digits: int = 3) -> str:
    """``x`` to ``digits`` significant digits, as the prose writes it (0.658, 4.69e−3: a minus sign)."""
    return f"{x:.{digits}g}".replace("e-0", "e−").replace("e-", "e−")


def ceil_to(x: float, digits: int = 1) -> str:
    """The smallest number of ``digits`` significant digits above ``x`` ("below 0.007")."""
    p = 10 ** (math.floor(math.log10(abs(x))) - digits + 1)
    return sig(math.ceil(x / p) * p, digits)


def sci(x: float, digits: int = 2) -> str:
    """``x`` in the prose's e-notation: 5.6e−3, 1e−6 (``digits`` significant digits)."""
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}".replace("-", "−")


SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def times10(x: float, digits: int = 2) -> str:
    """``x`` as the README writes it: 4.9 × 10⁻⁵, 9 × 10⁻⁴."""
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa} × 10{str(int(exponent)).translate(SUPERSCRIPT)}"


def one(frame: pd.DataFrame, **where) -> pd.Series:
    """The single row of ``frame`` with the given column values."""
    sel = frame
    for k, v in where.items():
        sel = sel[sel[k] == v]
    assert len(sel) == 1, (where, len(sel))
    return sel.iloc[0]


# ======================================================================================
# the results each notebook quotes, rebuilt from its tables
# ======================================================================================
A0, AI, CL = "adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)", "classical POILC"


def results_04() -> list[str]:
    from supercav.studies.experiments import DATA_DIGITS

    w = table("w_sensitivity")
    w_default = float(w[w["default_w"]]["w"].iloc[0])
    at = lambda v, m, x: w[(w.variant == v) & (w.method == m) & ((w.w - x).abs() < 1e-3 * x)].iloc[0]  # noqa: E731
    trials = lambda v, x: int(at(v, A0, x)["trials_to_1e-3"])  # noqa: E731
    small = w[(w.method == A0) & (w.w <= w_default / 100 * 1.001)]
    earliest = small.groupby("variant")["trials_to_1e-3"].min()
    never = w[(w.method == A0) & w["trials_to_1e-3"].isna()]["w"].min()
    assert w[(w.method == A0) & (w.w >= never)]["trials_to_1e-3"].isna().all()
    es = table("penalty_error_scaled")
    es_a0 = es[(es.method == A0) & (es.penalty == "error_scaled")]
    es_trials = {v: set(es_a0[es_a0.variant == v]["trials_to_1e-3"].astype(int)) for v in ("paper", "consistent")}
    assert es_a0["final_ratio"].isna().all() and (es_a0["final_ratio_below"] <= 1e-12).all()  # "ends at rounding level"
    cl_cons = w[(w.variant == "consistent") & (w.method == CL)]
    cl_default = int(at("consistent", CL, w_default)["trials_to_1e-3"])
    cl_12 = cl_cons[cl_cons["trials_to_1e-3"] == cl_default]["w"].max()
    assert (cl_cons[cl_cons.w <= cl_12]["trials_to_1e-3"] == cl_default).all()
    stuck = {(v, m): w[(w.variant == v) & (w.method == m)] for v, m in (("paper", CL), ("paper", AI), ("consistent", AI))}
    finals = {k: set(sig(x) for x in f["final_ratio"]) for k, f in stuck.items()}
    assert all(len(s) == 1 for s in finals.values()), finals  # "at every w"
    assert all((f["final_rho"] > 0.9999).all() for f in stuck.values())  # "with ρ = 1"
    (p_cl,), (p_ai,), (c_ai,) = finals.values()
    from supercav.report.tables import CSV_DIGITS
    from supercav.studies.uncertainty import RISE_RTOL

    conv = table("case1_convergence")
    assert conv["rises_beyond_rounding"].dtype.kind == "i"  # the count the prose describes is in the table
    return [f"(each array to {DATA_DIGITS} significant digits of its largest entry",
            f"as the table writes it ({CSV_DIGITS} digits)", f"by more than {RISE_RTOL:.0e}".replace("-", "−"),
            f"(a rise the {CSV_DIGITS} digits would hide still counts)",
f"at trial {trials('paper', w_default)} (paper) and {trials('consistent', w_default)} (consistent) with the "
            f"scenario's w, at trial {trials('paper', w_default / 100)} and {trials('consistent', w_default / 100)} "
            "with w / 100",
            f"no earlier for any smaller w of the grid (down to {sig(w.w.min(), 2)})"
            if (earliest == [trials(v, w_default / 100) for v in earliest.index]).all() else "no earlier: FALSE",
            f"from w = {sig(never, 2)} on it does not get there in {int(w['trials_run'].max())} trials",
            f"Its last ρ is below {ceil_to(w[(w.method == A0)]['final_rho'].max())} at every w",
            f"it reaches 10⁻³ at trial {'/'.join(map(str, es_trials['paper']))} and "
            f"{'/'.join(map(str, es_trials['consistent']))} for every w_0 tried",
            f"reaches 10⁻³ at trial {int(at('consistent', CL, w_default)['trials_to_1e-3'])} for every w up to {sig(cl_12, 2)}",
            f"it stops at {p_cl} ||e_0|| and adaptive POILC from P_0 = I at {p_ai} and {c_ai} at every w, with ρ = 1",
            f"The scenario picks w = {sig(w_default, 2)}".replace("The s", "the s"),
            f"(15 values of w, three methods per variant)"
            if w.groupby(["variant", "method"]).size().eq(15).all() else "15 values: FALSE",
            f"**What the full run shows** ({int(w['trials_run'].max())} trials"]


def results_05() -> list[str]:
    summary = table("prop1_radius_summary").set_index("variant")
    mu_fraction = 0.9  # the scenario's mu = 0.9 / sigma_max^2 (an input, declared below)
    x_min = mu_fraction * summary["r_cert_min"] ** 2  # r_cert(1) = sigma_min / sigma_max, so x_min = mu sigma_min^2
    assert (summary["r_cert_min_trial"] == 1).all()
    x_max = mu_fraction
    F = lambda t, x: 1 - (1 - 2 * x) ** t  # noqa: E731
    k1, k2 = 0.99 / 0.5, F(2, 0.5) / F(2, 0.99)
    search = table("prop1_counterexamples")
    swept = search[(search.family != "parameter") & (search.delta_norm < 1)]
    sizes = sorted(set(search["params"].str.extract(r"N=(\d+)")[0].astype(int)))
    shifts = int(search["params"].str.extract(r"; k=(\d+)")[0].dropna().astype(int).max())
    draws = search[search.family == "parameter"]
    draws_n300 = draws[draws["params"].str.contains("sweep=case2_n300")].groupby("variant").size()
    assert (draws_n300 == draws_n300.iloc[0]).all()
    return [f"(x_min ≤ {ceil_to(x_min.max(), 2)} ≤ {sig(2 * x_max * (1 - x_max), 2)})",
            f"2 x_max = {sig(2 * x_max, 2)}",
            f"κ_1 = {sig(k1, 3)}, κ_2 = {k2:.0f}",
            f"It gains less than 1e−{-math.ceil(math.log10(summary['r_cert_rho_gain_max_if_monotone'].max()))} "
            "relative here",
            f"‖Δ‖ from {sig(swept.delta_norm.min(), 2)} to {sig(swept.delta_norm.max(), 2)}, shifts up to {shifts} samples, "
            f"N = {sizes[0]} and {sizes[1]}, {int(draws_n300.iloc[0])} parameter draws per variant"]


def order(x: float) -> str:
    """The power of ten nearest ``x``, as the prose writes it ("~1e−12")."""
    return f"1e−{-round(math.log10(x))}"


def results_01() -> list[str]:
    pz = table("model_poles_zeros")
    poles = [complex(x.replace("j", "j")) for x in one(pz, variant="paper", channel="fin")["poles"].split()]
    unstable = [p.real for p in poles if p.real > 0 and p.imag == 0]
    return [f"a real pole near +{max(unstable):.1f} 1/s"]


def results_02() -> list[str]:
    dfn = table("ilc_definiteness")
    default = one(dfn, variant="paper", q_pitch_rate=0.01)
    hz = table("ilc_definiteness_horizon")
    hp = hz[hz.variant == "paper"]
    last_definite = hp[hp.n_positive == 0]["horizon_s"].max()
    first_indefinite = hp[hp.n_positive > 0]["horizon_s"].min()
    assert (hp[hp.horizon_s >= first_indefinite]["n_positive"] > 0).all()
    npos = lambda h: int(one(hp, horizon_s=h)["n_positive"])  # noqa: E731
    assert all(npos(h) == 1 for h in hp.horizon_s if first_indefinite <= h <= 3.0)
    mp = table("ilc_definiteness_map")
    pm, cm = mp[mp.variant == "paper"], mp[mp.variant == "consistent"]
    all_indef = sorted(q for q, g in pm.groupby("q_pitch_rate") if (g.n_positive > 0).all())
    part = [(q, sorted(g[g.n_positive > 0]["dt_s"])) for q, g in pm.groupby("q_pitch_rate")
            if (g.n_positive > 0).any() and not (g.n_positive > 0).all()]
    assert len(part) == 1
    design = table("design_sensitivity")
    dp = design[(design.variant == "paper") & (design.n_positive > 0) & ~design.stalls]
    free = {(float(r.q_pitch_rate), float(r.dt)) for r in dp.itertuples()}
    said = {(0.03, 0.02)} | {(q, dt) for q, dt in zip(pm.q_pitch_rate, pm.dt_s) if q in (0.1, 0.3)
                             and one(pm, q_pitch_rate=q, dt_s=dt)["n_positive"] > 0}
    assert free == said and not design[(design.n_positive == 0) & design.stalls].any().any()
    stall = one(design, variant="paper", q_pitch_rate=0.01, dt=0.01)
    mc = table("ilc_method_comparison")
    m = lambda v, name: one(mc, variant=v, method=name)  # noqa: E731
    ptype = m("paper", "Arimoto P-type (0.5/h_l)")
    assert ptype["e_10"] > ptype["e_0"] and 15 <= ptype["trials_to_0.001"] <= 20
    return [f"(≈ +{sig(default['eig_max'], 2)} against a most negative ≈ −{abs(round(default['eig_min'], -1)):.0f}, "
            f"N = {int(default['N'])})",
            f"every weight up to {max(all_indef):g} is indefinite at all three sample times and {part[0][0]:g} is "
            f"indefinite at dt ≤ {max(part[0][1]):g} s",
            f"negative definite for horizons up to about {(last_definite + first_indefinite) / 2:g} s and indefinite "
            f"from {first_indefinite:g} s on (one positive eigenvalue up to 3 s, {NUMBER_WORDS[npos(4.0)]} at 4 s, "
            f"{NUMBER_WORDS[npos(6.0)]} at 6 s)",
            f"(largest eigenvalue ≤ {ceil_to(cm['eig_max'].max(), 2).replace('-', '−')} over the grid)",
            "(q weight 0.1 and 0.3, and 0.03 at dt = 0.02 s in the full run)",
            f"a fixed point from trial {int(stall['stall_trial'])} at about {100 * stall['classical_final_ratio']:.0f} %",
            f"(≈ 1e−15 by trial 200)" if abs(m("paper", CL)["final_sym_rayleigh"]) < 5e-13 else "rayleigh: FALSE",
            f"keeps converging (≈ {sci(m('paper', 'adaptive POILC')['final_ratio'], 1)} of ||e_0|| after 200 trials)",
            f"classical POILC converges (≈ {sci(m('consistent', CL)['final_ratio'], 1)} of ||e_0||)",
            f"slow (≈ {sig(m('paper', 'gradient (1/||H||^2)')['final_ratio'], 2)} of ||e_0|| after 200 trials",
            f"ratio ≈ {sig(ptype['worst_ratio'])}, ||e_10|| > ||e_0||) before it collapses around trial 15–20",
            f"(≈ {sci(m('consistent', 'adaptive POILC')['final_ratio'], 1)} against ≈ "
            f"{sci(m('consistent', CL)['final_ratio'], 1)} of ||e_0|| after 200 trials)"]


def results_03() -> list[str]:
    mu = table("gi_mu_sweep")
    fast = mu[mu.mu_fraction == 0.9]["iterations"]
    assert mu[mu.converged]["residual_monotone"].all() and set(mu[~mu.converged]["mu_fraction"]) == {1.05, 1.5}
    assert mu[mu.converged]["mu_fraction"].max() < 1
    twice = (mu[mu.mu_fraction == 0.99]["iterations"].to_numpy() / fast.to_numpy())
    assert ((1.8 < twice) & (twice < 2.3)).all()
    ex = table("gi_exact_comparison")
    chk = lambda case, check: one(ex, case=case, check=check)  # noqa: E731
    veh, rnd = "vehicle H (paper)", "random H, random Qd < 0 (N = 10)"
    p0 = table("gi_p0_effect").set_index("P0")
    return [f"(≈ {round(fast.mean(), -1):.0f} iterations to 1e−8 on either H)" if (fast.round(-1) == round(fast.mean(), -1)).all()
            else "380: FALSE",
            f"to rounding (below {sci(chk(veh, 'relative residual of P_exact = 0.5 H^-1 Qd')['value_below'], 1)}".replace(".0e", "e"),
            f"they agree to ~{order(chk(veh, '||P_gi - P_exact||_F / ||P_exact||_F')['value'])}",
            f"minimum-norm solution to ~{order(chk(rnd, '||P_gi - P_min||_F / ||P_min||_F')['value'])}",
            f"spectral norm ≈ {sig(p0.loc['identity', '||P_1 - P_0||_2'], 2)}",
            f"is about {sig(p0.loc['identity', 'cos(u_1, classical u_1)'], 2).replace('-', '−')}",
            f"(≈ {p0.loc['identity', 'e_final/e_0']:.2f} of ||e_0|| after {int(p0.loc['identity', 'trials'])} trials against "
            f"≈ {sci(p0.loc['zero', 'e_final/e_0'], 1)} from P_0 = 0)"]


FR1 = "freeman2005_nmp_facility_s1"
DM, FR, RJ, DN, TU = ("double_mass (reference, minimum phase)", "freeman2005_nmp_facility", "longman2000_robot_joint",
                      "owens_chu2010_discrete_nmp", "moore2006_tutorial")
NUMBER_WORDS = {2: "two", 3: "three", 4: "four", 5: "five"}


def results_10() -> list[str]:
    plants = table("other_plants").set_index("plant")
    hz = table("other_plants_horizons")
    hz_nmp = hz[hz["zeros_outside_unit_circle"] > 0]
    dn_h = hz[hz.plant == DN].set_index("horizon_s")
    dn_inv = dn_h[dn_h["model_inverse_applicable"].astype(bool)]
    nmp = plants[plants["zeros_outside_unit_circle"] > 0]
    methods = table("other_plants_methods")
    final = methods.pivot_table(index="plant", columns="method", values="final_ratio", aggfunc="first")
    below = methods.pivot_table(index="plant", columns="method", values="final_ratio_below", aggfunc="first")
    trials3 = methods.pivot_table(index="plant", columns="method", values="trials_to_0.001", aggfunc="first")
    stalls = table("other_plants_stalls")
    ind, dfn = stalls[stalls["H+H^T"] == "indefinite"], stalls[stalls["H+H^T"] == "definite"]
    assert ind["stalls"].all() and not dfn["stalls"].any()
    st = lambda p, h: one(stalls, plant=p, horizon_s=h)  # noqa: E731
    dm_trials = ind[ind.plant == DM]["stall_trial"]
    zero = lambda p: float(plants.loc[p, "discrete_zeros"].split(",")[0])  # noqa: E731
    converging = [m for m in final.columns if m.startswith(("adaptive", "gradient", "norm-optimal"))]
    fr = final.loc[FR, converging]
    grad1 = final.loc[FR1, [m for m in final.columns if m.startswith("gradient")]]
    plateau = {sci(final.loc[DN, m], 3) for m in converging if m != AI}
    norm_opt = "norm-optimal (r = 0.01 ||H||^2)"
    no, a0 = final[norm_opt], final[A0]
    lower = [p for p in final.index if (no[p] < a0[p] and sci(no[p], 4) != sci(a0[p], 4))
             or (pd.isna(no[p]) and below.loc[p, norm_opt] < a0[p])]
    reach = trials3[A0].dropna()
    ident = final[AI]
    higher, lower_i = int((ident > a0).sum()), final.index[ident < a0]
    pen = table("other_plants_penalty")
    pa = lambda p, pe: pen[(pen.plant == p) & (pen.method == A0) & (pen.penalty == pe)]  # noqa: E731
    pen_ai = lambda p: pen[(pen.plant == p) & (pen.method == AI) & (pen.penalty == "error_scaled")]  # noqa: E731
    dm_es = pa(DM, "error_scaled")
    dn_all = pen[(pen.plant == DN) & (pen.method == A0)]
    assert set(sci(x, 3) for x in dn_all["final_ratio"]) == {sci(a0[DN], 3)}
    rj = pen[(pen.plant == RJ) & pen.method.str.startswith("adaptive")]
    rj_const, rj_es = rj[rj.penalty == "constant"], rj[rj.penalty == "error_scaled"]
    assert all(set(rj_es[rj_es.method == m]["trials_to_1e-3"]) == set(rj_const[rj_const.method == m]["trials_to_1e-3"])
               and (rj_es[rj_es.method == m]["final_ratio"] <= 0.5 * float(rj_const[rj_const.method == m]["final_ratio"].iloc[0])).all()
               for m in (A0, AI))  # "stay" and "halve or better"
    tu = pen[(pen.plant == TU) & pen.method.str.contains("POILC")]
    assert tu[tu.penalty == "error_scaled"]["final_ratio"].isna().all()  # rounding level
    assert (pen[pen.plant == FR]["final_rho"] > 0.999).all()  # rho = 1 (nothing to remove)
    floor = stalls.assign(at_floor=stalls["floor_ratio"].isna())
    dn_floor = floor[floor.plant == DN]
    true = plants["r_cert_trial1_true"]
    return [f"(written as ≤ {sci(float(nmp['r_cert_trial1_below'].max()))}, N·eps) on the {NUMBER_WORDS[len(nmp)]} "
            "non-minimum-phase plants",
            f"is {sci(true[FR])} on the Freeman facility ({sci(true[FR1])} in the s = 1 reading), {sci(true[RJ])} on the "
            f"robot joint and {sci(true[DN])} on the discrete plant",
            f"on the discrete plant at {dn_h.index.min():g} s r_cert(1) = {sci(dn_h['r_cert_trial1'].iloc[0])} (cond(H) = "
            f"{dn_h['cond_H_true'].iloc[0]:.0f}), so O5 holds there, the one of its {len(hz_nmp)} (plant, horizon) cases"
            if int(hz_nmp["certifies_0.001"].astype(bool).sum()) == 1 else "O5 per horizon: FALSE",
            f"its model inverse runs at {', '.join(f'{h:g}' for h in dn_inv.index[:-1])} and {dn_inv.index[-1]:g} s "
            f"(cond(H) = {dn_inv['cond_H_true'].iloc[0]:.0f}, "
            f"{', '.join(sci(c) for c in dn_inv['cond_H_true'].iloc[1:])}), "
            f"where O6 fails (it holds at {int((~hz_nmp['model_inverse_applicable'].astype(bool)).sum())} of "
            f"{len(hz_nmp)})",
            f"({abs(zero(FR)):.1f}^{int(plants.loc[FR, 'N'])} for the sampling zero of the Freeman facility, "
            f"{zero(DN):g}^{int(plants.loc[DN, 'N'])} for the discrete plant)",
            f"all end at {plateau.pop()} ||e_0||" if len(plateau) == 1 else "plateau: FALSE",
            f"between {sig(fr.min(), 2)} and {sig(fr.max(), 2)} ||e_0||",
            f"in its s = 1 reading the plateau is lower (adaptive POILC {sci(final.loc[FR1, A0])}, norm-optimal "
            f"{sci(final.loc[FR1, norm_opt])}, gradient {sig(grad1.min(), 2)} to {sig(grad1.max(), 2)})",
            f"{int(ind['stalls'].sum())} of {len(ind)} cases",
            f"fixed points at {sci(st(RJ, 2.0)['classical_final_ratio'])}, {sci(st(RJ, 4.0)['classical_final_ratio'])} "
            f"and {sci(st(DN, 4.0)['classical_final_ratio'])} of ||e_0|| (from trials {int(st(RJ, 2.0)['stall_trial'])}, "
            f"{int(st(RJ, 4.0)['stall_trial'])} and {int(st(DN, 4.0)['stall_trial'])})",
            f"(trials {int(dm_trials.min())} to {int(dm_trials.max())} of `stall_trials`)",
            f"after about {round(dm_trials.min(), -2):.0f}-{math.ceil(dm_trials.max() / 50) * 50} trials",
            f"(O2 holds, M = {len(dfn)}, one plant)" if dfn.plant.nunique() == 1 else "O2: FALSE",
            f"ends at {sig(a0[FR])} against {sig(final.loc[FR, CL])} on the Freeman facility ({sci(a0[FR1])} against "
            f"{sig(final.loc[FR1, CL], 2)} in its s = 1 reading), {sci(a0[RJ])} against "
            f"{sci(final.loc[RJ, CL])} on the robot joint and {sci(a0[DN])} against {sci(final.loc[DN, CL])} on the "
            f"discrete plant", f"{sci(a0[DM])} against {sig(final.loc[DM, CL])})",
            f"reaches 1e−3 ||e_0|| in 200 trials only on the robot joint ({int(reach[RJ])} trials), the tutorial example "
            f"and the Freeman facility's s = 1 reading ({int(reach[FR1])} trials)"
            if sorted(reach.index) == sorted([FR1, RJ, TU]) else "reach: FALSE",
            f"ends lower on {NUMBER_WORDS[len(lower)]} plants ({sci(no[DM])} on the double mass, {sci(no[RJ])} on the "
            f"robot joint), equal on the discrete plant and higher on the Freeman facility "
            f"({100 * (no[FR] / a0[FR] - 1):.0f} % at s = 4, {sig(no[FR1] / a0[FR1], 2)} times at s = 1)"
            if sci(no[DN], 4) == sci(a0[DN], 4) else "equal: FALSE",
            f"P_0 = I ends higher than P_0 = 0 on {NUMBER_WORDS[higher]} plants and lower on both readings of the Freeman "
            f"facility ({100 * float((a0 - ident)[FR] / a0[FR]):.2f} % at s = 4, "
            f"{100 * float((a0 - ident)[FR1] / a0[FR1]):.2f} % at s = 1)" if sorted(lower_i) == sorted([FR, FR1])
            else "P0 = I lower: FALSE",
            f"ends at {sci(float(pa(DM, 'constant')['final_ratio'].iloc[0]))} ||e_0||, its last ρ at "
            f"{sig(float(pa(DM, 'constant')['final_rho'].iloc[0]), 1)}",
            f"it reaches 10⁻³ at trial {int(one(dm_es, w0_factor=1.0)['trials_to_1e-3'])} (f = 1) or "
            f"{'/'.join(map(str, sorted(set(dm_es[dm_es.w0_factor <= 0.01]['trials_to_1e-3'].astype(int)))))} (f ≤ 10⁻²) "
            f"and ends at {sci(dm_es['final_ratio'].min())} to {sci(dm_es['final_ratio'].max())}",
            f"the trials to 10⁻³ stay ({int(one(rj_const, method=A0)['trials_to_1e-3'])} and "
            f"{int(one(rj_const, method=AI)['trials_to_1e-3'])})",
            f"instead of about {sci(tu[tu.penalty == 'constant']['final_ratio'].median(), 1).replace('1.e', '1e')}"
            .replace(".e", "e"),
            f"(nothing to remove: {sig(a0[FR], 2)} ||e_0|| is the plant's plateau; in the s = 1 reading the constant w "
            f"leaves ρ = {sig(float(pa(FR1, 'constant')['final_rho'].iloc[0]), 2)} at trial 200 and the error-scaled "
            f"penalty reaches 10⁻³ at trial {int(pa(FR1, 'error_scaled')['trials_to_1e-3'].max())} (all f; "
            f"{int(pen_ai(FR1)['trials_to_1e-3'].max())} from P_0 = I) instead of "
            f"{int(pa(FR1, 'constant')['trials_to_1e-3'].iloc[0])})"
            if pa(FR1, 'error_scaled')['trials_to_1e-3'].nunique() == 1 == pen_ai(FR1)['trials_to_1e-3'].nunique()
            else "FR1 error-scaled: FALSE",
            f"adaptive POILC ends at {sci(a0[DN], 3)} with every penalty",
            "its last ρ at {0} each time (||H P e||² / ||e||² ≈ {0} w_0)".format(set(sig(x, 1) for x in dn_all['final_rho']).pop())
            if len(set(sig(x, 1) for x in dn_all["final_rho"])) == 1 else "rho: FALSE",
            f"the discrete plant from {dn_floor[~dn_floor.at_floor]['horizon_s'].min():g} s"]


def results_readme() -> list[str]:
    """The README's findings beyond what ``tests/test_readme_findings.py`` checks."""
    summary = table("prop1_radius_summary").set_index("variant")
    assert (summary["sweep_counterexample"] == summary["sweep_counterexample"].min()).all()
    tv = table("prop1_trial_varying")
    up = tv[tv.gain_step > 0].set_index(["variant", "switch_trial"])["ratio_at_switch"]
    design = table("design_sensitivity")
    dp = design[design.variant == "paper"]
    stall = one(design, variant="paper", q_pitch_rate=0.01, dt=0.01)
    mc = table("ilc_method_comparison")
    t3 = lambda name: int(one(mc, variant="paper", method=name)["trials_to_0.001"])  # noqa: E731
    ps = table("case1_p_structure")
    lyap = lambda v, t: float(one(ps, variant=v, p0="zero", trial=t)["lyapunov_residual"]  # noqa: E731
                              / one(ps, variant=v, p0="zero", trial=t)["qd_norm"])
    w = table("w_sensitivity")
    ident = w[(w.method == AI) & w["default_w"]].set_index("variant")["final_ratio"]
    corner = table("case2_delta_worst_corner")
    op = table("other_plants_methods")
    reach = op[op.method == A0]
    nl = table("nonlinear_fin_lqr").set_index("variant")
    return [f"the smallest of the search families at ‖Δ‖ = {sig(summary['sweep_counterexample'].min(), 2)}",
            f"{sig(summary.loc['paper', 'r_cert_min'], 2)} at trial 1 (proved to be its minimum) to "
            f"{sig(summary.loc['paper', 'r_cert_last'], 2)} at trial {int(summary.loc['paper', 'n_trials'])}",
            f"{sig(up[('paper', 10)], 4)}× at trial 10 and {up[('paper', 60)]:.0f}× at trial 60; consistent model: "
            f"{up[('consistent', 10)]:.0f}× and {up[('consistent', 60)]:.0f}×",
            f"at {int((dp.n_positive > 0).sum())} of the {len(dp)} designs",
            f"stalls at {sig(stall['classical_final_ratio'], 2)} of the initial error: a fixed point from trial "
            f"{int(stall['stall_trial'])}",
            f"The model inverse reaches 10⁻³ of the initial error in {t3('model inverse')} trial, norm-optimal ILC in "
            f"{t3('norm-optimal (r=1)')} and Arimoto P-type ILC in {t3('Arimoto P-type (0.5/h_l)')}",
            f"({sig(one(mc, variant='paper', method='gradient (1.9/||H||^2)')['final_ratio'], 2)} of the initial error at "
            "the step 1.9/‖H‖²)",
            f"is {lyap('paper', 1):.2f} (printed model) and {lyap('consistent', 1):.2f} (consistent) at trial 1, and "
            f"{100 * lyap('paper', 200):.1f} % and {times10(lyap('consistent', 200))} at trial 200",
            f"the error is still {ident['paper']:.2f} (printed) and {ident['consistent']:.2f} (consistent)",
            f"(worst corner {sig(one(corner, variant='paper', reading='worst corner (matrix)')['delta_max'])})",
            f"on only {int(reach['trials_to_0.001'].notna().sum())} of the {reach.plant.nunique()} plants",
            f"modulus {sig(nl.loc['paper', 'closed_loop_max_modulus'], 4)} on the true Jacobian"]


RESULTS = {"README": results_readme, "01": results_01, "02": results_02, "03": results_03, "04": results_04, "05": results_05, "10": results_10}

# ======================================================================================
# what is not a result: paper constants, inputs of the run, formulas (quoted phrases)
# ======================================================================================
INPUTS = {
    "04": ["trials without a decrease", "the tables' 12 digits", "trials to 10⁻³ ||e_0||", "(f = 1: the same penalty",
           "its last ρ < 0.5", "(last ρ ≥ 0.5 or rounding level reached, 10⁻³ no later", "Adaptive POILC from P_0 = 0 reaches 10⁻³",
           "(two points per decade", "over seven decades", "rounding level, so"],
    "02": ["(≤ 10⁻⁸)", "(to 10⁻¹⁰ relative)", "(q weight 0.01, dt = 0.01 s)", "the default 3 s horizon",
           "γ = 0.5 / h_l", "all eigenvalues 0.5", "β = 1/||H||², 1.9/||H||²", "the 97 % of the notes'",
           "||e_j|| < 1e−10 ||e_0||", "(1.9/||H||²)"],
    "03": ["≤ 1e−8 or when the residual exceeds 1e12 ×", "(to 1e−12)", "at N = 100, where the Kronecker form with N² = 10⁴",
           "(N = 10, dense H", "N = 100 for GI and N = 300 for the ILC runs", "for μ = 1.05 and 1.5 × bound",
           "is 0.9 × bound", "0.99 × bound needs"],
    # the notebook's parameters (sizes, dt_horizon) and the bench's options; 1e-2 is the table's threshold
    "06": ["N up to 800 by default", "`-y 'sizes: [200, 400, 800, 1600]'`", "the full benchmark, N up to 4000",
           "the same 3 s manoeuvre", "covers N up to 4000 (10⁴ and 2000 trials at N = 4000 with `--large`)",
           "trials to reach 1e-2", "\"Trials to 1e-2\""],
    "07": ["(and 08, 10 and 11,"],
    # the integrator's tolerance, the cavitator slope's formula (scenario file), the floor's window, a roll angle
    "08": ["rtol 1e-10", "3 k₂ α_c²", "over the last 10 trials", "each of the last 10 trials'", "a roll of 90°"],
    # the sweeps' grids (data/sweeps/*.toml) and the verdict thresholds (supercav/studies/verdict_grid.py)
    "09": ["with 10 % perturbation", "(perfect model, 200 trials)", "(2.5e-12 to 2.5e-5, two", "reaches 1e-3 of ‖e_0‖",
           "ends below 1e-2"],
    # the stated tolerance and target, the tuning rules (supercav/studies/tuning.py), the family's formulas
    "11": ["and at 1e−3.", "trials to 1e−3 of the learnable", "≤ 0.98 (and", "norm-optimal r = 0.01 ||H||², POILC w = 1e−6",
           "n = 1 and 3, z/ω_b from 0.1 to 10, ZOH at 0.01 s; discrete (z − ρ)/(z − 0.8)² with ρ from 1.01 to 4; "
           "N = 40, 80, 160"],
    # the paper's 10 % and 0.2, the stall test's threshold, notebook 10's w, the targets 10⁻³ and 10⁻²
    "README": ["10 % parameter uncertainty", "below 0.2 (worst", "is below 10⁻⁸", "fixed w = 10⁻⁸ adaptive POILC reaches 10⁻³",
               "reaches 10⁻³ wherever", "both readings of its zero, s = 4 and s = 1", "Chen and Ahn (CDC 2006)", "reaches 10⁻³ of ‖e₀‖ at trial", "never gets there in 200 trials"],
    # the methods' definitions and thresholds (supercav/ilc/stall.py), the run's parameters (notebook 10's cell)
    "10": ["μ = 0.9 × bound (56)", "Arimoto P-type (0.5/h_l)", "(r = 0.01 ||H||²)", "(≤ 10⁻⁸)", "(to 10⁻¹⁰ relative)",
           "(f = 1, 10⁻², 10⁻⁴)", "< 0.5), and if so", "(last ρ ≥ 0.5 or rounding level reached, 10⁻³ no later",
           "(200 trials, horizons × 0.25, 0.5, 1, 2, 1000 trials of the stall search)", "(cond(H) > 1e12, O6", "(cond(H) ≤ 10¹²)", "whether it certifies 10⁻³",
           'Moore, Chen & Ahn, "Iterative learning control: a tutorial and big picture view", 45th IEEE CDC (2006)',
           "the zero at s = 4 as recalled and at s = 1", "Longman's (2000) robot joint",
           "the robot joint at 2 s and 4 s and the discrete plant at 4 s", "(||e_n|| ≥ 10⁻² ||e_0||)",
           "after the 200 trials", "within the 200 trials", "not yet a stall at trial 200", "with r = 0.01 ||H||² ends",
           "with the constant w = 1e−6", "reaches 10⁻³ depends", "(f = 1 to 10⁻⁴)", "its gain 0.5/h_l",
           "relative-degree-3 plant"],
    # the paper's Section 4.2 (10 %, eq. (63)'s 0.2, Figures 6-7's 100 and 10 trials and 1.2) and the scenario's cases
    "05": ["1 + U(−10 %, +10 %)", "Does 10 % parameter uncertainty give ‖Δ‖ < 0.2?", "parameters within 10 % of nominal",
           "3. a **constructed", "horizon 3 s", "(standard deviation 5 %, so 95 % fall inside ±10 %)", "the ±10 % box",
           "Figure 6 — ‖Δ‖ ≤ 0.2, 100 trials", "with ‖Δ‖ ≤ 0.2 (thin lines)", "with ‖Δ‖ = 0.2 exactly",
           "Figure 6: 0.2 < ‖Δ‖ < 1", "not only for 0.2", "draws with 0.2 < ‖Δ‖ < 1",
           "‖Δ‖ = 0.5 and 0.9, and Δ = −0.9 I (the true plant is 0.1 H", "Figure 7 — ‖Δ‖ = 1.2, 10 trials",
           "A random Δ with ‖Δ‖ = 1.2, and the constructed worst case Δ = −1.2 I (the true plant is −0.2 H",
           "the N = 300 sweeps", "(here μ = 0.9/σ_max²", "(x = {0.5, 0.99}", "steps 2–5", "Δ_t = ±0.5 r_cert(t0)"],
}


#: The README's findings that ``tests/test_readme_findings.py`` checks against the tables (quoted as they appear).
CHECKED_IN_TEST_README_FINDINGS = [
    "(97 of 3190 tried", "(at most 0.879 of it after 100 trials)", "(Δ = −0.99 S³), run for 400 trials, reaches 0.0135",
    "at 0.24)", "every one of the 45 (w, horizon)", "(45, with 32 causal shifts", "on all 200 trials",
    "tables' 12 digits from trial 46 and in double precision from trial 59",
    "at every w at 2.5 and 3 s, but not within 200 trials at 4 s", "at 6 of the 17 indefinite",
    "where the adaptive method needs 94 at the scenario's w (50 with w a hundred", "at all 180 (w, μ, horizon",
    "through the conditioning of H (σ_min/σ_max = 0.035)",
    "at trial 94 (printed) and 39 (consistent) with the scenario's w = 2.5 × 10⁻⁷, at 50 and 7 with w/100, "
    "and not within 200 trials from w = 2.5 × 10⁻⁶", "at trial 200: 0.0067 printed, 0.0026 consistent",
    "(trials 50 and 7 for every", "after 200 trials, and above 10⁻² of it", "in all 20 indefinite",
    "(down to 9 × 10⁻⁴ of ‖e₀‖)", "none of the 4 definite", "‖e*‖ = 0.0406", "(62 of 62 members", "5 of 5 plants",
    "from P₀ = I in 42 of 62"]


def _phrases(nb: str) -> tuple[list[str], list[str]]:
    results = (RESULTS[nb]() if nb in RESULTS else []) + (CHECKED_IN_TEST_README_FINDINGS if nb == "README" else [])
    return results, INPUTS.get(nb, [])


def classify(nb: str) -> dict:
    """Every number token of notebook ``nb``'s markdown, by class: reference, mathematics, input,
    result (checked) or unclassified (with its context)."""
    text = markdown(nb)
    results, inputs = _phrases(nb)
    def spans(phrases):
        out = []
        for p in phrases:
            i = text.find(p)
            while i >= 0:
                out.append((i, i + len(p)))
                i = text.find(p, i + 1)
        return out
    refs = [m.span() for m in REFERENCE.finditer(text)]
    res_spans, in_spans = spans(results), spans(inputs)
    inside = lambda m, sp: any(a <= m.start() and m.end() <= b for a, b in sp)  # noqa: E731
    counts = {"total": 0, "reference": 0, "mathematics": 0, "input": 0, "result": 0, "unclassified": []}
    for m in NUMBER.finditer(text):
        counts["total"] += 1
        if inside(m, res_spans):
            counts["result"] += 1
        elif inside(m, refs):
            counts["reference"] += 1
        elif MATHEMATICS.match(m.group()):
            counts["mathematics"] += 1
        elif inside(m, in_spans):
            counts["input"] += 1
        else:
            counts["unclassified"].append(text[max(0, m.start() - 40):m.start()] + "[[" + m.group() + "]]"
                                          + text[m.end():m.end() + 15])
    return counts


@pytest.mark.parametrize("nb", sorted(RESULTS))
def test_the_results_the_prose_quotes_are_the_tables(nb):
    text = markdown(nb)
    missing = [p for p in RESULTS[nb]() if p not in text]
    assert not missing, f"notebook {nb}'s markdown does not say (from the tables): {missing}"


@pytest.mark.parametrize("nb", sorted(INPUTS))
def test_the_declared_inputs_are_quoted(nb):
    text = markdown(nb)
    stale = [p for p in INPUTS[nb] + (CHECKED_IN_TEST_README_FINDINGS if nb == "README" else []) if p not in text]
    assert not stale, f"notebook {nb}: declared phrases no longer in the markdown: {stale}"


@pytest.mark.parametrize("nb", NOTEBOOKS)
def test_every_number_in_the_prose_is_classified(nb):
    left = classify(nb)["unclassified"]
    assert not left, (f"notebook {nb}: numbers in the markdown that are neither a reference, mathematics, a declared "
                      f"input nor a result checked against a table (add them to RESULTS or INPUTS): {left}")


def test_the_classifier_catches_an_unchecked_number(monkeypatch):
    text = markdown("04") + " The new run reaches 10⁻³ at trial 77."
    monkeypatch.setattr(__import__(__name__), "markdown", lambda nb: text)
    assert any("[[77]]" in u for u in classify("04")["unclassified"])


if __name__ == "__main__":
    totals = {}
    for nb in NOTEBOOKS:
        c = classify(nb)
        print(f"{nb}: {c['total']:4d} numbers: {c['result']:3d} results checked, {c['reference']:3d} references, "
              f"{c['mathematics']:3d} mathematics, {c['input']:3d} inputs/paper constants, "
              f"{len(c['unclassified'])} unclassified")
        for u in c["unclassified"]:
            print("     ", u)
        for k in ("total", "result", "reference", "mathematics", "input"):
            totals[k] = totals.get(k, 0) + c[k]
        totals["unclassified"] = totals.get("unclassified", 0) + len(c["unclassified"])
    print("all:", totals)
