"""Made-up data for tests and benchmarks: nothing here is part of the tool's results.

Every generator in the project lives here, so no production package carries test data:

* :mod:`pepcrl_tools.testing.frames`: random but plausible ``StepFrame`` episodes with
  the real shapes and dtypes (recorder tests, ``bench record --synthetic``).
* :mod:`pepcrl_tools.testing.runs`: whole run folders of made-up episodes in the real
  log format, written through ``recorders``' writer (report tests, ``bench report``).
* :mod:`pepcrl_tools.testing.rerun_episode`: an episode shaped like the reader's
  ``EpisodeData`` on a real road network (Rerun view tests).
* :mod:`pepcrl_tools.testing.fake_world`: ``CountingFakeWorld``, a SUMO-free world that
  speaks the world protocol and counts its resets and steps (agent tests, ``bench decide``).

May import ``pepcrl_tools.sim`` (types, configs, the network parser) and ``recorders``;
nothing below this package imports it, and nothing here imports SUMO or torch.
"""
