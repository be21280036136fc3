"""Hand-written SUMO network XML for parser-level tests (no SUMO needed)."""

from __future__ import annotations

from pathlib import Path

JUNCTIONS = {"A": (0, 0), "B": (100, 0), "C": (200, 0), "N": (100, 100), "S": (100, -100)}


def star_net(
    connections: list[tuple[str, str, str]],
    edges: list[str] | None = None,
    junctions: dict[str, tuple[float, float]] | None = None,
) -> str:
    """A star around junction B; edges are named by their end junctions ('AB' = A to B).

    ``connections`` are (from edge, to edge, SUMO dir letter)."""
    junctions = junctions or JUNCTIONS
    edges = edges or ["AB", "BA", "BC", "CB", "BN", "NB", "BS", "SB"]
    out = ['<?xml version="1.0" encoding="UTF-8"?>', '<net version="1.20">']
    for e in edges:
        (x0, y0), (x1, y1) = junctions[e[0]], junctions[e[1]]
        length = ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
        out.append(f'  <edge id="{e}" from="{e[0]}" to="{e[1]}" priority="1">')
        out.append(
            f'    <lane id="{e}_0" index="0" speed="20.00" length="{length:.2f}" '
            f'shape="{x0},{y0} {x1},{y1}"/>'
        )
        out.append("  </edge>")
    for j, (x, y) in junctions.items():
        out.append(f'  <junction id="{j}" type="priority" x="{x}" y="{y}"/>')
    for frm, to, d in connections:
        out.append(f'  <connection from="{frm}" to="{to}" fromLane="0" toLane="0" dir="{d}"/>')
    out.append("</net>")
    return "\n".join(out) + "\n"


def write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(text)
    return path
