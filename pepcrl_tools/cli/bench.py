"""``pepcrl-tools bench``: benchmarks that print figures (never timed tests)."""

from __future__ import annotations

import importlib
from typing import Annotated

import typer
from rich.table import Table

from pepcrl_tools.cli.common import cli_errors, console

_SHORT = {
    "heuristics": "SR, mean steps and teleports of greedy and random.",
    "record": "Recording overhead, bytes per step, reader throughput.",
    "decide": "Per-step decision cost of N PEPCRL agents, batched or not.",
    "view": "Time to build the Rerun view of one episode.",
    "report": "Report time over many episodes, from the logs and cached.",
    "retrain": "Peak memory and time of `retrain` per run.",
    "train": "Training time per epoch, by worker count.",
}
"""One line per benchmark for the command list (whole phrases at 80 columns)."""


def _short(name: str, func: object) -> str | None:
    """The command list's line for a benchmark: its entry above, else the start of its
    docstring cut at a phrase boundary (never mid-phrase with an ellipsis)."""
    if name in _SHORT:
        return _SHORT[name]
    doc = (getattr(func, "__doc__", None) or "").strip().splitlines()
    if not doc:
        return None
    line = doc[0]
    for stop in (". ", ": ", "; ", " (", ", "):
        if len(line) <= 60:
            break
        line = line.split(stop, 1)[0]
    return line if len(line) <= 60 else line[:60].rsplit(" ", 1)[0]


app = typer.Typer(
    help="Benchmarks: each prints its figures.", no_args_is_help=True, rich_markup_mode=None
)


@app.command("env", short_help="World steps/s against bare SUMO steps/s, per map.")
@cli_errors
def bench_env(
    maps_: Annotated[list[str] | None, typer.Argument(metavar="[MAP]...")] = None,
    steps: Annotated[int, typer.Option(help="Steps timed per round.")] = 300,
    rounds: Annotated[int, typer.Option(help="Alternating rounds per map.")] = 3,
    detail: Annotated[
        list[str] | None, typer.Option(help="Detail levels to time (default: full and agents).")
    ] = None,
    profile: Annotated[
        bool, typer.Option(help="Print where one world step and one recorded step spend time.")
    ] = False,
    ceiling: Annotated[
        bool,
        typer.Option(
            help="Also time the libsumo calls a step makes besides simulationStep(), and the "
            "ratio the world would reach with no Python of its own (one more pass)."
        ),
    ] = False,
) -> None:
    """World steps/s against bare simulationStep() steps/s, same map and vehicles."""
    from pepcrl_tools.bench.env import bench_map

    names = maps_ or ["grid3x3", "grid4x5", "city"]
    if profile:
        _profile_tables(maps_ or ["grid3x3"], steps, detail or ["agents"], rounds)
        return
    table = Table(title="bench env: world vs bare libsumo (same map, vehicles and steps)")
    cols: tuple[str, ...] = (
        "map",
        "detail",
        "background",
        "world steps/s",
        "bare steps/s",
        "ratio",
        "separate bare run",
        "vehicles",
    )
    if ceiling:
        cols += ("libsumo besides the step (us)", "ceiling")
    for col in cols:
        table.add_column(col, justify="right")
    for name, level in [(n, d) for n in names for d in (detail or ["full", "agents"])]:
        try:
            r = bench_map(name, steps=steps, rounds=rounds, detail=level)
        except Exception as exc:  # a map that is not built yet is reported, not fatal
            if type(exc).__name__ not in ("NetworkError", "MapBuildError"):
                raise
            console.print(f"[yellow]skipped {name}: {exc}")
            continue
        row = [
            r.map_name,
            r.detail,
            str(r.n_background),
            f"{r.world_sps:.0f}",
            f"{r.bare_sps:.0f}",
            f"{r.ratio:.2f}",
            f"{r.separate_bare_sps:.0f}",
            f"{r.vehicles:.0f}",
        ]
        if ceiling:
            from pepcrl_tools.bench.ceiling import libsumo_calls

            c = libsumo_calls(name, steps=steps, rounds=rounds, detail=level)
            row += [f"{c.outside_us:.1f}", f"{c.ceiling:.2f}"]
        table.add_row(*row)
    console.print(table)
    from pepcrl_tools.sim import fastpath

    console.print(f"the world's libsumo reads: {fastpath.status()} (PEPCRL_FASTPATH=auto|on|off)")
    if ceiling:
        console.print(
            "ceiling: simulationStep's share of a step if the world's own Python took no "
            "time (simulationStep / (simulationStep + the other libsumo calls))"
        )


def _profile_tables(names: list[str], steps: int, details: list[str], rounds: int) -> None:
    from pepcrl_tools.bench.env import profile_map

    runs = [(n, d, False) for n in names for d in details] + [(n, "full", True) for n in names]
    for name, level, recorded in runs:
        p = profile_map(name, steps=steps, detail=level, recorded=recorded, rounds=rounds)
        kind = "recorded step (world + writer)" if recorded else "world step"
        table = Table(
            title=f"bench env --profile: {p.map_name}, detail {p.detail}, {kind}, "
            f"{p.total_us:.0f} us/step under cProfile over {p.steps} steps, "
            f"median of {rounds} rounds"
        )
        for col in ("function", "calls/step", "own us/step", "cum us/step", "own %"):
            table.add_column(col, justify="left" if col == "function" else "right")
        for r in p.rows:
            table.add_row(r.function, f"{r.calls_per_step:.1f}", f"{r.own_us:.1f}",
                          f"{r.cum_us:.1f}", f"{r.own_us / p.total_us * 100:.1f}")  # fmt: skip
        console.print(table)


# Benchmarks owned by other modules register themselves here when present.
for _module, _func, _name in (
    ("pepcrl_tools.bench.heuristics", "bench_heuristics", "heuristics"),
    ("pepcrl_tools.bench.record", "bench_record", "record"),
    ("pepcrl_tools.bench.decide", "bench_decide", "decide"),
    ("pepcrl_tools.bench.view", "bench_view", "view"),
    ("pepcrl_tools.bench.report", "bench_report", "report"),
    ("pepcrl_tools.bench.retrain", "bench_retrain", "retrain"),
    ("pepcrl_tools.bench.train", "bench_train", "train"),
):
    try:
        _mod = importlib.import_module(_module)
    except ModuleNotFoundError as _exc:
        if _exc.name != _module:
            raise
        continue
    _fn = getattr(_mod, _func)
    app.command(_name, short_help=_short(_name, _fn))(_fn)
