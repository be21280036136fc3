"""Starting SUMO for a world: the binary, the command line, the agents' vehicle type.

Split out of :mod:`pepcrl_tools.sim.world`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import libsumo

from pepcrl_tools.sim.config import SimConfig

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

AGENT_TYPE = "pursuit_agent"
"""The vehicle type of pursuers and evaders (a copy of SUMO's default, Table I's values)."""


def sumo_binary() -> str:
    """Path of the ``sumo`` binary shipped in the eclipse-sumo wheel (used only as argv[0])."""
    try:
        import sumo  # the eclipse-sumo wheel's package

        return str(sumo.SUMO_HOME) + "/bin/sumo"
    except (ImportError, AttributeError):
        return "sumo"


def sumo_args(w: PursuitWorld, sumo_seed: int) -> list[str]:
    c = w.config
    if w._warnings_file is not None:
        quiet = ["--error-log", str(w._warnings_file)]
    else:
        quiet = ["--no-warnings", "true"]
    return [
        "-n",
        str(w.network.path),
        "--step-length",
        str(c.step_length),
        "--seed",
        str(sumo_seed),
        "--no-step-log",
        "true",
        *quiet,
        "--duration-log.disable",
        "true",
        "--xml-validation",
        "never",
        "--time-to-teleport",
        str(c.time_to_teleport),
        "--ignore-route-errors",
        "true",
        "--collision.action",
        "warn",
        "--begin",
        "0",
    ]


def define_agent_type(c: SimConfig) -> None:
    """Define :data:`AGENT_TYPE` in the simulation just loaded."""
    libsumo.vehicletype.copy("DEFAULT_VEHTYPE", AGENT_TYPE)
    libsumo.vehicletype.setMaxSpeed(AGENT_TYPE, c.v_max)
    libsumo.vehicletype.setAccel(AGENT_TYPE, c.accel)
    libsumo.vehicletype.setDecel(AGENT_TYPE, c.decel)
    libsumo.vehicletype.setSpeedDeviation(AGENT_TYPE, 0.0)
    libsumo.vehicletype.setSpeedFactor(AGENT_TYPE, 1.0)
    libsumo.vehicletype.setImperfection(AGENT_TYPE, c.driver_imperfection)
    libsumo.vehicletype.setLength(AGENT_TYPE, c.vehicle_length)
    libsumo.vehicletype.setMinGap(AGENT_TYPE, c.min_gap)
