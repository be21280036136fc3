"""Benchmarks behind `pepcrl-tools bench ...`: each prints figures, none asserts timings.

Part of the CLI layer: a bench module is a typer command that may import any layer
below, the CLI's ``common`` and the made-up data of :mod:`pepcrl_tools.testing`; no
bench module imports a CLI command module.
"""
