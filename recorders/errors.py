"""The one error type of the log package."""

from __future__ import annotations


class LogError(ValueError):
    """A log that cannot be read or written: corrupt, truncated beyond use, from a newer
    schema major, not MCAP, or an output that would overwrite a recorded run.

    The message is one line and names the file; the CLI prints it and exits with code 2.
    """
