"""Does the writer's thread pay at detail ``full``? (issue 17, line 2.)

Plays the same seeded greedy episodes (grid3x3 P6-E3) four ways in alternating order:
unrecorded at detail ``agents`` (the baseline), unrecorded at ``full`` (what observing
for the log costs), and recorded at ``full`` with chunks that fill mid-episode closed on
the MCAP writer's thread or on the stepping thread (``McapWriter(background=False)``).
Prints, for each of the last three, the median over episodes of its time against the
baseline's on the same seed, and the quartiles.

    .venv/bin/python benchmarks/writer_thread_ab.py [EPISODES]
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import maps
import recorders.mcap_writer as mw
from pepcrl_tools.agents.heuristics import make_heuristic
from pepcrl_tools.runner import run_episode
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld
from recorders import RunWriter, map_sha256, stepcodec


def _writer(folder: Path, xml: bytes, background: bool) -> RunWriter:
    init = mw.McapWriter.__init__

    def chosen(self: mw.McapWriter, *a: Any, **k: Any) -> None:
        k["background"] = background
        init(self, *a, **k)

    mw.McapWriter.__init__ = chosen  # type: ignore[method-assign]
    try:
        w = RunWriter(folder, manifest={}, net_xml=xml)
        w._current()  # (its first file, and so its MCAP writer, made now)
    finally:
        mw.McapWriter.__init__ = init  # type: ignore[method-assign]
    return w


def main() -> None:
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    net_file, n_bg, name = maps.resolve("grid3x3")
    xml = Path(net_file).read_bytes()
    net = RoadNetwork.from_bytes(xml, name=net_file)
    sc = Scenario.parse("P6-E3")
    full = PursuitWorld(net, sc, SimConfig(max_steps=800, detail="full"), n_background=n_bg)
    agents = PursuitWorld(net, sc, SimConfig(max_steps=800, detail="agents"), n_background=n_bg)
    policy = make_heuristic("greedy", net, sc, 0)
    stepcodec.library()
    run_episode(full, policy, 0)
    run_episode(agents, policy, 0)
    kinds = ("full, unrecorded", "full, recorded, writer's thread", "full, recorded, one thread")
    rel: dict[str, list[float]] = {k: [] for k in kinds}
    with tempfile.TemporaryDirectory() as tmp:
        writers = {True: _writer(Path(tmp) / "a", xml, True),
                   False: _writer(Path(tmp) / "b", xml, False)}  # fmt: skip
        for s in range(episodes):
            order = ["agents", *kinds]
            if s % 2:
                order.reverse()
            took = {}
            for kind in order:
                t = time.perf_counter()
                if kind == "agents":
                    run_episode(agents, policy, s)
                elif kind == kinds[0]:
                    run_episode(full, policy, s)
                else:
                    ep = writers[kind == kinds[1]].begin_episode({
                        "run_id": "ab", "episode_id": s, "seed": s, "map_name": name,
                        "map_sha256": map_sha256(xml), "scenario": sc, "algo": "greedy",
                        "kind": "eval", "sim_config": full.config,
                    })  # fmt: skip
                    ep.end(run_episode(full, policy, s, sink=ep))
                took[kind] = time.perf_counter() - t
            for kind in kinds:
                rel[kind].append((took[kind] / took["agents"] - 1) * 100)
        for w in writers.values():
            w.close()
    full.close()
    agents.close()
    print(f"grid3x3 P6-E3 greedy, {episodes} episodes, against the same episode unrecorded "
          f"at detail agents:")  # fmt: skip
    for kind, v in rel.items():
        q = statistics.quantiles(v, n=4)
        print(f"  {kind:34s} median {statistics.median(v):+6.2f} %  "
              f"(quartiles {q[0]:+.2f} to {q[2]:+.2f})")  # fmt: skip


if __name__ == "__main__":
    main()
