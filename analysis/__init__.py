"""Polars metrics, reports and plots over recorded runs (paper Table III, Fig. 4-6).

Logs are read only through ``recorders``' reader.

* :mod:`analysis.metrics`: one function per Table III metric, each returning a
  LazyFrame (``average_reward`` AR, ``reward_std`` SDR, ``average_steps`` ATS,
  ``steps_std`` SDTS, ``success_rate`` SR) and ``metric_table`` for all five.
* :mod:`analysis.stats`: the 95 % interval methods (t, chi-square, Wilson).
* :mod:`analysis.load`: the lazy episode table with its Parquet cache.
* :mod:`analysis.paper`: the paper's Table III (``data/table3.csv``) and name mapping.
* :mod:`analysis.output`: rich table, Markdown, CSV, Parquet.
* :mod:`analysis.plots`: Fig. 4 training curves, Fig. 5 PN loss, Fig. 6 case study,
  congestion avoidance.
* :mod:`analysis.report`: what ``pepcrl-tools report`` runs.
* :mod:`analysis.rerun_view`, :mod:`analysis.rerun_arrow`: the Rerun view of episodes.
* :mod:`analysis.paired`: paired comparisons of runs on the same seeds.

Made-up runs for tests and ``bench report`` are in :mod:`pepcrl_tools.testing.runs`.

May import ``recorders`` (logs only through its reader: never MCAP, the schema or the
walker itself), ``pepcrl_tools.sim``'s network and types, Polars, matplotlib and Rerun;
never torch, ``pepcrl_tools.agents``, the runner or the CLI.
"""
