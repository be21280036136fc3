"""Benchmarks behind `pepcrl-tools bench ...`: each prints figures, none asserts timings."""
