"""The error every layer below the CLI raises for bad input from the user.

The CLI (:mod:`pepcrl_tools.cli.common`) reports a :class:`UserError` as one line on
stderr with exit code 2 and no traceback. It lives here, not in the CLI, so that a
run's set-up and training (:mod:`pepcrl_tools.recording`) can refuse bad input without
importing the CLI. Imports nothing.
"""

from __future__ import annotations


class UserError(Exception):
    """Bad input from the user: reported as one line, exit code 2, no traceback."""


__all__ = ["UserError"]
