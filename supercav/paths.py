"""Where the repository is: the root that holds ``data/``, ``notebooks/`` and ``reports/``.

A base module (no import from the wings): the vehicle's parameter files, the notebooks'
set-up and the runner all find the checkout the same way.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["ROOT_ENV", "RepositoryNotFoundError", "is_repository_root", "repo_root"]

ROOT_ENV = "SUPERCAV_ROOT"


class RepositoryNotFoundError(RuntimeError):
    """The repository root (with ``data/`` and ``notebooks/``) cannot be found."""


def is_repository_root(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a checkout of the repository.

    Parameters
    ----------
    path : path-like
        Folder to test.

    Returns
    -------
    bool
        True if it holds ``pyproject.toml``, ``data/vehicles/`` and ``notebooks/``.
    """
    path = Path(path)
    return (path / "pyproject.toml").is_file() and (path / "data" / "vehicles").is_dir() \
        and (path / "notebooks").is_dir()


def repo_root() -> Path:
    """Return the repository root: where ``data/``, ``notebooks/`` and ``reports/`` are.

    Looked for in this order:

    1. the environment variable ``SUPERCAV_ROOT``, if set (it must name a checkout);
    2. the checkout that holds the imported ``supercav`` package (an editable
       install, ``pip install -e .``, or the source tree on ``sys.path``);
    3. the working directory or its nearest parent that is a checkout (a
       non-editable ``pip install .`` used from inside the repository, for
       example a kernel started in ``notebooks/``).

    Returns
    -------
    pathlib.Path
        Absolute path.

    Raises
    ------
    RepositoryNotFoundError
        If ``SUPERCAV_ROOT`` names no checkout, or none of the above is one; the
        message says what to do.
    """
    env = os.environ.get(ROOT_ENV)
    if env:
        root = Path(env).expanduser().resolve()
        if not is_repository_root(root):
            raise RepositoryNotFoundError(
                f"{ROOT_ENV}={env} is not a supercav-ilc checkout (expected pyproject.toml, "
                f"data/vehicles/ and notebooks/ in {root}); set it to the repository root or unset it"
            )
        return root
    package_parent = Path(__file__).resolve().parent.parent  # supercav/paths.py -> the checkout
    if is_repository_root(package_parent):
        return package_parent
    cwd = Path.cwd().resolve()
    for folder in (cwd, *cwd.parents):
        if is_repository_root(folder):
            return folder
    raise RepositoryNotFoundError(
        f"cannot find the supercav-ilc repository (data/, notebooks/): the package is installed in "
        f"{package_parent}, not in a checkout, and neither the working directory {cwd} nor a parent "
        f"is one. Run from inside the repository, set {ROOT_ENV}=/path/to/supercav-ilc, or install "
        f"the checkout in editable mode (pip install -e .)"
    )
