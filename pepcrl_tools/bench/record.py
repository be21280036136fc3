"""``bench record``: what recording costs, what it stores, how fast it reads back.

Plays the same episodes (same seeds, same map) with and without a
:class:`recorders.RunWriter` attached, alternating which goes first, and reports:

* episode wall time without and with recording, and the overhead in % of the first.
  The pass without recording runs a world at detail ``agents`` (``baseline_detail``):
  a world that is not logged has no reason to read every background position, so
  the overhead includes the cost of observing for the log, not only of writing it.
  The recorded detail is ``record``'s default, ``agents``; where it is another
  (``--detail full``), each episode is also played unrecorded at that detail, and the
  overhead against it is the writer's alone: the two figures split the cost into
  observing for the log and writing it, on the same episodes. All worlds play the same
  episodes (detail changes what is read, never what is simulated), each episode's
  passes in a rotating order; also the time spent inside the writer itself (the part
  of the overhead that is recording, free of the run-to-run noise of SUMO);
* bytes per step on disk (all files of the run over all frames);
* reader throughput: ``recorders.steps_frame`` over the recorded run, in pursuer-steps
  (rows) per second into Polars;
* the same frames encoded as protobuf (ours), raw bytes and JSON
  (:mod:`recorders.encodings`).

Targets (printed, never asserted): overhead <= 3 % (issue 17) at default detail on grid3x3
P6-E3 greedy; reader >= 100 000 pursuer-steps/s. Without libsumo (or with
``--synthetic``) it records made-up frames instead and the overhead is not meaningful.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from pepcrl_tools.cli.common import cli_errors, console

OVERHEAD_TARGET_PCT = 3.0
READER_TARGET = 100_000.0


@dataclass(kw_only=True)
class RecordBench:
    source: str
    """'world' (libsumo) or 'synthetic'."""
    map_name: str
    scenario: str
    algo: str
    detail: str
    baseline_detail: str
    """Detail of the world in the pass without recording."""
    episodes: int
    frames: int
    """Frames recorded (steps + 1 per episode)."""
    plain_seconds: float
    recorded_seconds: float
    writer_seconds: float
    file_bytes: int
    read_seconds: float
    rows: int
    """Pursuer-steps read into Polars."""
    encodings: list[Any] = field(default_factory=list)
    codec: Any = None
    """:class:`pepcrl_tools.bench.codec.CodecFigures` with ``--codec``."""
    steps_match: bool = True
    """Both passes of every episode took the same number of steps."""
    episode_overheads_pct: list[float] = field(default_factory=list)
    """Per episode: (recorded - plain) / plain, in %."""
    same_detail_seconds: float | None = None
    """Where ``baseline_detail`` is not ``detail``: the same episodes unrecorded at
    ``detail`` (the writer-only baseline); else None."""
    same_detail_overheads_pct: list[float] = field(default_factory=list)
    """Per episode: (recorded - unrecorded at ``detail``) / that, in %."""

    @property
    def median_overhead_pct(self) -> float:
        return float(np.median(self.episode_overheads_pct)) if self.episode_overheads_pct else 0.0

    @property
    def overhead_quartiles_pct(self) -> tuple[float, float]:
        """The per-episode overheads' first and third quartiles."""
        return _quartiles(self.episode_overheads_pct)

    @property
    def same_detail_overhead_pct(self) -> float | None:
        """Against the writer-only baseline, from the summed wall times (None without it)."""
        if self.same_detail_seconds is None:
            return None
        return (self.recorded_seconds - self.same_detail_seconds) / self.same_detail_seconds * 100

    @property
    def same_detail_median_pct(self) -> float | None:
        """Against the writer-only baseline, the median over episodes (None without it)."""
        if not self.same_detail_overheads_pct:
            return None
        return float(np.median(self.same_detail_overheads_pct))

    @property
    def overhead_pct(self) -> float:
        return (self.recorded_seconds - self.plain_seconds) / self.plain_seconds * 100

    @property
    def writer_pct(self) -> float:
        return self.writer_seconds / self.plain_seconds * 100

    @property
    def bytes_per_step(self) -> float:
        return self.file_bytes / self.frames

    @property
    def reader_rows_per_s(self) -> float:
        return self.rows / self.read_seconds


def _quartiles(values: list[float]) -> tuple[float, float]:
    if not values:
        return (0.0, 0.0)
    q1, q3 = np.percentile(values, [25, 75])
    return float(q1), float(q3)


def episode_meta(
    *, run_id: str, episode_id: int, seed: int, map_name: str, map_sha256: str,
    scenario: Any, algo: str, config: Any,
) -> dict[str, Any]:  # fmt: skip
    """The meta of one evaluation episode that ``bench record`` and the benchmarks built
    on it record."""
    return {"run_id": run_id, "episode_id": episode_id, "seed": seed, "map_name": map_name,
            "map_sha256": map_sha256, "scenario": scenario, "algo": algo, "kind": "eval",
            "sim_config": config}  # fmt: skip


@dataclass(kw_only=True)
class BenchSetup:
    """One map's world and heuristic policy as ``bench record`` plays them, and the meta
    of the episodes it records (``benchmarks/record_where.py``, ``record_blocks.py`` and
    ``native_call_cost.py`` build theirs here too)."""

    world: Any
    policy: Any
    net: Any
    n_background: int | None
    net_xml: bytes
    map_name: str
    map_sha256: str
    scenario: Any
    config: Any
    algo: str

    def world_at(self, detail: str) -> Any:
        """Another world of the same map, vehicles and scenario at ``detail``."""
        from pepcrl_tools.sim.world import PursuitWorld

        config = dataclasses.replace(self.config, detail=detail)
        return PursuitWorld(self.net, self.scenario, config, n_background=self.n_background)

    def meta(self, episode_id: int, seed: int, run_id: str = "run") -> dict[str, Any]:
        """The meta of episode ``episode_id``, played from ``seed``."""
        return episode_meta(run_id=run_id, episode_id=episode_id, seed=seed,
                            map_name=self.map_name, map_sha256=self.map_sha256,
                            scenario=self.scenario, algo=self.algo,
                            config=self.config)  # fmt: skip


def bench_setup(
    map_name: str = "grid3x3", scenario: str = "P6-E3", *, detail: str = "agents",
    max_steps: int = 800, seed: int = 0, algo: str = "greedy",
) -> BenchSetup:  # fmt: skip
    """The world of ``map_name`` (its own background count) at ``detail`` and the
    heuristic ``algo`` (seeded with ``seed``); the step codec loaded before any timing."""
    import maps
    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.sim.config import Scenario, SimConfig
    from pepcrl_tools.sim.network import RoadNetwork
    from pepcrl_tools.sim.world import PursuitWorld
    from recorders import map_sha256, stepcodec

    net_file, n_bg, name = maps.resolve(map_name)
    net_xml = Path(net_file).read_bytes()
    net = RoadNetwork.from_bytes(net_xml, name=net_file)
    sc = Scenario.parse(scenario)
    config = SimConfig(max_steps=max_steps, detail=detail)  # type: ignore[arg-type]
    world = PursuitWorld(net, sc, config, n_background=n_bg)
    stepcodec.library()
    return BenchSetup(world=world, policy=make_heuristic(algo, net, sc, seed), net=net,
                      n_background=n_bg, net_xml=net_xml, map_name=name,
                      map_sha256=map_sha256(net_xml), scenario=sc, config=config,
                      algo=algo)  # fmt: skip


def pass_orders(k: int, kinds: tuple[str, ...]) -> tuple[str, ...]:
    """The order episode ``k`` plays its passes in: rotations of ``kinds``, reversed on
    every other round of rotations, so each pass comes first, last and (of three) in the
    middle equally often and follows each other pass equally often."""
    n = len(kinds)
    r = k % n
    order = kinds[r:] + kinds[:r]
    return order[::-1] if (k // n) % 2 else order


class TimedSink:
    """Forwards frames to an episode writer and adds up the time spent in it."""

    def __init__(self, ep: Any) -> None:
        self.ep = ep
        self.seconds = 0.0

    def write_step(
        self,
        frame: Any,
        q_values: np.ndarray | None = None,
        attention: np.ndarray | None = None,
        feature: np.ndarray | None = None,
        action_probs: np.ndarray | None = None,
        values: np.ndarray | None = None,
    ) -> None:
        t = time.perf_counter()
        self.ep.write_step(frame, q_values, attention, feature, action_probs, values)
        self.seconds += time.perf_counter() - t


class _SyntheticWorld:
    """Replays made-up frames; stands in for the world when libsumo is absent."""

    def __init__(self, n: int, m: int, n_lanes: int, n_background: int | None, steps: int) -> None:
        self._args = (n, m, n_lanes, n_background, steps)
        self._frames: list[Any] = []
        self._i = 0

    def reset(self, seed: int) -> Any:
        from pepcrl_tools.testing.frames import synthetic_frames

        n, m, lanes, bg, steps = self._args
        self._frames = list(
            synthetic_frames(
                n_pursuers=n, n_evaders=m, n_lanes=lanes, steps=steps, n_background=bg, seed=seed
            )
        )
        self._i = 0
        return self._frames[0]

    def step(self, actions: np.ndarray, targets: np.ndarray) -> Any:
        self._i += 1
        return self._frames[self._i]

    def summary(self) -> Any:
        from pepcrl_tools.testing.frames import summarize

        return summarize(self._frames[: self._i + 1])

    def close(self) -> None:
        pass


class _NullPolicy:
    def __init__(self, n: int) -> None:
        self.n = n

    def reset(self, seed: int) -> None:
        pass

    def act(self, frame: Any) -> Any:
        from pepcrl_tools.policy import Decision

        return Decision(actions=np.ones(self.n, np.int64), targets=np.zeros(self.n, np.int64))


def run(
    *,
    map_name: str = "grid3x3",
    scenario: str = "P6-E3",
    algo: str = "greedy",
    seed: int = 0,
    episodes: int = 5,
    max_steps: int = 800,
    detail: str = "agents",
    synthetic: bool = False,
    out: Path | None = None,
    encodings: bool = True,
    baseline_detail: str = "agents",
    codec: bool = False,
) -> RecordBench:
    """Measure recording; ``out`` keeps the recorded run (default: a temporary folder)."""
    from pepcrl_tools.runner import run_episode
    from pepcrl_tools.sim.config import Scenario, SimConfig
    from recorders import RunWriter, map_sha256, open_run, stepcodec, steps_frame
    from recorders.encodings import compare_encodings

    sc = Scenario.parse(scenario)
    config = SimConfig(max_steps=max_steps, detail=detail)  # type: ignore[arg-type]
    world: Any
    plain_world: Any
    policy: Any
    if not synthetic:
        try:
            setup = bench_setup(map_name, scenario, detail=detail, max_steps=max_steps,
                                seed=seed, algo=algo)  # fmt: skip
            world, policy, config = setup.world, setup.policy, setup.config
            name, net_xml = setup.map_name, setup.net_xml
            plain_world = world if baseline_detail == detail else setup.world_at(baseline_detail)
        except ImportError:
            synthetic = True
    if synthetic:
        name, net_xml, n_bg = "synthetic", b"<net/>", 240
        world = _SyntheticWorld(
            sc.n_pursuers, sc.n_evaders, 48, n_bg if detail == "full" else None, max_steps
        )
        plain_world = world
        policy = _NullPolicy(sc.n_pursuers)
        algo = "none"
    seeds = [seed + k for k in range(episodes)]
    net_sha = map_sha256(net_xml)  # (once, as record's set-up has it)
    plain = recorded = writer = same = 0.0
    per_episode: list[float] = []
    per_episode_same: list[float] = []
    steps_match = True
    kinds = ("plain", "recorded") if plain_world is world else ("plain", "same", "recorded")
    with tempfile.TemporaryDirectory(prefix="pepcrl-bench-record-") as tmp:
        run_dir = out if out is not None else Path(tmp) / "run"
        manifest = {"seed": seed, "map_name": name, "scenario": sc.name, "algo": algo,
                    "sim_config": config.to_dict(), "bench": "record"}  # fmt: skip
        try:
            with RunWriter(run_dir, manifest=manifest, net_xml=net_xml) as w:
                # one untimed episode warms the world, the policy and the writer's imports,
                # and the step codec is loaded (built, the first time) before any timing
                stepcodec.library()
                run_episode(world, policy, seeds[0])
                if plain_world is not world:
                    run_episode(plain_world, policy, seeds[0])
                for k, s in enumerate(seeds):
                    steps = []
                    dt_plain = dt_rec = dt_same = 0.0
                    for kind in pass_orders(k, kinds):
                        if kind == "plain":
                            t = time.perf_counter()
                            summary = run_episode(plain_world, policy, s)
                            dt_plain = time.perf_counter() - t
                            plain += dt_plain
                        elif kind == "same":
                            t = time.perf_counter()
                            summary = run_episode(world, policy, s)  # (unrecorded)
                            dt_same = time.perf_counter() - t
                            same += dt_same
                        else:
                            t = time.perf_counter()
                            ep = w.begin_episode(
                                episode_meta(run_id=run_dir.name, episode_id=k, seed=s,
                                             map_name=name, map_sha256=net_sha, scenario=sc,
                                             algo=algo, config=config)  # fmt: skip
                            )
                            sink = TimedSink(ep)
                            begin = time.perf_counter() - t
                            summary = run_episode(world, policy, s, sink=sink)
                            t_end = time.perf_counter()
                            ep.end(summary)
                            end = time.perf_counter() - t_end
                            dt_rec = time.perf_counter() - t
                            recorded += dt_rec
                            writer += sink.seconds + begin + end
                        steps.append(summary.steps)
                    steps_match &= len(set(steps)) == 1
                    per_episode.append((dt_rec - dt_plain) / dt_plain * 100)
                    if dt_same:
                        per_episode_same.append((dt_rec - dt_same) / dt_same * 100)
        finally:
            world.close()
            if plain_world is not world:
                plain_world.close()
        files = sorted(run_dir.glob("*.mcap"))
        file_bytes = sum(f.stat().st_size for f in files)
        t = time.perf_counter()
        table = steps_frame(run_dir).collect()
        read_seconds = time.perf_counter() - t
        r = open_run(run_dir)
        frames = sum(e.frames for e in r.episodes)
        figures = []
        if encodings and r.episodes:
            ref = r.episodes[0]
            data = r.load_episode(ref)
            figures = compare_encodings(
                [data.frame(i) for i in range(data.n_frames)],
                {
                    "run_id": "enc",
                    "episode_id": 0,
                    "seed": ref.seed,
                    "map_name": name,
                    "map_sha256": ref.map_sha256,
                    "scenario": ref.scenario,
                    "algo": algo,
                    "kind": "eval",
                },  # fmt: skip
                _summary_of(ref),
            )
        codec_figures = None
        if codec and files:
            from pepcrl_tools.bench.codec import compare

            codec_figures = compare(run_dir)
    return RecordBench(
        source="synthetic" if synthetic else "world",
        map_name=name,
        scenario=sc.name,
        algo=algo,
        detail=detail,
        baseline_detail=baseline_detail,
        episodes=episodes,
        frames=frames,
        plain_seconds=plain,
        recorded_seconds=recorded,
        writer_seconds=writer,
        file_bytes=file_bytes,
        read_seconds=read_seconds,
        rows=table.height,
        encodings=figures,
        codec=codec_figures,
        steps_match=steps_match,
        episode_overheads_pct=per_episode,
        same_detail_seconds=same if "same" in kinds else None,
        same_detail_overheads_pct=per_episode_same,
    )


def _summary_of(ref: Any) -> Any:
    from pepcrl_tools.sim.types import EpisodeSummary

    return EpisodeSummary(
        steps=ref.steps, success=ref.success, captures=list(ref.captures),
        reward_per_agent=ref.reward_per_agent,
    )  # fmt: skip


def report(b: RecordBench) -> None:
    """Print a bench result with rich."""
    ok = "[green]ok[/]"
    bad = "[red]over target[/]"
    t = Table(title=f"bench record: {b.source}, {b.map_name} {b.scenario} {b.algo}, "
                    f"detail {b.detail}, {b.episodes} episode(s), {b.frames} frames")  # fmt: skip
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_column("target", justify="right")
    per = b.episodes or 1
    t.add_row(
        f"episode wall time, no recording (detail {b.baseline_detail})",
        f"{b.plain_seconds / per:.3f} s",
        "",
    )
    t.add_row("episode wall time, recording", f"{b.recorded_seconds / per:.3f} s", "")
    t.add_row(
        "overhead (wall-time difference)",
        f"{b.overhead_pct:+.2f} %",
        f"<= {OVERHEAD_TARGET_PCT:.0f} % " + (ok if b.overhead_pct <= OVERHEAD_TARGET_PCT else bad),
    )
    t.add_row(
        "overhead, median over episodes",
        f"{b.median_overhead_pct:+.2f} %",
        f"<= {OVERHEAD_TARGET_PCT:.0f} % "
        + (ok if b.median_overhead_pct <= OVERHEAD_TARGET_PCT else bad),
    )
    q1, q3 = b.overhead_quartiles_pct
    t.add_row("  per-episode quartiles", f"{q1:+.2f} to {q3:+.2f} %", "")
    if b.same_detail_seconds is not None:
        t.add_row(
            f"episode wall time, no recording (detail {b.detail})",
            f"{b.same_detail_seconds / per:.3f} s",
            "",
        )
        q1, q3 = _quartiles(b.same_detail_overheads_pct)
        t.add_row(
            f"overhead against detail {b.detail} unrecorded (the writer's alone), median "
            "over episodes",
            f"{b.same_detail_median_pct:+.2f} % ({q1:+.2f} to {q3:+.2f})",
            "",
        )
    t.add_row(
        "time inside the writer",
        f"{b.writer_pct:.2f} % ({b.writer_seconds / max(b.frames, 1) * 1e6:.0f} us/step)",
        f"<= {OVERHEAD_TARGET_PCT:.0f} % " + (ok if b.writer_pct <= OVERHEAD_TARGET_PCT else bad),
    )
    t.add_row("bytes per step on disk", f"{b.bytes_per_step:,.0f}", "")
    t.add_row(
        "reader into Polars",
        f"{b.reader_rows_per_s:,.0f} pursuer-steps/s",
        f">= {READER_TARGET:,.0f} " + (ok if b.reader_rows_per_s >= READER_TARGET else bad),
    )
    console.print(t)
    from pepcrl_tools.sim import fastpath
    from recorders import stepcodec

    console.print(f"the world's libsumo reads: {fastpath.status()}; the log's step encoder: "
                  f"{stepcodec.status()} (PEPCRL_FASTPATH=auto|on|off)")  # fmt: skip
    if not b.steps_match:
        console.print("[yellow]note:[/] the two passes of an episode differed in length")
    if b.source == "synthetic":
        console.print("[yellow]note:[/] synthetic frames: the overhead % is not meaningful")
    if b.encodings:
        e = Table(title="the same frames, three encodings (MCAP, zstd chunks)")
        for col in ("encoding", "bytes/step", "write us/step", "read us/step"):
            e.add_column(col, justify="left" if col == "encoding" else "right")
        for f in b.encodings:
            e.add_row(f.name, f"{f.bytes_per_step:,.0f}", f"{f.write_us_per_step:,.1f}",
                      f"{f.read_us_per_step:,.1f}")  # fmt: skip
        console.print(e)
    if b.codec is not None:
        from pepcrl_tools.bench.codec import report as codec_report

        codec_report(b.codec, console)


@cli_errors
def bench_record(
    map_name: Annotated[str, typer.Option("--map", help="Map name or .net.xml path.")] = "grid3x3",
    scenario: Annotated[str, typer.Option(help="P<N>-E<M>.")] = "P6-E3",
    algo: Annotated[str, typer.Option(help="Heuristic policy driving the pursuers.")] = "greedy",
    seed: Annotated[int, typer.Option(help="Seed of the first episode.")] = 0,
    episodes: Annotated[int, typer.Option(help="Episodes timed (each played twice).")] = 5,
    max_steps: Annotated[int, typer.Option(help="Step limit per episode.")] = 800,
    detail: Annotated[
        str, typer.Option(help="Recorded detail: 'agents' (record's default) or 'full'.")
    ] = "agents",
    synthetic: Annotated[bool, typer.Option(help="Record made-up frames, no SUMO.")] = False,
    keep: Annotated[Path | None, typer.Option(help="Keep the recorded run in this folder.")] = None,
    baseline_detail: Annotated[
        str, typer.Option(help="Detail of the world in the pass without recording.")
    ] = "agents",
    codec: Annotated[
        bool, typer.Option(help="Also compare our MCAP writer and reader with mcap's.")
    ] = False,
) -> None:
    """Recording overhead, bytes per step, reader throughput, and encodings compared."""
    report(
        run(
            map_name=map_name,
            scenario=scenario,
            algo=algo,
            seed=seed,
            episodes=episodes,
            max_steps=max_steps,
            detail=detail,
            synthetic=synthetic,
            out=keep,
            baseline_detail=baseline_detail,
            codec=codec,
        )  # fmt: skip
    )
