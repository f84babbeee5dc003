"""Across runs: what the report of several runs or a campaign needs, one module per concept.

- ``stats``: fits (one curve, every row of a matrix), bootstrap resampling of seeds or runs,
  percentile intervals, the t-widened interval of a2 and its call, Student's t quantile.
- ``formatting``: the numbers and polynomials of the reports' text, as the paper writes them.
- ``costs``: the compact cost file of every run (cost.json): symreg's Fig. 7 table, the
  shaping table of a Pareto-GA run, environments per genome; making, checking, writing and
  reading it; loading Fig. 7's cost sources.
- ``sources``: the runs a report covers: a campaign directory's done runs or run directories.
- ``generations``: Fig. 7 of symbolic regression: pairing runs, curves per depth across seeds,
  its text and figure (``write_fig7``).
- ``shaping``: Table II / Fig. 5 per task and Fig. 6 over tasks: grouping runs into tasks,
  curves, text, figures, the report of a campaign or of run directories.
"""
