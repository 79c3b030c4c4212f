"""The installable package: requirements, repo_root(), a non-editable install used elsewhere.

The non-editable test installs the package (``pip install --no-deps``, from a copy of the
sources) into a throwaway venv that sees this interpreter's site-packages through a ``.pth``
file, so nothing is downloaded but the build backend, and runs it from other directories.
"""

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from supercav import paths
from supercav.paths import ROOT_ENV, RepositoryNotFoundError, repo_root

ROOT = Path(__file__).resolve().parents[1]
REQUIREMENTS = ROOT / "environment-free-requirements.txt"


def _requirement_lines():
    lines = [line.split("#")[0].strip() for line in REQUIREMENTS.read_text().splitlines()]
    return [line for line in lines if line]


def _name(requirement):
    return re.split(r"[<>=!~\[ ;]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def test_requirements_file_installs_the_package_and_repeats_pyproject_bounds():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["build-system"]["build-backend"] == "setuptools.build_meta"
    lines = _requirement_lines()
    assert "-e ." in lines
    requirements = {_name(r): r.replace(" ", "") for r in lines if not r.startswith("-")}
    declared = list(project["project"]["dependencies"])
    for extra in project["project"]["optional-dependencies"].values():
        declared += extra
    for requirement in declared:
        name = _name(requirement)
        assert requirements.get(name) == requirement.replace(" ", ""), (
            f"{requirement} (pyproject.toml) vs {requirements.get(name)} ({REQUIREMENTS.name})")
    assert set(requirements) == {_name(r) for r in declared}
    assert all(">=" in r for r in requirements.values())  # lower bounds, not pins


def test_repo_root_order_and_error(tmp_path, monkeypatch):
    monkeypatch.delenv(ROOT_ENV, raising=False)
    assert repo_root() == ROOT  # the checkout holding the imported package
    monkeypatch.setenv(ROOT_ENV, str(tmp_path))
    with pytest.raises(RepositoryNotFoundError, match=f"{ROOT_ENV}=.* is not a supercav-ilc checkout"):
        repo_root()
    clone = tmp_path / "clone"
    for folder in ("data/vehicles", "notebooks"):
        (clone / folder).mkdir(parents=True)
    (clone / "pyproject.toml").write_text("")
    monkeypatch.setenv(ROOT_ENV, str(clone))
    assert repo_root() == clone.resolve()  # the variable wins over the package's checkout
    # a package outside any checkout: the working directory (or a parent), else a clear error
    monkeypatch.delenv(ROOT_ENV)
    monkeypatch.setattr(paths, "__file__", str(tmp_path / "site-packages" / "supercav" / "paths.py"))
    monkeypatch.chdir(clone / "notebooks")
    assert repo_root() == clone.resolve()
    monkeypatch.chdir(tmp_path)
    with pytest.raises(RepositoryNotFoundError) as info:
        repo_root()
    message = str(info.value)
    assert "Run from inside the repository" in message and ROOT_ENV in message
    assert "pip install -e ." in message


def _throwaway_venv(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site_dir = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                              check=True, capture_output=True, text=True).stdout.strip()
    shared = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    Path(site_dir, "_shared_site_packages.pth").write_text("\n".join(shared) + "\n")
    return python


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", ROOT_ENV, "VIRTUAL_ENV")}
    env.update(extra)
    return env


def test_non_editable_install_runs_from_other_directories(tmp_path):
    """``pip install .`` (not editable): import and ``python -m supercav`` outside the checkout."""
    source = tmp_path / "src"  # a copy, so the build leaves nothing in the checkout
    source.mkdir()
    shutil.copy2(ROOT / "pyproject.toml", source)
    shutil.copytree(ROOT / "supercav", source / "supercav",
                    ignore=shutil.ignore_patterns("__pycache__"))
    python = _throwaway_venv(tmp_path)
    install = subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-deps",
                              "--no-build-isolation", str(source)],
                             capture_output=True, text=True, env=_clean_env())
    assert install.returncode == 0, install.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()

    def run(*args, cwd=elsewhere, **env):
        return subprocess.run([str(python), *args], cwd=cwd, capture_output=True, text=True,
                              env=_clean_env(**env), timeout=300)

    where = run("-c", "import supercav, supercav.studies.notebook_params as n; print(supercav.__file__)")
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(tmp_path / "venv"), where.stdout
    # outside any checkout, without SUPERCAV_ROOT: exit 2 and a message saying what to do
    lost = run("-m", "supercav", "reproduce", "--only", "07", "--out", str(tmp_path / "r"))
    assert lost.returncode == 2, lost.stderr
    assert "cannot find the supercav-ilc repository" in lost.stderr and ROOT_ENV in lost.stderr
    assert not (tmp_path / "r").exists()
    # with SUPERCAV_ROOT, or from a folder inside the checkout
    root = "import supercav.studies.notebook_params as n; print(n.repo_root())"
    assert run("-c", root, SUPERCAV_ROOT=str(ROOT)).stdout.strip() == str(ROOT)
    assert run("-c", root, cwd=ROOT / "notebooks").stdout.strip() == str(ROOT)
    described = run("-m", "supercav", "model", "--params",
                    str(ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"), "--variant", "paper")
    assert described.returncode == 0 and "poles" in described.stdout.lower(), described.stderr


def _installed_from_this_checkout():
    try:
        dist = importlib.metadata.distribution("supercav-ilc")
    except importlib.metadata.PackageNotFoundError:
        return False
    probe = subprocess.run([sys.executable, "-c", "import supercav; print(supercav.__file__)"],
                           cwd="/", capture_output=True, text=True, env=_clean_env())
    return dist is not None and probe.stdout.strip() == str(ROOT / "supercav" / "__init__.py")


@pytest.mark.notebook
@pytest.mark.skipif(not _installed_from_this_checkout(),
                    reason="needs this checkout installed (pip install -e ., the README's first command)")
def test_papermill_from_the_notebooks_folder_without_pythonpath(tmp_path):
    executed = tmp_path / "07.ipynb"
    run = subprocess.run(
        [sys.executable, "-m", "papermill", "07_claims.ipynb", str(executed), "-p", "out_dir",
         str(tmp_path / "out"), "--kernel", "python3"],
        cwd=ROOT / "notebooks", capture_output=True, text=True, env=_clean_env(), timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tmp_path / "out" / "tables" / "claims.csv").is_file()


def test_lock_file_pins_every_requirement_at_or_above_its_lower_bound():
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    lock = ROOT / "requirements-lock.txt"
    lines = [line.strip() for line in lock.read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    assert lines[-1] == "-e ."  # the package itself, relative (no machine path)
    pins = {}
    for line in lines[:-1]:
        requirement = Requirement(line)
        (spec,) = requirement.specifier  # exactly one '==' pin per line
        assert spec.operator == "==", line
        pins[canonicalize_name(requirement.name)] = spec.version
    assert "supercav-ilc" not in pins
    for line in _requirement_lines():
        if line.startswith("-"):
            continue
        requirement = Requirement(line)
        pinned = pins.get(canonicalize_name(requirement.name))
        assert pinned is not None, f"{requirement.name} is not pinned in {lock.name}"
        assert requirement.specifier.contains(pinned), f"{requirement.name}=={pinned} vs {line}"


def _lock_tool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("lock_requirements",
                                                  ROOT / "tools" / "lock_requirements.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def test_lock_tool_refuses_a_version_that_the_oldest_admitted_python_cannot_install():
    tool = _lock_tool()
    assert tool.oldest_python(">=3.11") == "3.11.0"
    assert tool.oldest_python(">= 3.11.5") == "3.11.5"
    with pytest.raises(ValueError, match="requires-python"):
        tool.oldest_python("~=3.11")
    resolved = [  # the shape of `pip install --report`'s "install" list
        {"metadata": {"name": "soupsieve", "version": "4.1.5", "requires_python": ">=3.11.5"}},
        {"metadata": {"name": "soupsieve", "version": "2.10", "requires_python": ">=3.10"}},
        {"metadata": {"name": "six", "version": "1.17.0"}},  # no Requires-Python: any
    ]
    assert tool.pins_excluding(resolved, "3.11.0") == ["soupsieve==4.1.5 (Requires-Python >=3.11.5)"]
    assert tool.pins_excluding(resolved, "3.11.7") == []


def test_lock_pins_install_on_the_oldest_python_the_project_admits():
    """Every pin of the lock that is installed here at its pinned version (all of them in the
    quick start's environment) admits the oldest Python of ``requires-python`` (Debian 12 has
    3.11.2; soupsieve 4.1.5 needed 3.11.5 and broke the quick start there)."""
    from packaging.requirements import Requirement
    from packaging.specifiers import SpecifierSet

    tool = _lock_tool()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    oldest = tool.oldest_python(project["requires-python"])
    checked, excluding = 0, []
    for line in (ROOT / "requirements-lock.txt").read_text().splitlines():
        if not line.strip() or line.startswith(("#", "-")):
            continue
        requirement = Requirement(line)
        try:
            installed = importlib.metadata.distribution(requirement.name)
        except importlib.metadata.PackageNotFoundError:
            continue
        if installed.version != next(iter(requirement.specifier)).version:
            continue  # another version here (the newest-versions environment of CI's tests)
        checked += 1
        requires = installed.metadata.get("Requires-Python")
        if requires and not SpecifierSet(requires).contains(oldest, prereleases=True):
            excluding.append(f"{line} (Requires-Python {requires})")
    assert checked > 0
    assert excluding == [], f"pins that Python {oldest} cannot install: {excluding}"
