"""The pursuit world. The only package that imports libsumo; it imports nothing else of ours."""

from pepcrl_tools.sim.config import ConfigError, Scenario, SimConfig
from pepcrl_tools.sim.network import NetworkError, RoadNetwork
from pepcrl_tools.sim.types import Capture, EpisodeSummary, StepFrame

__all__ = [
    "Capture",
    "ConfigError",
    "EpisodeSummary",
    "NetworkError",
    "RoadNetwork",
    "Scenario",
    "SimConfig",
    "StepFrame",
]
