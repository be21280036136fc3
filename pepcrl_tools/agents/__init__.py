"""Policies and learners: PEPCRL-MVP (torch) and the non-learning heuristics (no torch).

Importing this package imports no torch. PEPCRL-MVP's modules:

* ``config``: CognitionConfig, DQNConfig, PNConfig, TrainConfig (frozen, Table II defaults)
* ``priorities``: eq. 8, 9, 10, β annealing and Δr as pure numpy functions
* ``encoding``: MapEncoding (RT, lane codes C_l, lane lengths, the route table) and loc
  vectors, the route features and road distances
* ``networks``: CognitionNet (F, W_g), StackedQNet (N DQNs in one call), soft update
* ``buffer``: GlobalBuffer G, EpisodeArrays, EpisodeBuilder
* ``pn``: PrioritizationNet
* ``pepcrl``: PEPCRLLearner (Algorithm 1); ``pepcrl_policy`` PEPCRLPolicy (act),
  ``pepcrl_records`` the update and PN records, ``pepcrl_build`` LearnerSpec, the seeded
  networks and load_policy (all re-exported by ``pepcrl``)
* ``baseline`` (with ``baseline_buffer``, ``baseline_policy``) and one module per
  baseline (``dqn``, ``ddpg``, ``maddpg``, ``td3_dmap``, ``ppo``, ``t3omvp``; T3OMVP's
  transformer as plain tensors, for its decisions and its gradient steps, in
  ``t3omvp_frozen``), found through ``registry``
* ``heuristics``: random and the greedy interceptor; ``rollouts``: the training
  loop's worker pool
* ``train``: train (Algorithm 2), Algorithm2, run_episode, evaluate, recorder hooks
* ``offline``: replay of a logged run's update schedule
* ``checkpoint``: the deterministic checkpoint file format
* (the SUMO-free CountingFakeWorld for tests lives in ``pepcrl_tools.testing.fake_world``)

It may import the layers below it (ARCHITECTURE.md): ``recorders`` and ``maps`` (it uses
neither today), ``pepcrl_tools.policy``, ``procs`` and ``sim``; never ``runner``,
``analysis``, ``offline``, ``recording`` or the CLI.

Per-step inference on small networks is fastest single-threaded:
``torch.set_num_threads(1)`` (``train`` does this for its run).
"""
