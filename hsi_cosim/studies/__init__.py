"""Studies built on runs: one run with its result files, convergence, parameter sweeps.

``run`` (a scenario run with its observers, summary and files; the monolithic
reference run), ``convergence`` (error against the reference per step),
``sweep`` (many runs on Dask). The top layer below the CLI.
"""
