"""One simulation, in memory: no files, no MPI.

- ``config``: ``SimulationConfig``, every parameter that changes results, validated once.
- ``system``: ``FilamentSystem``, the filament constants and derived units (``tau_c``).
- ``scenes``: the scenes as data (initial beads, filament count; the cloud made per config).
- ``observables``: A, v, v_r, D, tilt, omega, v_x, separations, a cloud's centre and spread, and
  the thermal runs' averages, of a state, sampled in series (``UNITS``, ``THERMAL_UNITS``).
- ``theory``: closed forms and exact bead sums for straight rods at ``t = 0``.
- ``integrators/``: one interface (``Integrator``) for the implicit overdamped scheme (BDF1/BDF2,
  dense or Krylov saddle point), the Brownian scheme, the paper's inertial scheme and explicit
  overdamped stepping.
- ``solver``: ``Simulation``, the time loop: proceed, macro steps, samples and the checkpoint
  state; ``record()`` hands out what the run gives.
- ``record``: ``RunRecord`` (frozen: config, units, ``RunReport``, series, errors, frames, final
  positions and velocities, thermal summary, extras such as a cloud's isolated-filament speed),
  the one thing every reader of a run reads (``store.runfile``, ``api``).
- ``trajectory``: the bead positions kept at the samples; ``randomness``: the seeded
  generators; ``statistics``: standard errors of time averages; ``fields``: identity defaults.
- ``stepping``: the loop's collaborators: ``StepController`` (step sizes and acceptance),
  ``RichardsonShadow`` (the error estimate) and the contact checks.

Modules here import the standard library, numpy, scipy, numba and ``model/`` only: nothing of
``store/``, ``sweep/``, ``analysis/`` or ``tools/``.
"""
