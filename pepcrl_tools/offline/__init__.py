"""Offline learning from logs, with no simulator (``pepcrl-tools retrain``).

* :mod:`~pepcrl_tools.offline.logs`: G's entries rebuilt from recorded frames, streamed;
* :mod:`~pepcrl_tools.offline.replay`: re-execute a logged online run's update schedule
  and check every logged checkpoint hash (or name the first divergence);
* :mod:`~pepcrl_tools.offline.pn_fit`: the offline PN trainer on logged
  (experience, agent parameters, Δr) triples, with held-out MSE against mean Δr;
* :mod:`~pepcrl_tools.offline.dqn`: N DQN agents trained on logged transitions with
  PN-prioritized or uniform sampling, checkpointed like an online run.

May import ``pepcrl_tools.agents``, ``recorders`` (logs only through its reader) and
``pepcrl_tools.sim``'s types; never the CLI, ``recording`` or ``analysis``.
"""
