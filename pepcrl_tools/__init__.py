"""pepcrl-tools: PEPCRL-MVP, its ablations and baselines on SUMO, recorded to MCAP.

The layers, top to bottom (ARCHITECTURE.md; checked by tests/test_layers.py):

* :mod:`pepcrl_tools.cli` and :mod:`pepcrl_tools.bench`: the command line;
* :mod:`pepcrl_tools.testing`: made-up data for tests and benchmarks only;
* :mod:`pepcrl_tools.recording`: a run's set-up, training and checkpoint evaluation;
* :mod:`pepcrl_tools.offline` and :mod:`analysis`: learning from logs, metrics and views;
* :mod:`pepcrl_tools.agents` and :mod:`pepcrl_tools.runner`: policies and learners,
  and the episode loop with its worker processes;
* :mod:`recorders` (the log format) and :mod:`maps` (the standard networks);
* :mod:`pepcrl_tools.policy` and :mod:`pepcrl_tools.procs`: the policy protocol and
  worker-process plumbing;
* :mod:`pepcrl_tools.sim` (the world, the only libsumo user) and
  :mod:`pepcrl_tools.errors`.

A module imports only from layers below its own.
"""

__version__ = "0.1.0"
