"""The machinery: batch regeneration, staging, notebook parameters, limits, sweeps, benchmarks
and the command line. It sits above the studies; no study imports it.

Modules
-------
cli            ``python -m supercav``: the subcommands ``model``, ``reproduce``, ``sweep``,
               ``bench``.
reproduce      Running the registered notebooks with papermill in a staging tree, all or
               nothing (exit codes 0/1/2/130); ``reproduce --check``.
executed       Normalising executed notebooks (volatile metadata, machine paths).
summary        The summary page ``reports/README.md``.
staging        The swap of a finished staging tree into the output folder, its journal and
               recovery (an untrusted journal is validated, never followed out of the folder).
publish        Publishing a finished tree by one directory exchange; the output folders' write lock.
outputs_check  Comparing a regenerated tree with the committed ``reports/``.
nbparams       Notebook parameter specs, their validation inside a kernel and the generated
               parameters cells.
registry       The notebooks, their parameters and expected outputs.
limits         Cost bounds and scenario overrides checked before a run (each study owns its
               own pre-run check: :func:`supercav.studies.scenario_check`).
sweep          Parameter sweeps, resumable shards, one executor loop (in-process, a pool, Dask).
bench          Speed and memory benchmarks (ratios measured side by side in one run).

Imports: any wing. This ``__init__`` imports nothing, so that a notebook kernel that validates
its parameters (:mod:`supercav.runner.nbparams`) does not load papermill or Dask.

Examples
--------
The command line is the interface::

    python -m supercav reproduce --quick --only 01
    python -m supercav sweep data/sweeps/smoke.toml --workers 2
"""
