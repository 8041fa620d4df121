"""Studies built on runs: one run with its result files, convergence, sweeps, the loop linearized, live runs.

``run`` (a scenario run with its observers, summary and files; the monolithic
reference run), ``device_link`` (the health of a run's device links),
``convergence`` (error against the reference per step), ``sweep`` (many runs on
Dask, locally or on a TLS scheduler), ``linearized`` (the loop's spectra over the
delays), ``live`` and ``live_view`` (runs paced to the wall clock, and their
window), ``emulator`` (the master arm and its human as a UDP device). The top
layer below the CLI.
"""
