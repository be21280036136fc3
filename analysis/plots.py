"""PNG plots of the paper's figures, drawn with matplotlib's Agg backend.

* :func:`training_curves` (Fig. 4): mean test reward per epoch, one line per
  algorithm, a min-max band over seeds when there are several (one seed with several
  test episodes an epoch: their 95 % interval); one panel per map and scenario.
* :func:`pn_loss_curves` (Fig. 5): PN loss per epoch, one line per scenario.
* :func:`case_study` (Fig. 6): one episode: per-lane average background load on the
  road map with congested lanes (average > :data:`CONGESTED`) marked, the pursuers'
  routes, and the group attention W_g over time (a note where the policy has none).
* :func:`congestion_plot`: share of pursuer lane-steps on congested lanes beside the
  share of the network that is congested, per algorithm (from
  :func:`congestion_shares`).

Episode arrays come from ``recorders``' ``load_episode``; nothing here reads a log.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import polars as pl  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from analysis.stats import t_half_width_factor  # noqa: E402
from pepcrl_tools.sim.network import RoadNetwork  # noqa: E402

log = logging.getLogger(__name__)

CONGESTED = 10.0
"""A lane is congested when its average background count over the episode exceeds this
(paper §V-D)."""
_DPI = 120


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _panel_grid(n: int) -> tuple[Any, Any]:
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    # constrained: a panel's x label and the title of the panel below it do not overlap
    fig, axes = plt.subplots(
        rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False, layout="constrained"
    )
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes.flat


# ------------------------------------------------------------------ Fig. 4
def training_curve_frame(episodes: pl.LazyFrame) -> pl.LazyFrame:
    """Per map, scenario, algorithm and epoch: the mean over training runs of each run's
    mean episode reward (``reward_mean``) in that epoch, with the min and max over runs
    and their count (``seeds``: one run per training seed). A run is its ``run_id``: the
    episode ``seed`` differs between the test episodes of one epoch. ``episodes`` and
    ``episode_sd`` are the first run's test episodes in the epoch and the standard
    deviation of their rewards (what the band of a single run is drawn from)."""
    run = "run_id" if "run_id" in episodes.collect_schema().names() else "seed"
    return (
        episodes.filter(pl.col("epoch") >= 0)
        .group_by("map_name", "scenario", "algo", run, "epoch")
        .agg(
            pl.col("reward_mean").mean().alias("reward"),
            pl.col("reward_mean").std(ddof=1).alias("sd"),
            pl.len().alias("n"),
        )
        .group_by("map_name", "scenario", "algo", "epoch")
        .agg(
            pl.col("reward").mean().alias("mean"),
            pl.col("reward").min().alias("low"),
            pl.col("reward").max().alias("high"),
            pl.len().alias("seeds"),
            pl.col("n").first().alias("episodes"),
            pl.col("sd").first().alias("episode_sd"),
        )
        .sort("map_name", "scenario", "algo", "epoch")
    )


def training_curves(curves: pl.DataFrame, path: Path) -> Path:
    """Fig. 4 from :func:`training_curve_frame`'s output."""
    panels = curves.select("map_name", "scenario").unique(maintain_order=True).rows()
    fig, axes = _panel_grid(len(panels))
    for ax, (map_name, scenario) in zip(axes, panels, strict=False):
        sub = curves.filter((pl.col("map_name") == map_name) & (pl.col("scenario") == scenario))
        for algo in sorted(sub["algo"].unique().to_list()):
            one = sub.filter(pl.col("algo") == algo).sort("epoch")
            epoch = one["epoch"].to_numpy()
            seeds = int(one["seeds"].max())  # type: ignore[arg-type]
            label = f"{algo} ({seeds} seeds)" if seeds > 1 else algo
            (line,) = ax.plot(
                epoch, one["mean"].to_numpy(), marker="." if len(one) < 30 else None, label=label
            )
            band = None
            if seeds > 1:
                band = (one["low"].to_numpy(), one["high"].to_numpy())
            elif int(one["episodes"].min()) > 1:  # type: ignore[arg-type]
                # one run with several test episodes an epoch: their 95 % t interval
                half = (
                    t_half_width_factor(one["episodes"].to_numpy()) * one["episode_sd"].to_numpy()
                )
                band = (one["mean"].to_numpy() - half, one["mean"].to_numpy() + half)
            if band is not None:
                ax.fill_between(epoch, *band, color=line.get_color(), alpha=0.2, linewidth=0)
        ax.set_title(f"{map_name} {scenario}")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("training epoch")
        ax.set_ylabel("mean test reward per step and pursuer")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        "Training curves (band: min-max over seeds; for one seed with several test "
        "episodes an epoch, their 95 % interval)",
        y=1.04,
    )
    return _save(fig, path)


# ------------------------------------------------------------------ Fig. 5
def pn_loss_curves(losses: pl.DataFrame, path: Path) -> Path:
    """Fig. 5: ``losses`` has columns map_name, scenario, epoch, loss (one row per PN
    update); plots the mean loss per epoch, one line per map and scenario."""
    per_epoch = (
        losses.group_by("map_name", "scenario", "epoch")
        .agg(pl.col("loss").mean())
        .sort("map_name", "scenario", "epoch")
    )
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for (map_name, scenario), one in per_epoch.group_by(
        "map_name", "scenario", maintain_order=True
    ):
        ax.plot(one["epoch"].to_numpy(), one["loss"].to_numpy(), label=f"{scenario} ({map_name})")
    ax.set_xlabel("training epoch")
    ax.set_ylabel("PN loss (MSE to reward gain)")
    ax.set_title("Prioritization network training loss")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


# ------------------------------------------------------------------ Fig. 6
def lane_load(bv: np.ndarray) -> np.ndarray:
    """float64 (L,): average background vehicles per lane over the episode's frames."""
    return np.asarray(bv, dtype=np.float64).mean(axis=0)


def congestion_shares(
    pursuer_lane: np.ndarray, bv: np.ndarray, threshold: float = CONGESTED
) -> tuple[int, int, int, int]:
    """Counts for the congestion-avoidance statistic of one episode.

    Congested lanes are those whose average load (:func:`lane_load`) exceeds
    ``threshold``. Returns (pursuer lane-steps on congested lanes, pursuer
    lane-steps, congested lanes, lanes), counting frames 1..T (after each decision)
    and skipping frames where a pursuer has no lane (index < 0).
    """
    congested = lane_load(bv) > threshold
    lanes = np.asarray(pursuer_lane)[1:].ravel()
    lanes = lanes[lanes >= 0]
    return int(congested[lanes].sum()), int(lanes.size), int(congested.sum()), congested.size


def congestion_table(
    rows: Iterable[tuple[str, str, str, tuple[int, int, int, int]]],
) -> pl.DataFrame:
    """Per algorithm, map and scenario (rows of ``(algo, map_name, scenario, counts)``
    with :func:`congestion_shares` counts): episodes, the pooled share of pursuer
    lane-steps on congested lanes, and the pooled share of lanes that are congested over
    the same episodes. A pursuer that ignores congestion has the two shares about equal
    (a little above, as congested lanes are where traffic gathers); one that avoids it
    sits below the network's share."""
    data = [(algo, map_name, scenario, *counts) for algo, map_name, scenario, counts in rows]
    frame = pl.DataFrame(
        data,
        schema={
            "algo": pl.String,
            "map_name": pl.String,
            "scenario": pl.String,
            "on_congested": pl.Int64,
            "lane_steps": pl.Int64,
            "congested_lanes": pl.Int64,
            "lanes": pl.Int64,
        },
        orient="row",
    )
    return (
        frame.group_by("algo", "map_name", "scenario")
        .agg(
            pl.len().alias("episodes"),
            (pl.col("on_congested").sum() / pl.col("lane_steps").sum()).alias("pursuer_share"),
            (pl.col("congested_lanes").sum() / pl.col("lanes").sum()).alias("network_share"),
        )
        .sort("map_name", "scenario", "algo")
    )


def congestion_plot(table: pl.DataFrame, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(table) + 2.5), 4.2))
    x = np.arange(len(table))
    bars = [
        ax.bar(
            x - 0.2,
            table["pursuer_share"].to_numpy(),
            0.4,
            label="pursuer lane-steps on congested lanes",
        ),
        ax.bar(x + 0.2, table["network_share"].to_numpy(), 0.4, label="congested share of lanes"),
    ]
    for group in bars:
        ax.bar_label(group, fmt="%.2f", fontsize=7, padding=2)
    labels = [
        f"{a}\n{m} {s}\n({n} ep.)"
        for a, m, s, n in table.select("algo", "map_name", "scenario", "episodes").rows()
    ]
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("share")
    top = float(max(table["pursuer_share"].max() or 0, table["network_share"].max() or 0))  # type: ignore[arg-type]
    ax.set_ylim(0, max(0.05, top * 1.3))
    ax.set_title(f"Congestion avoidance (congested: average load > {CONGESTED:g} vehicles)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def case_study(
    net: RoadNetwork,
    pursuer_xy: np.ndarray,
    evader_xy: np.ndarray,
    bv: np.ndarray,
    attention: np.ndarray | None,
    path: Path,
    *,
    title: str,
    evader_captured: np.ndarray | None = None,
) -> Path:
    """Fig. 6 for one episode: (a) load map with routes, (b) per-lane load, (c) W_g."""
    load = lane_load(bv)
    congested = load > CONGESTED
    # constrained layout keeps the titles, the colour bars and the legend apart on any map
    fig = plt.figure(figsize=(15, 9.5), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=[1.25, 1], height_ratios=[1, 1])
    ax_map = fig.add_subplot(grid[:, 0])
    ax_load = fig.add_subplot(grid[0, 1])
    ax_att = fig.add_subplot(grid[1, 1])

    # (a) road map coloured by load, congested lanes drawn thick and labelled
    segs = [ln.shape for ln in net.lanes]
    vmax = max(float(load.max()) if load.size else 1.0, CONGESTED * 1.2)
    lc = LineCollection(
        segs,
        array=load,
        cmap="Greys",
        linewidths=np.where(congested, 4.0, 1.5),
        norm=plt.Normalize(-0.3 * vmax, vmax),
        zorder=1,
    )
    ax_map.add_collection(lc)
    bar = fig.colorbar(lc, ax=ax_map, fraction=0.04, pad=0.02, label="average background vehicles")
    bar.ax.set_ylim(0, vmax)
    for i in np.flatnonzero(congested):
        shape = net.lanes[i].shape
        ax_map.plot(shape[:, 0], shape[:, 1], color="tab:red", linewidth=4.5, alpha=0.6, zorder=2)
        mid = shape[len(shape) // 2] if len(shape) > 2 else shape.mean(axis=0)
        ax_map.annotate(
            f"{load[i]:.1f}",
            mid,
            fontsize=7,
            color="darkred",
            zorder=5,
            bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8},
        )
    # tab10 without its red (kept for congested lanes) and grey (the roads)
    palette = [plt.get_cmap("tab10")(i) for i in (0, 1, 2, 4, 5, 6, 8, 9)]

    def colors(i: int) -> object:
        return palette[i % len(palette)]

    n = pursuer_xy.shape[1]
    span = float(np.ptp(np.concatenate([ln.shape for ln in net.lanes]), axis=0).max() or 1.0)
    step = span / 250.0
    for k in range(n):
        # pursuers often share roads: shift each route a little so all stay visible
        xy = pursuer_xy[:, k] + (k - (n - 1) / 2) * step
        ax_map.plot(xy[:, 0], xy[:, 1], color=colors(k), linewidth=1.6, label=f"P{k}", zorder=3)
        ax_map.plot(*xy[0], "o", color=colors(k), markersize=5, zorder=4)
    for m in range(evader_xy.shape[1]):
        xy = evader_xy[:, m]
        ax_map.plot(
            xy[:, 0],
            xy[:, 1],
            "--",
            color="black",
            linewidth=1.0,
            alpha=0.7,
            label="evaders" if m == 0 else None,
            zorder=3,
        )
        ax_map.annotate(f"E{m}", xy[-1], fontsize=8, zorder=5)
        if evader_captured is not None and evader_captured[-1, m]:
            first = int(np.argmax(evader_captured[:, m]))
            ax_map.plot(
                *evader_xy[first, m],
                "X",
                color="black",
                markersize=9,
                zorder=5,
                label="capture" if m == 0 else None,
            )
    ax_map.plot(
        [], [], color="tab:red", linewidth=4, alpha=0.6, label=f"congested lane (> {CONGESTED:g})"
    )
    ax_map.set_aspect("equal")
    ax_map.autoscale()
    ax_map.set_xlabel("x (m)")
    ax_map.set_ylabel("y (m)")
    ax_map.set_title("(a) background load and pursuer routes\n(dot: start; routes offset slightly)")
    # below the figure, clear of the x label (pursuers are P0.. as in the Rerun view)
    handles, labels = ax_map.get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="outside lower center", ncol=min(10, len(labels)))

    # (b) per-lane load
    ax_load.bar(np.arange(load.size), load, color=np.where(congested, "tab:red", "tab:gray"))
    ax_load.axhline(CONGESTED, color="tab:red", linestyle=":", label=f"congested > {CONGESTED:g}")
    ax_load.set_xlabel("lane index")
    ax_load.set_ylabel("average background vehicles")
    ax_load.set_title(f"(b) per-lane load: {int(congested.sum())} of {load.size} lanes congested")
    ax_load.legend(fontsize=8)

    # (c) group attention over time
    if attention is None:
        ax_att.text(
            0.5,
            0.5,
            "no group attention W_g:\nthis policy has no attention module",
            ha="center",
            va="center",
            transform=ax_att.transAxes,
            fontsize=11,
        )
        ax_att.set_axis_off()
        ax_att.set_title("(c) group attention W_g")
    else:
        att = np.asarray(attention, dtype=np.float64)  # (T1, N, M)
        t1, n_p, n_e = att.shape
        img = att.reshape(t1, n_p * n_e).T
        im = ax_att.imshow(
            img,
            aspect="auto",
            interpolation="nearest",
            cmap="viridis",
            vmin=0.0,
            vmax=1.0,
            extent=(-0.5, t1 - 0.5, n_p * n_e - 0.5, -0.5),
        )
        ax_att.set_yticks(
            np.arange(n_p * n_e),
            [f"P{p}→E{e}" for p in range(n_p) for e in range(n_e)],
            fontsize=6 if n_p * n_e > 24 else 8,
        )
        for p in range(1, n_p):
            ax_att.axhline(p * n_e - 0.5, color="white", linewidth=0.8)
        ax_att.set_xlabel("time step")
        ax_att.set_title("(c) group attention W_g (rows: pursuer→evader)")
        fig.colorbar(im, ax=ax_att, fraction=0.04, pad=0.02, label="weight")
    fig.suptitle(title)
    return _save(fig, path)
