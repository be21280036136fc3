"""Policies and learners: PEPCRL-MVP (torch) and the non-learning heuristics (no torch).

Importing this package imports no torch; the torch modules are
``agents.networks``, ``agents.pn``, ``agents.pepcrl`` and ``agents.train``.
"""
