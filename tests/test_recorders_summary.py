"""Episode summary fields of schema 1.2: jams, collisions, SUMO warnings (and older files)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from test_recorders import NET, episode, meta

from recorders import RunWriter, open_run
from recorders.schema import MESSAGES, SCHEMA_VERSION

NEW_FIELDS = (
    "pursuer_still_steps",
    "evader_still_steps",
    "collisions",
    "agent_collisions",
    "background_unjams",
    "sumo_warnings",
)


def _record(run_dir: Path, **summary_fields) -> None:
    frames, extras, summary = episode(3, steps=20)
    summary = dataclasses.replace(summary, **summary_fields)
    with RunWriter(run_dir, manifest={"run_id": "run-a"}, net_xml=NET, wall_times=False) as w:
        ep = w.begin_episode(meta(0))
        for f, x in zip(frames, extras, strict=True):
            ep.write_step(f, **x)
        ep.end(summary)


def test_jam_fields_round_trip(tmp_path: Path) -> None:
    assert SCHEMA_VERSION == "1.2"
    _record(
        tmp_path / "run",
        pursuer_still_steps=np.array([0, 3, 7, 1, 0, 12], np.int32),
        evader_still_steps=np.array([5, 0, 2], np.int32),
        collisions=4,
        agent_collisions=1,
        background_unjams=9,
        sumo_warnings=17,
    )
    (e,) = open_run(tmp_path / "run").episodes
    assert e.pursuer_still_steps.tolist() == [0, 3, 7, 1, 0, 12]
    assert e.evader_still_steps.tolist() == [5, 0, 2]
    assert (e.collisions, e.agent_collisions, e.background_unjams, e.sumo_warnings) == (4, 1, 9, 17)


def test_files_without_the_fields_read_them_as_zero(tmp_path: Path) -> None:
    """A 1.1 writer never wrote these fields. In protobuf a field at its default is not on
    the wire, so a summary whose new fields are 0 or empty has exactly the bytes a 1.1
    writer wrote; the reader gives zeros of the right length (N and M)."""
    summary = MESSAGES["EpisodeSummary"]
    old_bytes = summary(episode_id=0, steps=20, success=True, teleports=2).SerializeToString()
    zeros = {k: [] if k.endswith("_steps") else 0 for k in NEW_FIELDS}
    new = summary(episode_id=0, steps=20, success=True, teleports=2, **zeros)
    assert new.SerializeToString() == old_bytes
    _record(tmp_path / "run")  # the default summary: no jam fields set
    (e,) = open_run(tmp_path / "run").episodes
    assert e.pursuer_still_steps.tolist() == [0] * 6 and e.evader_still_steps.tolist() == [0] * 3
    assert (e.collisions, e.agent_collisions, e.background_unjams, e.sumo_warnings) == (0, 0, 0, 0)
    assert MESSAGES["EpisodeSummary"].FromString(old_bytes).collisions == 0


def test_inspect_counts_the_sumo_warnings_kept_in_a_run(tmp_path: Path) -> None:
    import json

    from typer.testing import CliRunner

    from pepcrl_tools.cli.main import app

    run = tmp_path / "run"
    _record(run, sumo_warnings=2)
    logs = run / "sumo-warnings"
    logs.mkdir()
    (logs / "seed-1.log").write_text(
        "Warning: Teleporting vehicle 'bg3'; waited too long (jam), lane='a_0', time=9.00.\n"
        "Warning: Vehicle 'bg3' ends teleporting on edge 'b', time=10.00.\n"
    )
    (logs / "seed-2.log").write_text("Warning: Vehicle 'p0' performs emergency braking.\n")
    res = CliRunner().invoke(app, ["inspect", str(run), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["sumo_warnings"]["warnings"] == 3 and info["sumo_warnings"]["files"] == 2
    assert info["episodes"][0]["sumo_warnings"] == 2
    res = CliRunner().invoke(app, ["inspect", str(run)])
    assert "SUMO warnings: 3 in 2 episode log(s)" in " ".join(res.output.split())
