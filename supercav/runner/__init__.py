"""The machinery: ``python -m supercav`` and what runs the notebooks.

Imports: any wing; no study imports it. This ``__init__`` imports nothing. The notebooks and their
parameters are declared in :mod:`supercav.studies.notebook_params`, which a notebook calls (never the
runner).

Modules
-------
cli            ``python -m supercav model | reproduce | bench | sweep``.
reproduce      The notebooks run with papermill into a staging copy of the output folder and
               published all or nothing (exit codes 0/1/2/130); ``reproduce --check``.
publish        A staging copy of an output folder, published by one atomic directory exchange.
executed       Executed notebooks normalised (nbconvert preprocessors, no machine paths).
outputs_check  A regenerated tree compared with the committed ``reports/``.
summary        The summary page ``reports/README.md``.
sweep          Parameter sweeps, resumable shards, one executor loop (in-process, a pool, Dask).
bench          Speed and memory benchmarks (ratios measured side by side in one run).
"""
