"""``pepcrl-tools inspect PATH [--json]``: what a log file or run folder holds.

Lists the complete episodes (id, kind, algo, steps, success, mean reward), the channels
with message counts and bytes per step, the schema version, and everything the reader
dropped (partial episodes, truncated or corrupt files). A lone file that cannot be read
is a one-line error with exit code 2.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich import box
from rich.table import Table

from pepcrl_tools.cli.common import cli_errors, console
from pepcrl_tools.sim.sumo_log import WARNINGS_DIR, count_warnings


def describe(path: Path) -> dict[str, Any]:
    """The inspection of ``path`` as plain data (what ``--json`` prints)."""
    from recorders import open_run

    run = open_run(path)
    frames = sum(f.step_frames for f in run.files)
    size = sum(f.size for f in run.files)
    channels: dict[str, dict[str, Any]] = {}
    for f in run.files:
        for topic, st in f.channels.items():
            c = channels.setdefault(topic, {"messages": 0, "bytes": 0})
            c["messages"] += st.messages
            c["bytes"] += st.bytes
    for c in channels.values():
        c["bytes_per_step"] = c["bytes"] / frames if frames else None
    episodes = []
    for e in run.episodes:
        denom = e.steps * e.n_pursuers
        episodes.append(
            {
                "file": e.file.name,
                "run_id": e.run_id,
                "episode_id": e.episode_id,
                "kind": e.kind,
                "epoch": e.epoch,
                "algo": e.algo,
                "map_name": e.map_name,
                "scenario": e.scenario,
                "seed": e.seed,
                "steps": e.steps,
                "frames": e.frames,
                "success": e.success,
                "reward_mean": float(np.sum(e.reward_per_agent, dtype=np.float64)) / denom
                if denom
                else None,
                "captures": len(e.captures),
                "teleports": e.teleports,
                "pursuer_still_steps": e.pursuer_still_steps.tolist(),
                "evader_still_steps": e.evader_still_steps.tolist(),
                "collisions": e.collisions,
                "agent_collisions": e.agent_collisions,
                "background_unjams": e.background_unjams,
                "sumo_warnings": e.sumo_warnings,
            }
        )
    run_dir = path if path.is_dir() else path.parent
    warnings, warning_files = count_warnings(run_dir)
    return {
        "path": str(path),
        "policy_outputs": _policy_outputs(run),
        "learner_updates": _learner_updates(run),
        "schema_version": run.schema_version,
        "sumo_warnings": {
            "warnings": warnings,
            "files": warning_files,
            "folder": str(run_dir / WARNINGS_DIR),
        },
        "run_id": run.manifest.get("run_id", run.files[0].run_id if run.files else ""),
        "files": [
            {
                "file": f.path.name,
                "bytes": f.size,
                "complete": f.complete,
                "truncated_at": f.cut_at if not f.complete else None,
                "episodes": len(f.episodes),
                "step_frames": f.step_frames,
                "has_network": f.has_net,
                "damaged": [
                    {
                        "start": d.start,
                        "end": d.end,
                        "what": d.what,
                        "reason": d.reason,
                        "episodes": sorted(set(d.episodes)),
                    }
                    for d in f.damaged
                ],  # fmt: skip
            }
            for f in run.files
        ],
        "episodes": episodes,
        "channels": channels,
        "step_frames": frames,
        "file_bytes": size,
        "file_bytes_per_step": size / frames if frames else None,
        "problems": list(run.problems),
    }


_OUTPUTS = ("q_values", "action_probs", "values", "attention", "feature")


def _policy_outputs(run: Any) -> dict[str, list[int]]:
    """The per-step policy outputs the first episode carries, with their shapes
    (Q-values, a baseline's action probabilities and values, W_g, F)."""
    if not run.episodes:
        return {}
    data = run.load_episode(run.episodes[0])
    out = {}
    for name in _OUTPUTS:
        arr = getattr(data, name, None)
        if arr is not None:
            out[name] = list(arr.shape)
    return out


def _learner_updates(run: Any) -> list[dict[str, Any]]:
    """Per epoch: the learner update records, their mean TD/critic loss, actor loss,
    entropy and any named figures a baseline logged (schema 1.2)."""
    by_epoch: dict[int, list[Any]] = {}
    for u in run.updates():
        by_epoch.setdefault(u.epoch, []).append(u)
    rows = []
    for epoch, ups in sorted(by_epoch.items()):
        names = sorted({k for u in ups for k in u.losses})
        rows.append(
            {
                "epoch": epoch,
                "records": len(ups),
                "dqn_loss": float(np.mean([u.dqn_loss for u in ups])),
                "actor_loss": float(np.mean([u.actor_loss for u in ups])),
                "entropy": float(np.mean([u.entropy for u in ups])),
                "target_loss": float(np.mean([u.target_loss for u in ups])),
                **{k: float(np.mean([u.losses.get(k, np.nan) for u in ups])) for k in names},
            }
        )
    return rows


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _pn(name: str) -> str:
    """A log file in the episode table: the number of ``part-NNNNN.mcap`` (the files
    table above names it in full), so the rows fit 80 columns; other names as they are."""
    stem = name.removesuffix(".mcap")
    return stem[5:] if stem.startswith("part-") and stem[5:].isdigit() else name


@cli_errors
def inspect(
    path: Annotated[Path, typer.Argument(exists=True, help="A run folder or one .mcap log file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON.")] = False,
) -> None:
    """Show a log's episodes, channels, schema version and anything truncated or dropped."""
    info = describe(path)
    if as_json:
        console.out(json.dumps(info, indent=2), highlight=False)
        return
    console.print(
        f"[bold]{info['path']}[/]  schema {info['schema_version'] or '?'}  "
        f"run {info['run_id'] or '?'}  {len(info['files'])} file(s), "
        f"{info['file_bytes']:,} bytes, {info['step_frames']:,} step frames, "
        f"{_fmt(info['file_bytes_per_step'], ',.0f')} bytes/step on disk",
        highlight=False,
    )
    # compact tables: one line per row at 80 columns, file names never cut
    files = Table(title="files", box=box.SIMPLE_HEAD, padding=(0, 1))
    for col in ("file", "bytes", "closed", "episodes", "frames", "net.xml"):
        right = col in ("bytes", "episodes", "frames")
        files.add_column(col, justify="right" if right else "left", no_wrap=col != "closed")
    for f in info["files"]:
        closed = "yes" if f["complete"] else f"[red]no footer, cut at {f['truncated_at']:,}[/]"
        if f["damaged"]:
            closed += f", [red]{len(f['damaged'])} damaged range(s)[/]"
        files.add_row(
            f["file"], f"{f['bytes']:,}", closed, str(f["episodes"]), str(f["step_frames"]),
            "yes" if f["has_network"] else "no",
        )  # fmt: skip
    console.print(files)
    eps = Table(
        title=f"complete episodes ({len(info['episodes'])})",
        box=box.SIMPLE_HEAD,
        padding=(0, 1),
        pad_edge=False,
        collapse_padding=True,  # one space between columns: rows fit 80 columns
    )
    many = len(info["files"]) > 1  # the file column only where there is a choice
    cols = ("file",) * many + (
        "id", "kind", "epoch", "algo", "scenario", "steps", "ok", "reward", "still", "coll."
    )  # fmt: skip
    for col in cols:
        right = col in ("id", "epoch", "steps", "reward", "still", "coll.")
        eps.add_column(col, justify="right" if right else "left", no_wrap=True)
    for e in info["episodes"]:
        agent_steps = e["steps"] * (len(e["pursuer_still_steps"]) + len(e["evader_still_steps"]))
        still = sum(e["pursuer_still_steps"]) + sum(e["evader_still_steps"])
        eps.add_row(
            *(_pn(e["file"]),) * many, str(e["episode_id"]), e["kind"], str(e["epoch"]), e["algo"],
            e["scenario"], str(e["steps"]), "yes" if e["success"] else "no",
            _fmt(e["reward_mean"], ".3f"),
            _fmt(still / agent_steps if agent_steps else None, ".2f"), str(e["collisions"]),
        )  # fmt: skip
    console.print(eps)
    console.print("reward: mean reward per pursuer and step; ok: every evader captured")
    chans = Table(title="channels", box=box.SIMPLE_HEAD, padding=(0, 1))
    for col in ("topic", "messages", "bytes", "bytes/step"):
        chans.add_column(col, justify="left" if col == "topic" else "right", no_wrap=True)
    for topic, c in info["channels"].items():
        chans.add_row(
            topic, f"{c['messages']:,}", f"{c['bytes']:,}", _fmt(c["bytes_per_step"], ",.1f")
        )
    console.print(chans)
    sw = info["sumo_warnings"]
    console.print(
        f"SUMO warnings: {sw['warnings']:,} in {sw['files']} episode log(s) under {sw['folder']}"
        if sw["files"]
        else "SUMO warnings: none kept",
        highlight=False,
        soft_wrap=True,
    )
    if info["policy_outputs"]:
        shapes = ", ".join(f"{k} {tuple(v)}" for k, v in info["policy_outputs"].items())
        console.print(f"per-step policy outputs (episode {info['episodes'][0]['episode_id']}): "
                      f"{shapes}", highlight=False, soft_wrap=True)  # fmt: skip
    if info["learner_updates"]:
        ups = Table(title="learner updates (mean over the epoch's per-agent records)")
        keys = [k for k in info["learner_updates"][0] if k not in ("epoch", "records")]
        keys = [k for k in keys if any(r.get(k) for r in info["learner_updates"])]
        for col in ("epoch", "records", *keys):
            ups.add_column(col.replace("dqn_loss", "TD/critic loss"), justify="right")
        for r in info["learner_updates"]:
            ups.add_row(str(r["epoch"]), str(r["records"]),
                        *(_fmt(r.get(k), ".4g") for k in keys))  # fmt: skip
        console.print(ups)
    if info["problems"]:
        console.print(f"[yellow]dropped or damaged ({len(info['problems'])}):[/]")
        for p in info["problems"]:
            console.print(f"  - {p}", highlight=False, soft_wrap=True)
    else:
        console.print("nothing dropped", highlight=False)
