"""Property tests (hypothesis, derandomized: the same examples on every run and machine).

* the GI residual is non-increasing for mu inside the bound (56), for random small H;
* the POILC identity ||e_{j+1}||^2 + w alpha^2 = ||e_j||^2 - <e, G e>^2 / (w + ||G e||^2)
  (G = H, eq. 47; G = H P, eq. 51);
* the lifted matrix H and free response reproduce ``control.forced_response`` for random
  stable systems (relative degree 0, 1 and 2);
* the parameter loaders against randomly corrupted files: always a ParameterError naming
  the file, or a file that is still valid and loads. ``pytest -s`` prints how many
  corruptions were tried and which error kinds they produced.
"""

import collections
import math
import re
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from supercav.ilc.gi import gi_lyapunov_bound, gi_lyapunov_solve
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.lifted import LiftedPlant, free_response, lifted_matrix
from supercav.ilc.markov import markov_parameters, relative_degree
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
VEHICLE_FILE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"
SCENARIO_FILE = ROOT / "data" / "scenarios" / "default.toml"

#: Deterministic: derandomize (examples from a fixed seed), no example database.
DETERMINISTIC = dict(derandomize=True, database=None, deadline=None, print_blob=True,
                     suppress_health_check=[HealthCheck.too_slow])


# =========================================================================== GI


@settings(max_examples=60, **DETERMINISTIC)
@given(seed=st.integers(0, 2**32 - 1), N=st.integers(1, 6), frac=st.floats(0.05, 0.999),
       general_qd=st.booleans(), random_p0=st.booleans())
def test_gi_residual_monotone_inside_bound(seed, N, frac, general_qd, random_p0):
    rng = np.random.default_rng(seed)
    H = rng.standard_normal((N, N)) * 10.0 ** rng.uniform(-2, 2)
    if general_qd:
        S = rng.standard_normal((N, N))
        Qd = S + S.T
    else:
        Qd = -1.0
    P0 = rng.standard_normal((N, N)) if random_p0 else None
    res = gi_lyapunov_solve(H, Qd, mu=frac * gi_lyapunov_bound(H), P0=P0, max_iter=150, tol=1e-14)
    r = res.residual_history
    assert not res.diverged
    assert np.all(np.diff(r) <= 1e-12 * r[0] + 1e-300), np.diff(r).max()


# =========================================================================== POILC identity


@settings(max_examples=60, **DETERMINISTIC)
@given(seed=st.integers(0, 2**32 - 1), N=st.integers(1, 12), log_w=st.floats(-6, 2),
       adaptive=st.booleans(), toeplitz=st.booleans())
def test_poilc_identity(seed, N, log_w, adaptive, toeplitz):
    rng = np.random.default_rng(seed)
    w = 10.0 ** log_w
    if toeplitz:
        plant = LiftedPlant.from_markov(np.concatenate([[0.0], rng.standard_normal(N)]), N)
    else:
        plant = LiftedPlant.from_dense(np.eye(N) + 0.5 * rng.standard_normal((N, N)))
    H = plant.dense()
    if adaptive:
        alg = AdaptivePOILC(w, Qd=-1.0, P0=rng.standard_normal((N, N)), implementation="literal")  # alg.P
    else:
        alg = ClassicalPOILC(w)
    alg.reset(plant)
    e = rng.standard_normal(N) * 10.0 ** rng.uniform(-3, 3)
    u = rng.standard_normal(N)
    u_next, info = alg.update(u, e)
    G = H @ alg.P if adaptive else H  # the P used by this update (P_{j+1} for gi_step)
    Ge = G @ e
    e_next = e - H @ (u_next - u)  # exact model
    lhs = e_next @ e_next + w * info["alpha"] ** 2
    rhs = e @ e - (e @ Ge) ** 2 / (w + Ge @ Ge)
    scale = e @ e
    assert abs(lhs - rhs) <= 1e-10 * scale
    assert abs(info["cost_predicted"] - rhs) <= 1e-10 * scale
    assert rhs <= scale * (1 + 1e-14)  # never worse than ||e_j||^2


# =========================================================================== lifted vs simulation


@settings(max_examples=40, **DETERMINISTIC)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), N=st.integers(1, 30),
       degree=st.sampled_from([0, 1, 2]), rho=st.floats(0.1, 0.95), with_x0=st.booleans())
def test_lifted_matrix_matches_forced_response(seed, n, N, degree, rho, with_x0):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= rho / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-12)  # stable: spectral radius rho
    B = rng.standard_normal(n)
    C = rng.standard_normal(n)
    D = float(rng.standard_normal()) if degree == 0 else 0.0
    if degree == 2:
        if n == 1:
            return  # C B = 0 leaves no path for n = 1
        C = C - (C @ B) / (B @ B) * B  # C B = 0
    h = markov_parameters(A, B, C, D, n_terms=N + 4)
    l = relative_degree(h)
    assert l == (degree if abs(h[degree]) > 1e-9 else l)
    H = lifted_matrix(h, N, l)
    x0 = rng.standard_normal(n) if with_x0 else np.zeros(n)
    u = rng.standard_normal(N)
    steps = l + N + 1  # forced_response needs at least two samples
    sys = control.ss(A, B.reshape(n, 1), C.reshape(1, n), [[D]], 1.0)
    U = np.concatenate([u, np.zeros(steps - N)])
    y = np.asarray(control.forced_response(sys, np.arange(steps), U, X0=x0).outputs).reshape(-1)
    d = free_response(A, None, C, x0, None, N, l)
    np.testing.assert_allclose(d + H @ u, y[l:l + N], rtol=0, atol=1e-9 * max(1.0, np.abs(y).max()))
    np.testing.assert_allclose(LiftedPlant.from_state_space(A, B, C, D, N=N).dense(), H, atol=1e-12)


# =========================================================================== corrupted files

CORRUPTIONS: collections.Counter = collections.Counter()
ERROR_KINDS: collections.Counter = collections.Counter()
OUTCOMES: collections.Counter = collections.Counter()

#: (kind, pattern) applied to the message after the file name; first match wins.
KIND_PATTERNS = [
    ("not valid TOML", r"not valid TOML"),
    ("cannot be read", r"cannot be read|expected UTF-8 text, got byte"),
    ("unknown section", r"unknown section"),
    ("missing section", r"missing section"),
    ("not a table", r"expected a table of parameters"),
    ("unknown field in entry", r"\]\.\w+\.\w+: unknown key"),
    ("missing value/unit/source", r"\.(value|unit|source): missing key"),
    ("unknown key", r"unknown key"),
    ("missing key", r"missing key"),
    ("not an inline table", r"expected an inline table"),
    ("wrong unit", r"\.unit: expected '"),
    ("bad source", r"\.source: expected a non-empty string"),
    ("bad note", r"\.note: expected a valid string"),
    ("wrong type", r"expected (a valid (number|integer|string|boolean|list)|a list with at least 1 item), got"),
    ("non-finite", r"expected (a )?finite number"),
    ("out of range", r"expected (a value|a non-zero|an integer >=|an integer in|one of|a list of values|"
                     r"a non-empty string|a plausible|values in|a seed)"),
    ("inconsistent values", r"(smaller than|must not exceed|at least 5 samples|must fit|whole number|at most \d+ samples|"
                            r"mean body density|slenderness|cavitator_radius / vehicle_radius|"
                            r"pitch_inertia / \(mass|says 'derived:'|source must start with)"),
    ("qd zero", r"non-zero number"),
]


def _kind(message: str) -> str:
    for kind, pattern in KIND_PATTERNS:
        if re.search(pattern, message):
            return kind
    return "other: " + message[:60]


@pytest.fixture(scope="module", autouse=True)
def _print_corruption_summary():
    yield
    if not CORRUPTIONS:
        return
    total = sum(CORRUPTIONS.values())
    lines = [f"\ncorrupted parameter files: {total} tried "
             f"({', '.join(f'{k} {v}' for k, v in sorted(CORRUPTIONS.items()))})",
             f"  outcomes: {dict(sorted(OUTCOMES.items()))}",
             f"  {len(ERROR_KINDS)} distinct ParameterError kinds:"]
    lines += [f"    {count:4d}  {kind}" for kind, count in ERROR_KINDS.most_common()]
    print("\n".join(lines))


#: TOML literals of every type, and bad numbers.
RANDOM_VALUES = st.one_of(
    st.sampled_from(['"heavy"', '""', "true", "false", "[]", "[1.0, 2.0]", '["a"]', "{ a = 1 }",
                     "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z", "3", "0", "-1", "0.0",
                     "-0.0", "nan", "+nan", "inf", "-inf", "1e400", "-1e-400", "1e300",
                     "0x10", "1_000.5"]),
    st.floats(allow_nan=False, allow_infinity=False, width=64).map(repr),
    st.integers(-10**20, 10**20).map(str),
    st.text(alphabet="abc xyz-_/^", max_size=8).map(lambda s: '"' + s + '"'),
)

KEY_LINE = re.compile(r"^(?P<key>[A-Za-z_][A-Za-z0-9_]*)(?P<pad>\s*)=\s*(?P<rest>.*)$")


def _key_lines(lines):
    return [i for i, ln in enumerate(lines) if KEY_LINE.match(ln)]


@st.composite
def corrupted(draw):
    """(label, file text, original path) for one random corruption of a shipped file."""
    original = draw(st.sampled_from([VEHICLE_FILE, SCENARIO_FILE]))
    lines = original.read_text().splitlines()
    keyed = _key_lines(lines)
    sections = [i for i, ln in enumerate(lines) if re.match(r"^\[[a-z_]+\]$", ln)]
    kind = draw(st.sampled_from(["delete key", "change value", "add key", "syntax", "rename section",
                                 "change unit", "drop value/unit/source", "bare value",
                                 "delete section", "duplicate key"]))
    i = draw(st.sampled_from(keyed))
    m = KEY_LINE.match(lines[i])
    key, rest = m["key"], m["rest"]
    if kind == "delete key":
        del lines[i]
    elif kind == "change value":
        current = re.search(r"value = (\[[^\]]*\]|[^,]+)", rest)
        mode = draw(st.sampled_from(["random", "nan", "inf", "-inf", "negate", "zero", "huge",
                                     "tiny"]))
        new = {"nan": "nan", "inf": "inf", "-inf": "-inf", "zero": "0.0", "huge": "1e300",
               "tiny": "1e-300"}.get(mode) or draw(RANDOM_VALUES)
        if mode == "negate":
            number = (current[1] if current else rest).strip()
            new = number[1:] if number.startswith("-") else "-" + number
        if current:
            lines[i] = f"{key} = " + rest[:current.start(1)] + new + rest[current.end(1):]
        else:
            lines[i] = f"{key} = {new}"
    elif kind == "add key":
        name = draw(st.sampled_from(["colour", "mass2", "Speed", "n_trails", "note", "value"]))
        where = draw(st.sampled_from(["section", "top", "inline"]))
        if where == "section":
            lines.insert(i + 1, f"{name} = {draw(RANDOM_VALUES)}")
        elif where == "top":
            lines.insert(0, f"{name} = 1")
        elif rest.startswith("{"):
            lines[i] = f"{key} = " + rest.replace("{", f"{{ {name} = {draw(RANDOM_VALUES)},", 1)
        else:
            lines.insert(i + 1, f"{name} = {{ value = 1.0, unit = \"-\", source = \"x\" }}")
    elif kind == "syntax":
        text = "\n".join(lines)
        pos = draw(st.integers(0, len(text) - 1))
        how = draw(st.sampled_from(["delete char", "insert char", "truncate", "invalid utf-8"]))
        if how == "delete char":
            text = text[:pos] + text[pos + 1:]
        elif how == "insert char":
            text = text[:pos] + draw(st.sampled_from(list("={}[]\",#\\\x00\xff'"))) + text[pos:]
        elif how == "truncate":
            text = text[:pos]
        else:
            data = text.encode("utf-8")
            return kind, data[:pos] + b"\xff\xfe" + data[pos:], original
        lines = text.split("\n")
    elif kind == "rename section":
        j = draw(st.sampled_from(sections))
        lines[j] = draw(st.sampled_from(["[vehicles]", "[Meta]", "[ilc.extra]", "[[vehicle]]", "[]",
                                         "[meta]", "[sampling]"]))
    elif kind == "change unit":
        if 'unit = "' in rest:
            unit = draw(st.sampled_from(["km/h", "", "kg", "m", "-", "rad", "1/rad^2 ", "M/S"]))
            lines[i] = f"{key} = " + re.sub(r'unit = "[^"]*"', f'unit = "{unit}"', rest, count=1)
        else:
            lines[i] = f'{key} = {{ value = 1.0, unit = "-", source = "x" }}'
    elif kind == "drop value/unit/source":
        field = draw(st.sampled_from(["value", "unit", "source"]))
        lines[i] = f"{key} = " + re.sub(rf'{field} = ("[^"]*"|\[[^\]]*\]|[^,}}]+),?\s*', "", rest, count=1)
    elif kind == "bare value":
        lines[i] = f"{key} = {draw(RANDOM_VALUES)}"
    elif kind == "delete section":
        j = draw(st.sampled_from(sections))
        end = next((k for k in sections if k > j), len(lines))
        del lines[j:end]
    elif kind == "duplicate key":
        lines.insert(i + 1, lines[i])
    return kind, ("\n".join(lines) + "\n").encode("utf-8"), original


@pytest.fixture(scope="module")
def corrupt_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("corrupted")


@settings(max_examples=500, **DETERMINISTIC)
@given(case=corrupted())
def test_loaders_on_corrupted_files_raise_parameter_error_naming_the_file(corrupt_dir, case):
    kind, data, original = case
    path = corrupt_dir / original.name
    path.write_bytes(data)
    CORRUPTIONS[kind] += 1
    loader = load_vehicle if original == VEHICLE_FILE else load_scenario
    try:
        loaded = loader(path)
    except ParameterError as exc:
        message = str(exc)
        assert str(path) in message, message
        assert "Traceback" not in message
        assert exc.__cause__ is None or isinstance(exc.__cause__, (ParameterError,)), repr(exc.__cause__)
        ERROR_KINDS[_kind(message.replace(str(path), "", 1))] += 1
        OUTCOMES["ParameterError"] += 1
        return
    # still valid: it really is a complete, finite parameter set
    OUTCOMES["still valid"] += 1
    assert tomllib.loads(data.decode("utf-8"))  # parsed
    values = [getattr(loaded, f) for f in ("mass", "speed")] if loader is load_vehicle else \
        [loaded.sampling["dt"], loaded.ilc["w"]]
    assert all(math.isfinite(v) and v > 0 for v in values)


def test_corruption_summary_counts_are_sane():
    """Runs after the corruption property test (file order): every kind was exercised."""
    if not CORRUPTIONS:
        pytest.skip("run together with the corruption property test")
    assert len(CORRUPTIONS) == 10
    assert OUTCOMES["ParameterError"] > 0.7 * sum(CORRUPTIONS.values())
    assert len(ERROR_KINDS) >= 12
    assert not [k for k in ERROR_KINDS if k.startswith("other")], ERROR_KINDS
