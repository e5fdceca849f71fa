"""Measurements of the numerics and of the physics checks, each behind a command of the one
command table (``__main__.COMMANDS``; no module here parses its own arguments): ``bench``
(performance), ``convergence`` (work-precision: error against wall time per integrator),
``stability`` (stiff and extreme cases), ``thermal`` (equilibrium of the Brownian dynamics
against the exact worm-like chain), ``peclet`` (cost and time-step bias of a noisy sweep, from
the summaries the command reads) and ``cloud-check`` (``cloud_check``: a cloud's settling speed
against the drop theory). They run ``simulation.Simulation`` and draw with ``analysis.plots``.
"""
