"""Model library of hsi-cosim: the blocks of Fig. 2 of Liu's paper in plain numpy.

Nothing here imports FMI code. The FMU sources in ``components.fmus`` wrap these
functions; the monolithic reference and the tests call them directly.

Equation numbers refer to Y.-C. Liu, "Task-Space Control of Bilateral
Human-Swarm Interaction with Constant Time Delay"; the master arm's dynamics,
which the paper omits, follow ``shared/design/model_equations.md``.
"""
