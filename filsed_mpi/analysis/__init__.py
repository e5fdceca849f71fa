"""From a sweep directory to the paper's tables, fits, figures and claims (``gather``).

The modules, in pipeline order:

- ``table``: one sweep directory -> ``ResultsTable`` (``results.csv``, ``results.h5``);
- ``measure``: a sweep tree -> rows and lazily read series (``collect``, ``Runs``), and the
  measurements on them (``value_at``, ``turning_time``, ``classify_run``, ``phase_points``);
- ``fits``: power-law fits with an automatic asymptotic window and honest intervals;
  ``deviation``: a pair's deviation from the isolated filament and its power law;
- ``phases``: the scene-III outcome of one trajectory; ``bracket``: the bisection of ``B*(d)``
  (re-exported by ``phases``);
- ``laws``: the paper's power laws (``LAWS``) as a table, fitted and judged; ``claims``: the
  paper's claims (``CLAIMS``) as a table, judged on the evidence;
- ``ensembles``: seed ensembles' statistics (intervals, fractions, outcome probabilities,
  ``TABLE_UNITS``); ``ensemble_figures``: their figures;
- ``clouds``: clouds against the drop theory (the isolated speed is the run's, not computed here);
- ``frames``: a run file's frames for figures and movies; ``movie``: the movie command;
- ``plots``: figures from plain arrays (every file through ``store.atomic``);
- ``report``: ``exponents.csv``, ``phase_diagram.csv``, ``threshold.csv``, ``report.md``
  (``write_report``) and the summary ``gather`` prints (``print_summary``);
  ``report_figures``: the report's ``figures/``.

Import rule: analysis reads what the other packages wrote. It imports ``store`` (paths of a
sweep directory, run-file readers, atomic writes) and may import ``simulation`` (units,
definitions of observables), besides numpy, scipy, h5py and matplotlib; never ``sweep`` or
``__main__``, which import it, and nothing that integrates or solves (``simulation.integrators``,
``simulation.solver``, ``model.velocity``, ``model.krylov``; ``tests/test_house_record.py``).
``fits``, ``deviation``, ``phases`` and ``bracket`` are pure functions of arrays (no files, no
package imports); ``plots`` writes its figures through ``store.atomic``.
"""
