"""A notebook's set-up in one call: root, output folders, scenario, vehicle, figure style.

Every notebook starts the same way: its parameters cell, the generated
``validate_parameters`` cell, then :func:`notebook_context`::

    from supercav.studies.notebook import notebook_context
    ctx = notebook_context(params)

and then only the study's calls, plots and prose, using ``ctx.root``, ``ctx.out``,
``ctx.scenario``, ``ctx.vehicle`` and ``ctx.sweeps``.

This module is part of the studies: it imports :mod:`supercav.vehicle`,
:mod:`supercav.report` and :mod:`supercav.paths`, never :mod:`supercav.runner`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from supercav.paths import repo_root
from supercav.report.figures import apply_deterministic_style
from supercav.report.tables import output_dirs
from supercav.vehicle.params import ScenarioParams, VehicleParams, load_scenario, load_vehicle

__all__ = ["NotebookContext", "notebook_context"]


@dataclass(frozen=True)
class NotebookContext:
    """What a notebook needs besides its parameters.

    Attributes
    ----------
    root : pathlib.Path
        The repository root (absolute): where ``data/``, ``notebooks/`` and ``reports/`` are.
    out : dict of str to pathlib.Path
        The output folders under ``root / params.out_dir``, created:
        ``"tables"``, ``"figures"``, ``"data"``, ``"summary_sections"``, and ``"root"``
        (the output root itself), as :func:`supercav.report.tables.output_dirs` returns them.
    scenario : ScenarioParams or None
        The scenario loaded from ``root / params.scenario_file`` (SI units, angles in rad, as
        in the file); ``None`` when the notebook has no ``scenario_file`` parameter
        (notebooks 07 and 09).
    vehicle : VehicleParams or None
        The vehicle (SI units, angles in rad): loaded from ``root / params.vehicle_file`` when
        the notebook has that parameter (notebook 01), otherwise from the scenario's
        ``[meta].vehicle_file``; ``None`` when there is neither (notebooks 07 and 09).
    sweeps : pathlib.Path or None
        ``root / params.sweeps_dir``, the committed sweep results the notebook reads (never
        runs); ``None`` when the notebook has no ``sweeps_dir`` parameter.
    """

    root: Path
    out: dict
    scenario: ScenarioParams | None = None
    vehicle: VehicleParams | None = None
    sweeps: Path | None = None


def notebook_context(params: Any, root: str | Path | None = None) -> NotebookContext:
    """Set a notebook up: figure style, repository root, output folders, scenario and vehicle.

    In this order:

    1. apply the byte-reproducible figure style
       (:func:`supercav.report.figures.apply_deterministic_style`);
    2. find the repository root (:func:`supercav.paths.repo_root`) unless ``root`` is given;
    3. create the output folders under ``root / params.out_dir``
       (:func:`supercav.report.tables.output_dirs`);
    4. if ``params`` has ``scenario_file``, load the scenario; the vehicle comes from
       ``params.vehicle_file`` if ``params`` has it, else from the scenario's
       ``[meta].vehicle_file``;
    5. if ``params`` has ``sweeps_dir``, name the folder of the committed sweeps.

    Parameters
    ----------
    params : object
        The notebook's validated parameters (what ``validate_parameters`` returns), or any
        object with the attribute ``out_dir`` (str, relative to the root or absolute) and
        optionally ``scenario_file``, ``vehicle_file`` and ``sweeps_dir`` (str, relative to
        the root or absolute).
    root : path-like, optional
        The repository root; by default :func:`supercav.paths.repo_root`.

    Returns
    -------
    NotebookContext
        Frozen: ``root``, ``out``, ``scenario``, ``vehicle``, ``sweeps`` (the fields a
        notebook's parameters do not provide are ``None``).

    Raises
    ------
    supercav.paths.RepositoryNotFoundError
        If no ``root`` is given and the repository cannot be found.
    supercav.vehicle.params.ParameterError
        If the scenario or vehicle file is missing or invalid (the message names the file
        and the key), as :func:`~supercav.vehicle.params.load_scenario` and
        :func:`~supercav.vehicle.params.load_vehicle` raise it.

    Examples
    --------
    >>> import tempfile, types
    >>> out = tempfile.mkdtemp()
    >>> params = types.SimpleNamespace(scenario_file="data/scenarios/default.toml", out_dir=out)
    >>> ctx = notebook_context(params)
    >>> ctx.scenario.sampling["dt"]  # s
    0.01
    >>> ctx.vehicle.name == load_vehicle(ctx.scenario.vehicle_path(ctx.root)).name
    True
    >>> sorted(ctx.out)
    ['data', 'figures', 'root', 'summary_sections', 'tables']
    >>> ctx.out["figures"].is_dir(), ctx.sweeps is None
    (True, True)
    """
    apply_deterministic_style()
    root = repo_root() if root is None else Path(root)
    out = output_dirs(root / params.out_dir)
    scenario_file = getattr(params, "scenario_file", None)
    vehicle_file = getattr(params, "vehicle_file", None)
    scenario = load_scenario(root / scenario_file) if scenario_file is not None else None
    if vehicle_file is not None:
        vehicle = load_vehicle(root / vehicle_file)
    elif scenario is not None:
        vehicle = load_vehicle(scenario.vehicle_path(root))
    else:
        vehicle = None
    sweeps_dir = getattr(params, "sweeps_dir", None)
    sweeps = root / sweeps_dir if sweeps_dir is not None else None
    return NotebookContext(root=root, out=out, scenario=scenario, vehicle=vehicle, sweeps=sweeps)
