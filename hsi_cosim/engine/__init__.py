"""The co-simulation engine: FMU instances, the master algorithm and its observers.

Knows nothing of scenario files, the paper or studies (a test keeps it so).
``fmu`` (an FMU's interface and one instance through FMPy), ``signals`` (the
Signal type and the vector shorthand), ``graph`` (evaluation order from
connections and ModelStructure), ``master`` (the fixed-step algorithms and the
time loop), ``observers`` (sampling, recording, progress), ``results``
(results.csv and summary.json).
"""
