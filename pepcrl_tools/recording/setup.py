"""A run's set-up: what every recording of one run shares, built one way for every caller.

:func:`build_setup` turns ``record``'s world options (map or ``--net``, scenario, seed,
capture rule, detail, background, step limit, start junctions) into a
:class:`RecordSetup`; ``record`` and ``bench train`` build theirs here, and so should
any new caller (a sweep). A setup makes the world (:meth:`RecordSetup.make_world`), the
run folder's manifest and each episode's meta.
"""

from __future__ import annotations

import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pepcrl_tools.sim.config import CaptureRule, Detail, Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

BackgroundRule = Literal["given", "map", "density"]


def resolve_map(map_name: str | None, net: Path | None) -> tuple[Path, int | None, str]:
    """(the .net.xml path, the map's background count or None, the map's name) of a
    standard map name or a user network file."""
    import maps

    if net is not None:
        return maps.resolve(str(net))
    return maps.resolve(map_name or "grid3x3")


@dataclass(frozen=True, kw_only=True)
class RecordSetup:
    """What every recording of one ``record`` call shares: its world and its seed."""

    network: RoadNetwork
    """The parsed road network."""
    map_name: str
    """A standard map's name, or the file name of a user network."""
    net_path: Path
    """The .net.xml file (attached to every log file)."""
    scenario: Scenario
    """P{N}-E{M}."""
    sim: SimConfig
    """The world's rules."""
    n_background: int
    """Background vehicles kept on the map."""
    seed: int
    """The run seed; episode seeds derive from it."""
    warnings_dir: Path | None = None
    """Where the worlds keep SUMO's warnings (RUN/sumo-warnings); None: not kept."""
    background_rule: BackgroundRule = "given"
    """How n_background was chosen: 'given' (--background), 'map' (the recipe's count)
    or 'density' (a user network's default, per lane-km)."""

    def make_world(self) -> PursuitWorld:
        from pepcrl_tools.sim.world import PursuitWorld

        return PursuitWorld(
            self.network,
            self.scenario,
            self.sim,
            n_background=self.n_background,
            warnings_dir=self.warnings_dir,
        )

    def manifest(self, algo: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """The run folder's manifest: configs, seed, versions, map hash, git revision."""
        from pepcrl_tools.runner import git_revision, package_versions

        m: dict[str, Any] = {
            "algo": algo,
            "map_name": self.map_name,
            "net_file": self.net_path.name,
            "map_sha256": self.network.sha256,
            "scenario": self.scenario.name,
            "n_pursuers": self.scenario.n_pursuers,
            "n_evaders": self.scenario.n_evaders,
            "n_background": self.n_background,
            "background_rule": self.background_rule,
            "starts": self.network.start_junctions(
                self.sim.pursuer_start, self.sim.evader_start
            ).to_dict(),
            "seed": self.seed,
            "sim_config": self.sim.to_dict(),
            "versions": {**package_versions(), "python": platform.python_version()},
            "git_revision": git_revision(Path(__file__).resolve().parent),
            "command": sys.argv[1:],
        }
        m.update(extra or {})
        return m

    def episode_meta(self, **fields: Any) -> dict[str, Any]:
        """An episode's meta: this setup's map and scenario plus ``fields``."""
        return {
            "map_name": self.map_name,
            "map_sha256": self.network.sha256,
            "scenario": self.scenario,
            "sim_config": self.sim,
            **fields,
        }




def build_setup(
    *,
    scenario: str | Scenario,
    seed: int,
    map_name: str | None = "grid3x3",
    net: Path | None = None,
    capture: CaptureRule = "swept",
    detail: Detail = "agents",
    background: int | None = None,
    max_steps: int = 800,
    pursuer_start: str | None = None,
    evader_start: str | None = None,
    warnings_dir: Path | None = None,
) -> RecordSetup:
    """The set-up of one run from ``record``'s world options. ``net`` (a .net.xml file)
    replaces ``map_name``. ``background`` None takes the map's own count, or for a user
    network the standard maps' density per lane-km. Bad input (an unknown map, a
    malformed network, a bad scenario) raises the error that names it."""
    import maps

    sc = scenario if isinstance(scenario, Scenario) else Scenario.parse(scenario)
    net_path, map_bg, name = resolve_map(map_name, net)
    network = RoadNetwork.from_file(net_path)
    rule: BackgroundRule = (
        "given" if background is not None else ("map" if map_bg is not None else "density")
    )
    n_bg = background if background is not None else map_bg
    if n_bg is None:
        n_bg = maps.default_background(network)
    sim = SimConfig(
        capture_rule=capture,
        detail=detail,
        max_steps=max_steps,
        n_background=n_bg,
        pursuer_start=pursuer_start,
        evader_start=evader_start,
    )
    return RecordSetup(
        network=network,
        map_name=name,
        net_path=net_path,
        scenario=sc,
        sim=sim,
        n_background=n_bg,
        seed=seed,
        warnings_dir=warnings_dir,
        background_rule=rule,
    )
