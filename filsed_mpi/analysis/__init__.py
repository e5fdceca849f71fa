"""From a sweep directory to the paper's tables, fits, figures and claims (``gather``).

The modules, in pipeline order:

- ``table``: one sweep directory -> ``ResultsTable`` (``results.csv``, ``results.h5``);
- ``measure``: a sweep tree -> rows and lazily read series (``collect``, ``Runs``), and the
  measurements on them (``value_at``, ``turning_time``, ``classify_run``, ``phase_points``);
- ``fits``: power-law fits with an automatic asymptotic window and honest intervals;
- ``phases``: the scene-III outcome of one trajectory and the bisection of ``B*(d)``;
- ``laws``: the paper's power laws (``LAWS``) and claims (``CLAIMS``) as tables, judged;
- ``plots``: figures from plain arrays;
- ``report``: ``exponents.csv``, ``phase_diagram.csv``, ``threshold.csv``, ``figures/``,
  ``report.md`` (``write_report``) and the summary ``gather`` prints (``print_summary``).

Import rule: analysis reads what the other packages wrote. It imports ``store`` (paths of a
sweep directory, run-file readers, atomic writes) and may import ``simulation`` (units,
definitions of observables), besides numpy, scipy, h5py and matplotlib; never ``sweep`` or
``__main__``, which import it. ``fits``, ``phases`` and ``plots`` are pure functions of arrays
(no files, no package imports).
"""
