"""hsi-cosim: FMI co-simulation of bilateral human-swarm interaction (Liu).

Modules: ``fmu`` (one FMU instance through FMPy's low-level API), ``signals``
(variable names and vector shorthand), ``graph`` (evaluation order from
connections and ModelStructure), ``master`` (the fixed-step master algorithm),
``observers`` (recording, progress), ``scenario`` (scenario files and their
validation), ``run`` (a run with its observers), ``results`` (results.csv,
summary.json), ``analysis`` and ``figures`` (the paper's metrics and figures),
``reference`` (the monolithic delay ODE), ``convergence``, ``storage`` (eq. 14),
``sweep`` (Dask), ``ssp`` (SSP/OSP export and import), ``info`` (interface
tables), ``cli`` (the hsi-cosim command).
"""

__version__ = "0.1.0"
