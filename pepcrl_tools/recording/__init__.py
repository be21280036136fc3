"""A run's set-up and the work of one recorded run, below the CLI.

* :mod:`pepcrl_tools.recording.setup`: :class:`RecordSetup` (the map, scenario, world
  rules and seed every recording of one run shares) and :func:`build_setup`, which makes
  one from options for every caller (``record``, ``bench train``).
* :mod:`pepcrl_tools.recording.configs`: the training configs of ``record --epochs`` (its
  defaults where they depart from Table II) and ``--set SECTION.FIELD=VALUE`` overrides.
* :mod:`pepcrl_tools.recording.training`: one online training run recorded to MCAP
  (:func:`record_training`) and the recorder that binds the training loop's hooks to a
  ``RunWriter``.
* :mod:`pepcrl_tools.recording.resume`: ``--resume``: find, check and continue the last
  complete epoch, setting aside (never deleting) what came after it.
* :mod:`pepcrl_tools.recording.checkpoints`: which checkpoint set ``--checkpoint`` names,
  whether it is complete, and a policy factory that loads it in each worker.

May import ``pepcrl_tools.sim``, ``pepcrl_tools.agents``, ``pepcrl_tools.runner``,
``pepcrl_tools.errors``, ``recorders`` and ``maps``; never ``pepcrl_tools.cli`` (the CLI
parses options and calls down into this package). Code here prints nothing: messages
for the user go through a ``say`` callback the CLI hands in, or to ``logging``.

The names of a training run folder's parts are below.
"""

from __future__ import annotations

CHECKPOINTS = "checkpoints"
"""RUN/checkpoints/epoch_K/: one checkpoint set per epoch."""
RESUME = "resume"
"""RUN/resume/epoch_K.pt: the learner's whole state after epoch K (the latest two)."""
SUPERSEDED = "superseded"
"""RUN/superseded/: log files of unfinished epochs that a --resume set aside."""
