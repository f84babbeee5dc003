"""Across runs: what the report of several runs or a campaign needs, one module per concept.

- ``stats``: fits (one curve, every row of a matrix), bootstrap resampling of seeds or runs,
  percentile intervals, the t-widened interval of a2 and its call, Student's t quantile.
- ``formatting``: the numbers and polynomials of the reports' text, as the paper writes them.
- ``costs``: the compact cost file of every run (cost.json): symreg's Fig. 7 table, the
  shaping table of a Pareto-GA run, environments per genome; making, checking, writing and
  reading it; loading Fig. 7's cost sources.
- ``epochs``: the per-epoch rows of a Pareto-GA run (cost.json's ``epochs``) from its events:
  evaluations, genomes, steps and environments per variant, the front's level at each epoch's
  end (replayed from the events).
- ``sources``: the runs a report covers: the done runs of one or more campaign directories,
  or run directories.
- ``generations``: Fig. 7 of symbolic regression: pairing runs, curves per depth across seeds,
  its text and figure (``write_fig7``).
- ``shaping``: Table II / Fig. 5 per task and Fig. 6 over tasks: grouping runs into tasks,
  curves, text, figures, the report of campaigns or of run directories.
- ``cost_model``: the cost model C(K) = sum_k E_k m_k t_k: per-run slopes of m_k and their t
  interval, the per-k table, Kaplan-Meier medians of the cost to conquer k (censored at each
  run's end), C(K) from the rows against the measured cost; ``cost_report`` writes it as
  cost_model.json, the report's "Cost model" section and its figure.
"""
