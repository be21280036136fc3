"""Policies and learners: PEPCRL-MVP (torch) and the non-learning heuristics (no torch).

Importing this package imports no torch. PEPCRL-MVP's modules:

* ``config``: CognitionConfig, DQNConfig, PNConfig, TrainConfig (frozen, Table II defaults)
* ``priorities``: eq. 8, 9, 10, β annealing and Δr as pure numpy functions
* ``encoding``: MapEncoding (RT, lane codes C_l, lane lengths) and loc vectors
* ``networks``: CognitionNet (F, W_g), StackedQNet (N DQNs in one call), soft update
* ``buffer``: GlobalBuffer G, EpisodeArrays, EpisodeBuilder
* ``pn``: PrioritizationNet
* ``pepcrl``: PEPCRLPolicy (act), PEPCRLLearner (Algorithm 1), records, load_policy
* ``train``: train (Algorithm 2), Algorithm2, run_episode, evaluate, recorder hooks
* ``offline``: replay of a logged run's update schedule
* ``checkpoint``: the deterministic checkpoint file format
* (the SUMO-free CountingFakeWorld for tests lives in ``pepcrl_tools.testing.fake_world``)

Per-step inference on small networks is fastest single-threaded:
``torch.set_num_threads(1)`` (``train`` does this for its run).
"""
