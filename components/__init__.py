"""Model library of hsi-cosim, and what every FMU carries.

The whole ``components`` package is bundled into each FMU's resources and hashed
into its build stamp: changing any file here rebuilds every FMU. So it imports
neither ``hsi_cosim`` nor ``fmu_build``: only the standard library, numpy, scipy
and (in ``components.fmus``) pythonfmu.

``phantom_omni`` (the master arm, eqs. (1)-(2)), ``swarm`` (eqs. (3)-(4)),
``tasks`` (task functions (5)-(6), (20)-(24)), ``controllers`` (eqs. (7), (8),
(11), (13)), ``human``, ``delay``, ``network`` (time-varying delay, jitter,
loss), ``integrators``: plain numpy, no FMI; ``kernels`` their per-step math
compiled with numba (``compiled`` loads it, or none: the numpy path);
``device`` the UDP link to a haptic device. The FMU sources in
``components.fmus`` wrap them; the monolithic reference and the tests call them
directly.

Equation numbers refer to Y.-C. Liu, "Task-Space Control of Bilateral
Human-Swarm Interaction with Constant Time Delay"; the master arm's dynamics,
which the paper omits, and the paper's errata are in ``docs/model.md``.
"""
