"""``EpisodeWriter.write_step`` alone, per frame: made-up frames at detail ``agents``
(P6-E3, 176 lanes, 401 frames an episode) into a ``LogWriter`` on a ``BytesIO``, 15
episodes; the best and the median over episodes of microseconds a call. Run it with two
commits' code (``PYTHONPATH``) in alternation to see what a change to the writer's
per-frame path costs (session 21: the interrupt sections).

    PYTHONPATH=SRC .venv/bin/python benchmarks/write_step_cost.py
"""

from __future__ import annotations

import io
import statistics
import time

import recorders
from pepcrl_tools.testing.frames import summarize, synthetic_frames
from recorders import LogWriter

NET = b'<net version="1.20"><location netOffset="0,0"/></net>\n'


def main() -> None:
    frames = list(
        synthetic_frames(n_pursuers=6, n_evaders=3, n_lanes=176, steps=400, n_background=None,
                         seed=0)
    )  # fmt: skip
    meta = {
        "run_id": "b", "episode_id": 0, "seed": 0, "map_name": "m",
        "map_sha256": recorders.map_sha256(NET), "scenario": "P6-E3", "algo": "greedy",
        "kind": "eval", "sim_config": {"max_steps": 800, "detail": "agents"},
    }  # fmt: skip
    res = []
    for _ in range(15):
        w = LogWriter(io.BytesIO(), net_xml=NET)
        ep = w.begin_episode(meta)
        t = time.perf_counter()
        for f in frames:
            ep.write_step(f)
        res.append((time.perf_counter() - t) / len(frames) * 1e6)
        ep.end(summarize(frames))
        w.close()
    print(f"write_step {min(res):.2f} us best, {statistics.median(res):.2f} median of 15 "
          f"episodes of {len(frames)} frames ({recorders.__file__})")  # fmt: skip


if __name__ == "__main__":
    main()
