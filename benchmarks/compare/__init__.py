"""
The thesis's comparisons as one command: PO²PE against POIS, the thesis's TRPO and the modern peers (sb3-contrib
TRPO with modern settings, SB3 PPO, ARS), on the package's tasks, with the settings of ``zoo_hyperparams/`` and Ray to run
the grid of algorithm × task × setting × seed.

::

    python -m benchmarks.compare run fig5.1 --budget short --out runs/fig5.1
    python -m benchmarks.compare report runs/fig5.1 --publish

Modules: :mod:`~benchmarks.compare.zoo_settings` (the zoo files, read the zoo's way),
:mod:`~benchmarks.compare.algorithms` (how each algorithm is built from them), :mod:`~benchmarks.compare.studies`
(named studies, budget presets, the run specifications), :mod:`~benchmarks.compare.training` (one run),
:mod:`~benchmarks.compare.execution` (Ray), :mod:`~benchmarks.compare.results` (tidy tables on disk),
:mod:`~benchmarks.compare.original_logs` (the authors' stored logs), :mod:`~benchmarks.compare.statistics`
(bootstrap intervals, IQM, steps to a threshold), :mod:`~benchmarks.compare.report` (figures, tables,
``benchmarks/RESULTS.md``) and :mod:`~benchmarks.compare.cost` (what studies cost, here and on K cores).
See ``docs/compare.md``.
"""
