"""Measurements of the numerics, each behind a CLI command: ``bench`` (performance),
``convergence`` (work-precision: error against wall time per integrator) and ``stability`` (stiff
and extreme cases). They run ``simulation.Simulation`` and draw with ``analysis.plots``.
"""
