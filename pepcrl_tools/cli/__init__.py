"""The typer command line: one sub-app or command per verb.

Each command module parses its options and calls down (``recording``, ``runner``,
``offline``, ``analysis``, ``recorders``, ``maps``); none imports another command
module. Shared here: :mod:`~pepcrl_tools.cli.common` (one-line errors, exit code 2,
the rich console) and :mod:`~pepcrl_tools.cli.main` (the app, importing each verb by
name when it runs). The top layer: anything below may be imported, nothing imports it
but :mod:`pepcrl_tools.bench` (for ``common``).
"""
