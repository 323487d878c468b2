"""The studies: every Monte Carlo and parameter study, run through the parallel executor
(:mod:`hsc_verify.util.parallel`) and returned as typed results or labelled data sets
(conflicts, friction, evaluation and estimation runs, the benchmark, the cross-check's
plant-model numerics); :mod:`hsc_verify.reports` turns them into Markdown, JSON and figures.
"""
