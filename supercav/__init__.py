"""supercav: the shared code of the supercav-ilc reproduction, in five wings.

Wings (imports run downwards only: runner -> studies -> vehicle -> ilc, and studies -> report)
------------------------------------------------------------------------------------------------
runner    The machinery: ``python -m supercav`` (reproduce, sweep, bench, model), publishing
          by one directory exchange, the notebooks' parameters.
studies   One module per paper section or study: the functions its notebook calls, the
          claims table, the sweep tasks.
vehicle   Parameter files, the nonlinear model, linearisations, the fin loop and ILC channel,
          the sampled-data nonlinear plant.
ilc       Lifted operators, the ILC algorithms behind one interface, the trial runner, exact
          fast paths, the GI solver.
report    Deterministic figures and tables, and the plots.

Base modules, imported by any wing: :mod:`supercav.paths` (the repository root) and
:mod:`supercav.validation` (the pydantic base of every input check: parameter files, notebook
parameters, sweep files).
``tests/test_layout.py`` checks the direction (tools/import_graph.py prints the graph).
"""

__version__ = "0.1.0"
