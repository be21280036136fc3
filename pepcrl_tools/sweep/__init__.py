"""Experiments at scale: a TOML grid of cells (map x scenario x algorithm x seed x capture
rule), each a training run and its evaluation, run by local processes or Ray tasks into
one sweep folder that can be resumed, extended and reported.

* :mod:`~pepcrl_tools.sweep.spec`: the spec file and its cells;
* :mod:`~pepcrl_tools.sweep.cost`: what each cell will cost (``--dry-run``);
* :mod:`~pepcrl_tools.sweep.cell`: one cell as ``record`` child processes, resumed
  with the rules of ``record --resume``;
* :mod:`~pepcrl_tools.sweep.driver`: the sweep folder, its manifest and cell states;
* :mod:`~pepcrl_tools.sweep.executors`: local processes and Ray.
"""

from pepcrl_tools.sweep.spec import Cell, SpecError, SweepSpec, load_spec, parse_spec

__all__ = ["Cell", "SpecError", "SweepSpec", "load_spec", "parse_spec"]
