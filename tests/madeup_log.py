"""A made-up map and episode meta for writer tests that need no SUMO."""

from __future__ import annotations

import recorders

NET = b'<net version="1.20"><location netOffset="0,0"/></net>\n'


def meta(episode_id: int, run_id: str = "made-up") -> dict[str, object]:
    """Episode meta on :data:`NET`: P4-E2 greedy evaluation, seed = episode id."""
    return {
        "run_id": run_id, "episode_id": episode_id, "seed": episode_id,
        "map_name": "made-up", "map_sha256": recorders.map_sha256(NET), "scenario": "P4-E2",
        "algo": "greedy", "kind": "eval", "sim_config": {"max_steps": 800, "detail": "full"},
    }  # fmt: skip
