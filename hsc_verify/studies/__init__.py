"""The studies: every Monte Carlo and parameter study, run and returned as data.

Between :mod:`hsc_verify.adapt` and :mod:`hsc_verify.reports`: a study takes a
configuration and its settings, runs its closed loops through the parallel
executor (:mod:`hsc_verify.util.parallel`) and returns typed results or a
labelled :class:`xarray.Dataset`; turning them into Markdown, JSON and figures
is the reports' part.

- :mod:`~hsc_verify.studies.conflict_forms` and :mod:`~hsc_verify.studies.conflicts`:
  the conflict study of conflicts.md (the forms as data tables; the runs);
- :mod:`~hsc_verify.studies.friction`: the friction study of nonlinear_game.md;
- :mod:`~hsc_verify.studies.evaluation`: the DDPG evaluation runs (Figs 9, 10);
- :mod:`~hsc_verify.studies.estimation`: the estimation Monte Carlo runs;
- :mod:`~hsc_verify.studies.benchmark`: the solver timings;
- :mod:`~hsc_verify.studies.plant_model`: the cross-check's numerical
  comparisons of the plant model.
"""
