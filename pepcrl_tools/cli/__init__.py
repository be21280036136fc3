"""The typer command line: one sub-app or command per verb."""
