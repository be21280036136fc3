"""The report: Table III metrics from recorded runs, the paper beside them, and plots.

Which episodes: ``kind`` picks the recorded kind, ``'eval'`` by default (the
evaluation batches a trained policy is judged on). A run recorded with only
``test`` (periodic tests during training) or ``train`` episodes has no ``eval``
rows: the report then stops with a one-line reason that lists the kinds it did find,
and ``kind='test'`` (CLI ``--kind test``) reports those instead. Training curves
(Fig. 4) always use the ``test`` episodes that carry an epoch, or the ``train``
ones where a run has no tests.

Rows are keyed by what makes results comparable, not by file names: besides algorithm
and scenario, the map's *content* (its sha256; where two different networks share a
name, the row shows ``name [hash8]``), the background count, the capture rule and any
other SimConfig field that differs between the reported episodes. The ``setting``
column spells the key out (``bg 300, swept`` plus ``field=value`` for each differing
field), and :attr:`Report.notes` names the fields that differ.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import polars as pl

from analysis import plots
from analysis.load import Loaded, load_episodes
from analysis.metrics import GROUP, learning_windows, metric_table, overlapping_windows
from analysis.paper import with_paper
from pepcrl_tools.sim.network import RoadNetwork
from recorders import LogError, open_run

log = logging.getLogger(__name__)

Kind = Literal["eval", "test", "train"]


class NoEpisodes(ValueError):
    """None of the runs holds a complete episode of the requested kind."""


@dataclass
class Report:
    table: pl.DataFrame
    """Long metric table (see :mod:`analysis.metrics`), with ``paper`` if asked."""
    loaded: Loaded
    kind: Kind
    plots: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    """Printed before the table (e.g. learning windows that overlap)."""


def build(
    paths: Sequence[Path],
    *,
    kind: Kind = "eval",
    paper: bool = False,
    cache_dir: Path | None = None,
    use_cache: bool = True,
    on_file: Callable[[int, int], None] | None = None,
    learning: int | None = None,
) -> Report:
    """Load the runs' episodes and compute the metric table (see module doc for ``kind``);
    with ``learning=K`` the first-and-last-K-epochs table instead
    (:func:`analysis.metrics.learning_windows`)."""
    loaded = load_episodes(paths, cache_dir=cache_dir, use_cache=use_cache, on_file=on_file)
    chosen, notes = keyed(loaded.episodes.filter(pl.col("kind") == kind))
    by = (*GROUP, "setting")
    table = (
        metric_table(chosen, by) if learning is None else learning_windows(chosen, learning, by)
    )
    if paper:
        table = with_paper(table)
    out = table.collect()
    if out.is_empty():
        counts = (
            loaded.episodes.group_by("kind").agg(pl.len()).sort("kind").collect().rows()
        )
        found = ", ".join(f"{k} {n}" for k, n in counts) or "none"
        names = ", ".join(str(p) for p in paths)
        hint = f"; pass --kind {counts[0][0]} to report those" if counts else ""
        raise NoEpisodes(
            f"no complete '{kind}' episodes in {names} (episodes found: {found}){hint}"
        )
    report = Report(table=out, loaded=loaded, kind=kind, notes=notes)
    if learning is not None:
        report.warnings += overlapping_windows(chosen, learning, by)
    return report


def keyed(episodes: pl.LazyFrame) -> tuple[pl.LazyFrame, list[str]]:
    """The episodes with ``map_name`` told apart by content and a ``setting`` column
    (module doc), and notes naming what differs between them."""
    eps = episodes.collect()
    notes: list[str] = []
    if eps.is_empty():
        return eps.lazy().with_columns(setting=pl.lit("", dtype=pl.String)), notes
    hashes = eps.group_by("map_name").agg(pl.col("map_sha256").n_unique().alias("k"))
    clashing = set(hashes.filter(pl.col("k") > 1)["map_name"].to_list())
    if clashing:
        eps = eps.with_columns(
            map_name=pl.when(pl.col("map_name").is_in(sorted(clashing)))
            .then(pl.format("{} [{}]", pl.col("map_name"), pl.col("map_sha256").str.slice(0, 8)))
            .otherwise(pl.col("map_name"))
        )
        notes.append(
            "different networks share a name (told apart by content hash): "
            + ", ".join(sorted(clashing))
        )
    settings = {s: json.loads(s) for s in eps["sim_setting"].unique().to_list() if s}
    fields = sorted({k for d in settings.values() for k in d})
    differing = [
        k
        for k in fields
        if len({json.dumps(d.get(k), sort_keys=True) for d in settings.values()}) > 1
    ]
    labels = {
        s: "".join(f", {k}={_value(d.get(k))}" for k in differing) for s, d in settings.items()
    }
    for name in ("n_background", "capture_rule"):
        if eps[name].n_unique() > 1:
            differing.insert(0, name)
    if differing:
        notes.append("rows differ in: " + ", ".join(differing))
    bg = pl.col("n_background").cast(pl.String).fill_null("?")
    eps = eps.with_columns(
        setting=pl.format(
            "bg {}, {}{}",
            bg,
            pl.col("capture_rule").fill_null("?"),
            pl.col("sim_setting").replace_strict(labels, default="", return_dtype=pl.String),
        )
    )
    notes += pooled_runs(eps)
    return eps.lazy(), notes


def pooled_runs(eps: pl.DataFrame) -> list[str]:
    """One note per row that pools the episodes of several run folders (same algorithm,
    map, scenario and setting: seeds of one configuration, or variants that the key does
    not tell apart), naming the folders, so that pooling is never silent."""
    runs = eps.with_columns(run=pl.col("file").str.replace(r"/[^/]*$", ""))
    rows = (
        runs.group_by(*GROUP, "setting", maintain_order=True)
        .agg(pl.col("run").unique())
        .filter(pl.col("run").list.len() > 1)
    )
    notes = []
    for algo, map_name, scenario, _, folders in rows.iter_rows():
        names = [Path(f).name for f in folders]
        # a name shared by two folders is shown as its whole path
        shown = sorted(f if names.count(Path(f).name) > 1 else Path(f).name for f in folders)
        notes.append(
            f"{algo} {map_name} {scenario} pools {len(folders)} runs ({', '.join(shown)}); "
            "report them one at a time to compare them"
        )
    return notes


def _value(v: object) -> str:
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def _pick_episode(episodes: pl.DataFrame, choice: str | None) -> dict[str, object]:
    """``choice`` is 'RUN_ID:EPISODE_ID' or 'EPISODE_ID'; default: the first successful
    episode of an attention policy, else the first successful, else the first."""
    if choice:
        run_id, _, ep = choice.rpartition(":")
        sel = episodes.filter(pl.col("episode_id") == int(ep))
        if run_id:
            sel = sel.filter(pl.col("run_id") == run_id)
        if sel.is_empty():
            raise NoEpisodes(f"episode {choice!r} is not among the reported episodes")
        return sel.row(0, named=True)
    ranked = episodes.with_columns(
        _rank=pl.when(pl.col("success") & pl.col("algo").is_in(["pepcrl", "a-mvp"])).then(0)
        .when(pl.col("success")).then(1).otherwise(2)
    ).sort("_rank", "run_id", "episode_id", maintain_order=True)
    return ranked.row(0, named=True)


def write_plots(
    report: Report,
    out_dir: Path,
    *,
    episode: str | None = None,
    congestion_episodes: int = 20,
) -> list[Path]:
    """Write every plot the data allows under ``out_dir``; notes say what was skipped."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    eps = report.loaded.episodes

    # Fig. 4: training curves
    for curve_kind in ("test", "train"):
        curves = plots.training_curve_frame(eps.filter(pl.col("kind") == curve_kind)).collect()
        if not curves.is_empty():
            written.append(plots.training_curves(curves, out_dir / "training_curves.png"))
            if curve_kind == "train":
                report.notes.append("training curves use train episodes (no test episodes)")
            break
    else:
        report.notes.append("no training curves: no test or train episodes with an epoch")

    # Fig. 5: PN loss
    runs = (
        eps.group_by("file").agg(pl.col("map_name").first(), pl.col("scenario").first())
        .sort("file").collect()
    )
    losses: list[tuple[str, str, int, float]] = []
    for f, map_name, scenario in runs.rows():
        try:
            losses += [(map_name, scenario, r.epoch, r.pn_loss) for r in open_run(f).pn_updates()]
        except LogError as exc:
            report.notes.append(f"PN loss skipped for {f}: {exc}")
    if losses:
        frame = pl.DataFrame(losses, schema=["map_name", "scenario", "epoch", "loss"], orient="row")
        written.append(plots.pn_loss_curves(frame, out_dir / "pn_loss.png"))
    else:
        report.notes.append("no PN loss plot: the runs hold no prioritization-network updates")

    chosen = eps.filter(pl.col("kind") == report.kind).collect()
    # Fig. 6: case study of one episode
    row = _pick_episode(chosen, episode)
    run = open_run(str(row["file"]))
    data = run.load_episode(int(row["episode_id"]))  # type: ignore[call-overload]
    net = RoadNetwork.from_bytes(run.network_xml(), name=f"{row['map_name']}.net.xml")
    title = (
        f"Case study: {row['algo']} on {row['map_name']} {row['scenario']}, run {row['run_id']} "
        f"episode {row['episode_id']} ({'captured all' if row['success'] else 'not captured'} "
        f"after {row['steps']} steps)"
    )
    written.append(
        plots.case_study(
            net, data.pursuer_xy, data.evader_xy, data.bv, data.attention,
            out_dir / "case_study.png", title=title, evader_captured=data.evader_captured,
        )
    )

    # congestion avoidance per algorithm
    sample = (
        chosen.sort("run_id", "episode_id")
        .group_by("algo", "map_name", "scenario", maintain_order=True)
        .head(congestion_episodes)
    )
    rows: list[tuple[str, str, str, tuple[int, int, int, int]]] = []
    for f, group in sample.group_by("file", maintain_order=True):
        run = open_run(str(f[0]))
        ids = set(group["episode_id"].to_list())
        refs = [e for e in run.episodes if e.episode_id in ids]
        for ep in run.iter_episode_data(refs):
            rows.append((ep.ref.algo, ep.ref.map_name, ep.ref.scenario,
                         plots.congestion_shares(ep.pursuer_lane, ep.bv)))
    table = plots.congestion_table(rows)
    written.append(plots.congestion_plot(table, out_dir / "congestion.png"))
    table.write_csv(out_dir / "congestion.csv")
    report.plots += written
    return written
