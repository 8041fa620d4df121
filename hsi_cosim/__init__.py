"""hsi-cosim: FMI co-simulation of bilateral human-swarm interaction (Liu).

Layers, each importing only those before it (tests/test_layers.py keeps it so):

- ``errors``: the two error types (bad input, failed run);
- ``engine``: FMU instances, the master algorithm, observers, result files;
- ``scenario``: scenario files, overrides, SSP import and SSP/OSP export;
- ``paper``: the paper's system read from a scenario, its metrics, figures,
  storage functional and monolithic reference;
- ``studies``: a run with its files, convergence studies, sweeps, the
  linearized loop, live runs and the device emulator;
- ``info`` (FMU interface tables) and ``cli`` (the hsi-cosim command) on top.

The model library (``components``) and the FMU builder (``fmu_build``) sit
beside this package; ``components`` imports neither.
"""

__version__ = "0.1.0"
