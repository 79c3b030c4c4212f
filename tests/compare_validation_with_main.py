"""Compare the validation messages of this checkout with those of another revision (not a test).

Usage (from the repository root)::

    python tests/compare_validation_with_main.py [REVISION]   # default: main

Runs the corrupted-input campaign of tests/corrupt_inputs.py (vehicle and scenario documents,
scenario overrides, notebook parameters, sweep files) with this checkout's ``supercav`` and
with REVISION's (``git archive`` into a temporary folder, same data files), and prints per
kind the number of cases, how many REVISION refuses and how many outcomes (the exception's
type and message, or the accepted result) are identical, then the first differences.
"""

import json
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def campaign(cases_dir: Path) -> dict:
    sys.path.insert(0, str(ROOT / "tests"))
    import corrupt_inputs as ci
    try:  # the package in wings
        from supercav.runner import nbparams, sweep
        from supercav.runner.registry import SPECS
        from supercav.vehicle import params
    except ImportError:  # a revision with the flat layout
        from supercav import nbparams, params, sweep
        from supercav.registry import SPECS

    def outcome(run):
        try:
            result = run()
        except Exception as exc:  # noqa: BLE001  (the outcome is what is compared)
            return f"{type(exc).__name__}: {exc}"
        return "OK " + repr(getattr(result, "__dict__", result))[:300]

    out = {}
    for kind, name, load in (("vehicle", "vehicles/dzielski_kurdila.toml", params.vehicle_from_dict),
                             ("scenario", "scenarios/default.toml", params.scenario_from_dict)):
        out[kind] = [(label, outcome(lambda: load(raw, where="FILE.toml")))
                     for label, raw, _ in ci.document_cases(ROOT / "data" / name)]
    scenario_file = ROOT / "data" / "scenarios" / "default.toml"
    scenario = params.load_scenario(scenario_file)
    out["override"] = [
        (f"{dotted}={value!r} {command}", outcome(lambda: params.override_scenario(
            scenario, {dotted: value}, "test", command=command)))
        for dotted, value in ci.override_cases(tomllib.loads(scenario_file.read_text()))
        for command in ("start", "fit")]
    out["notebook"] = [
        (f"{name} {given!r} {how}", outcome(lambda: run(given, name)))
        for name, given in ci.notebook_cases(SPECS)
        for how, run in (("validate", lambda g, n: vars(nbparams.validate_parameters(g, n))),
                         ("overrides", lambda g, n: nbparams.check_overrides(n, g)))]
    out["sweep"] = []
    for i, (label, text) in enumerate((f"{f.name} {label}", text)
                                      for f in sorted((ROOT / "data" / "sweeps").glob("*.toml"))
                                      for label, text, _ in ci.sweep_cases(f)):
        path = cases_dir / f"case{i:05d}.toml"
        path.write_text(text)
        out["sweep"].append((label, outcome(lambda: (lambda s: (s.name, s.tasks, s.axes))(
            sweep.load_sweep(path, root=ROOT)))))
    return out


def main(revision: str = "main") -> int:
    if os.environ.get("_COMPARE_CASES"):
        json.dump(campaign(Path(os.environ["_COMPARE_CASES"])), sys.stdout, default=repr)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "other"
        other.mkdir()
        archive = subprocess.run(["git", "archive", revision, "supercav"], cwd=ROOT, check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(other)], input=archive, check=True)
        (Path(tmp) / "cases").mkdir()
        results = {}
        for name, path in ((revision, other), ("this checkout", ROOT)):
            env = {**os.environ, "PYTHONPATH": str(path), "SUPERCAV_ROOT": str(ROOT),
                   "_COMPARE_CASES": str(Path(tmp) / "cases")}
            results[name] = json.loads(subprocess.run(
                [sys.executable, __file__], env=env, check=True, capture_output=True,
                text=True, cwd=tmp).stdout)
    theirs, ours = results[revision], results["this checkout"]
    differ = 0
    for kind in theirs:
        pairs = list(zip(theirs[kind], ours[kind]))
        same = sum(a == b for a, b in pairs)
        refused = sum(not a[1].startswith("OK") for a in theirs[kind])
        print(f"{kind}: {len(pairs)} cases, {refused} refused by {revision}, {same} identical")
        for a, b in [p for p in pairs if p[0] != p[1]][:5]:
            print(f"  {a[0]}\n    {revision}: {a[1]}\n    here: {b[1]}")
        differ += len(pairs) - same
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:]))
