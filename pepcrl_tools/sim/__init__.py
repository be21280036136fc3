"""The pursuit world. The only package that imports libsumo; it imports nothing else of ours.

* :mod:`~pepcrl_tools.sim.config`: SimConfig and Scenario (frozen configs);
* :mod:`~pepcrl_tools.sim.types`: StepFrame, EpisodeSummary, Capture;
* :mod:`~pepcrl_tools.sim.network`: RoadNetwork (lanes, RT, lane codes, turn table,
  shortest paths, start junctions), read by :mod:`~pepcrl_tools.sim.netxml`;
* :mod:`~pepcrl_tools.sim.world`: PursuitWorld on libsumo;
  :mod:`~pepcrl_tools.sim.env`: its PettingZoo ParallelEnv face;
* :mod:`~pepcrl_tools.sim.capture`, :mod:`~pepcrl_tools.sim.reward`,
  :mod:`~pepcrl_tools.sim.targets`: capture rules, eq. 14, the nearest-target rule;
* :mod:`~pepcrl_tools.sim.sumo_log`: SUMO's warnings per run.

The bottom layer: imports numpy, libsumo and sumolib, never torch.
"""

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
