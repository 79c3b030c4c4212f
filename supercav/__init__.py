"""supercav: shared code for the supercav-ilc reproduction.

Modules
-------
params     TOML parameter files (vehicle, scenario) with strict validation.
model      Nonlinear two-state model, trim, linearisations (paper / consistent), errata.
lifted     Markov parameters, lifted (supervector) operators, free response.
gi         Gradient-iterative solver for A X + X^T B = F (paper Section 3.2).
ilc        ILC algorithms behind one interface, and the trial runner.
"""

__version__ = "0.1.0"
