"""Polars metrics, reports and plots over recorded runs (paper Table III, Fig. 4-6).

Logs are read only through ``recorders``' reader; see :mod:`analysis.load`.
"""
