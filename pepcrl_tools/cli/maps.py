"""``pepcrl-tools maps``: list the standard maps, or regenerate them from their recipe."""

from __future__ import annotations

import filecmp
import tempfile
from collections import Counter
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

import maps as standard_maps
from pepcrl_tools.cli.common import cli_errors, console, fail
from pepcrl_tools.sim.network import RoadNetwork

app = typer.Typer(
    help="The standard maps: list them, or rebuild them with SUMO's netgenerate.",
    no_args_is_help=True,
    rich_markup_mode=None,
)

_TYPE_SHORT = {"traffic_light": "TL", "priority": "prio", "dead_end": "dead end"}


def _junction_summary(types: list[str]) -> str:
    counts = Counter(types)
    return ", ".join(f"{n} {_TYPE_SHORT.get(t, t)}" for t, n in counts.most_common())


def _speed_summary(net: RoadNetwork) -> str:
    speeds = sorted({round(ln.speed, 2) for ln in net.lanes})
    if len(speeds) == 1:
        return f"{speeds[0]:.4g}"
    return f"{speeds[0]:.3g}-{speeds[-1]:.3g}"


@app.command("list", short_help="Size, speeds, junction types and traffic of each map.")
@cli_errors
def list_maps() -> None:
    """Print each standard map's size, speeds, junction types and background traffic."""
    table = Table(
        title="standard maps",
        box=box.SIMPLE_HEAD,
        padding=(0, 1),
        caption="junct.: junctions; dead: dead ends (junctions joined to one other); edges: "
        "directed normal edges; block: block length (m); bg: background vehicles kept on the map",
    )
    for column in ("map", "junct.", "dead", "edges", "lanes", "m/s", "block", "bg"):
        table.add_column(column, justify="left" if column == "map" else "right", no_wrap=True)
    # one line per map at 80 columns: the cells are short, never wrapped
    table.add_column("junction types", no_wrap=True)
    notes = []
    for name in standard_maps.MAP_NAMES:
        spec = standard_maps.get_spec(name)
        net = RoadNetwork.from_file(standard_maps.net_path(name))
        table.add_row(
            name,
            str(net.n_junctions),
            str(len(net.dead_ends())),
            str(net.n_edges),
            str(net.n_lanes),
            _speed_summary(net),
            "-" if spec.block_length is None else f"{spec.block_length:g}",
            str(spec.n_background),
            _junction_summary(net.junction_types),
        )
        notes.append(f"[bold]{name}[/]: {spec.description}")
    # one line per map at 80 columns, whatever columns are added: one space between
    # columns, none at the edges, and the junction types under a short header
    table.pad_edge = False
    table.collapse_padding = True
    table.columns[-1].header = "types"
    console.print(table)
    for note in notes:
        console.print(note, highlight=False)


@app.command("build", short_help="Regenerate maps from maps/recipes.toml with netgenerate.")
@cli_errors
def build_maps(
    names: Annotated[
        list[str] | None,
        typer.Argument(metavar="NAME", help="Maps to build (default: all).", show_default=False),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            file_okay=False,
            help="Write the .net.xml files into this folder instead of the maps package.",
        ),
    ] = None,
    check: Annotated[
        bool,
        typer.Option(
            "--check",
            help="Build into a scratch folder and compare bytes with the committed files; "
            "exit 1 if any differs.",
        ),
    ] = False,
) -> None:
    """Regenerate maps from maps/recipes.toml with the eclipse-sumo wheel's netgenerate."""
    selected = list(names) if names else list(standard_maps.MAP_NAMES)
    for name in selected:
        standard_maps.get_spec(name)  # unknown names fail before anything is built
    if check:
        if out is not None:
            fail("--check and --out cannot be combined")
        with tempfile.TemporaryDirectory(prefix="pepcrl-maps-check-") as tmp:
            built = standard_maps.build(selected, out_dir=Path(tmp))
            differ = [
                p.name
                for p, name in zip(built, selected, strict=True)
                if not standard_maps.net_path(name).is_file()
                or not filecmp.cmp(p, standard_maps.net_path(name), shallow=False)
            ]
        for name in selected:
            mark = "[red]differs[/]" if f"{name}.net.xml" in differ else "[green]identical[/]"
            console.print(f"{name}: {mark}")
        if differ:
            raise typer.Exit(code=1)
        return
    for path in standard_maps.build(selected, out_dir=out):
        console.print(f"built {path}")
