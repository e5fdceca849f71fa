"""One simulation, in memory: no files, no MPI.

- ``config``: ``SimulationConfig``, every parameter that changes results, validated once.
- ``system``: ``FilamentSystem``, the filament constants and derived units (``tau_c``).
- ``scenes``: the scenes as data (initial beads, filament count).
- ``observables``: A, v, v_r, D, tilt, omega, v_x and separations of a state, sampled in series.
- ``theory``: closed forms and exact bead sums for straight rods at ``t = 0``.
- ``integrators/``: one interface (``Integrator``) for the implicit overdamped scheme (BDF1/BDF2),
  the paper's inertial scheme and explicit overdamped stepping.
- ``solver``: ``Simulation``, the time loop: proceed, macro steps, samples, the run report and
  the checkpoint state.
- ``stepping``: the loop's collaborators: ``StepController`` (step sizes and acceptance),
  ``RichardsonShadow`` (the error estimate) and the contact checks.

Modules here import the standard library, numpy, scipy, numba and ``model/`` only: nothing of
``store/``, ``sweep/``, ``analysis/`` or ``tools/``.
"""
