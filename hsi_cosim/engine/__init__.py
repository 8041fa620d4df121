"""The co-simulation engine: FMU instances, the master algorithm and its observers.

Knows nothing of how the FMUs are built, of scenario files, the paper or studies
(tests/test_layers.py keeps it so). ``interface`` (what an FMU file declares),
``fmu_base``, ``fmu2`` and ``fmu3`` (one instance through FMPy: what both FMI
versions share, and each version's calls), ``fmu`` (opening an instance of a
file), ``signals`` (the Signal type and the vector shorthand), ``graph``
(evaluation order from connections and ModelStructure), ``master`` (the
co-simulation, its time loop, and the view its observers and manipulators get),
``algorithms`` (Gauss-Seidel and Jacobi), ``observers`` (sampling, recording,
progress), ``pacing`` (runs paced to the wall clock), ``interrupt`` (SIGINT and
SIGTERM, and failures observers find, as a stop between steps), ``results`` (results.csv and summary.json).
"""

# The master algorithms' names (engine.algorithms.ALGORITHMS), here so that the command line can offer them without
# importing the engine's numerical modules.
ALGORITHM_NAMES = ("gauss-seidel", "jacobi")
