"""pepcrl-tools: PEPCRL-MVP, its ablations and baselines on SUMO, recorded to MCAP."""

__version__ = "0.1.0"
