"""The vehicle: parameter files, the nonlinear model, its linearisations and the ILC channel.

Modules
-------
params     Strictly validated TOML parameter files (vehicle, scenario) with units and sources.
geometry   Mass properties of the cone-cylinder body (derived parameter values).
model      The two-state model of Section 2: forces, trim, linearisations (``paper`` and
           ``consistent``, eqs. (27)-(28)), ZOH discretisation, errata.
scenario   The fin-stabilised loop (LQR) and the cavitator ILC channel of Figure 1: the lifted
           plant H, the command, trial signals.
nonlinear  The sampled-data nonlinear vehicle as the true trial plant (notebook 08).

Imports: :mod:`supercav.ilc` (the lifted operators) and the base modules; never
:mod:`supercav.studies`, :mod:`supercav.report` or :mod:`supercav.runner`.

Examples
--------
>>> from supercav.vehicle import load_scenario, load_vehicle, build_vehicle_ilc
>>> from supercav.paths import repo_root
>>> scenario = load_scenario(repo_root() / "data/scenarios/default.toml")
>>> channel = build_vehicle_ilc(load_vehicle(scenario.vehicle_path(repo_root())), "consistent", scenario)
>>> channel.H.N, channel.H.l       # samples per trial, relative degree
(300, 1)
"""

import importlib

# Loaded on first use (PEP 562): ``supercav.vehicle.params`` alone, as a notebook's parameters
# cell and the command line need it, does not import python-control.
_HOME = {**dict.fromkeys(("VARIANTS", "LinearModel", "TrimPoint", "linearize", "state_derivative", "trim"), "model"),
         **dict.fromkeys(("ParameterError", "ScenarioParams", "VehicleParams", "load_scenario", "load_vehicle"),
                         "params"),
         **dict.fromkeys(("FinLoop", "VehicleILC", "build_vehicle_ilc", "definiteness", "design_fin_lqr",
                          "trial_signals"), "scenario")}


def __getattr__(name: str):
    if name in _HOME:
        return getattr(importlib.import_module(f"supercav.vehicle.{_HOME[name]}"), name)
    raise AttributeError(f"module 'supercav.vehicle' has no attribute {name!r}")


__all__ = [
    "VARIANTS", "LinearModel", "TrimPoint", "linearize", "state_derivative", "trim",
    "ParameterError", "ScenarioParams", "VehicleParams", "load_scenario", "load_vehicle",
    "FinLoop", "VehicleILC", "build_vehicle_ilc", "definiteness", "design_fin_lqr", "trial_signals",
]
