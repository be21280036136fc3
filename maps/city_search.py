"""Derive the inputs of the ``city`` recipe from a netgenerate random network.

A tool for whoever changes the city recipe; the package never imports it. The city is
netgenerate's random network (``[city.netgenerate]`` in recipes.toml) cut down by
netconvert to a closed downtown:

1. dead-end spurs are removed until every junction joins at least two streets
   (the graph's 2-core), so no street ends in a cul-de-sac;
2. a few streets become one-way (one direction deleted) where the network stays
   strongly connected without turnarounds, at most one per junction;
3. netgenerate draws a road type per directed edge; the reverse edge of each street
   is given its forward edge's type, speed and priority so a street has one limit;
4. traffic lights go where at least three streets meet and the incoming speed
   limits add up to at least ``TLS_MIN_INCOMING_SPEED``; other junctions keep
   netgenerate's priority rule.

Steps 1-3 are written to ``city.patch.edg.xml`` (SUMO's own edge-patch format, read by
netconvert's ``edge-files``); step 4 is printed as the ``tls.set`` list to paste into
recipes.toml. Usage::

    python -m maps.city_search search 1 300     # seeds giving 46 junctions, 100-115 edges
    python -m maps.city_search derive           # rewrite the patch for the recipe's seed
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import maps

N_JUNCTIONS = 46
EDGE_RANGE = (100, 115)
N_ONEWAY = 6
"""Streets made one-way, at most; fewer when the edge count would drop below 106."""
MIN_EDGES_AFTER_ONEWAY = 106
TLS_MIN_INCOMING_SPEED = 55.0
"""m/s summed over a junction's incoming edges; SUMO's own tls.guess default is 69.4."""
PATCH_FILE = "city.patch.edg.xml"


@dataclass(frozen=True)
class RawEdge:
    id: str
    src: str
    dst: str
    type: str
    speed: str
    priority: str


@dataclass(frozen=True)
class CityCut:
    seed: int
    deleted: tuple[str, ...]
    oneway: tuple[str, ...]
    retyped: tuple[RawEdge, ...]
    tls: tuple[str, ...]
    n_junctions: int
    n_edges: int


def _generate(spec: maps.MapSpec, seed: int, work: Path) -> dict[str, RawEdge]:
    options = [(k, str(seed) if k == "seed" else v) for k, v in spec.netgenerate]
    spec = replace(spec, netgenerate=tuple(options))
    maps._run("netgenerate", [*spec.command("netgenerate"), "--output-file=raw.net.xml"], work)
    root = ET.parse(work / "raw.net.xml").getroot()
    edges = {}
    for el in root.iter("edge"):
        if el.get("function") == "internal":
            continue
        lane = el.find("lane")
        assert lane is not None
        edges[el.attrib["id"]] = RawEdge(
            el.attrib["id"],
            el.attrib["from"],
            el.attrib["to"],
            el.get("type", ""),
            lane.attrib["speed"],
            el.get("priority", "-1"),
        )
    return edges


def _strongly_connected(edges: dict[str, RawEdge]) -> bool:
    """Whether every edge reaches every other, turning anywhere but back (no U-turns)."""
    if not edges:
        return False
    leaving: dict[str, list[str]] = defaultdict(list)
    for edge in edges.values():
        leaving[edge.src].append(edge.id)
    succ = {
        edge.id: [f for f in leaving[edge.dst] if edges[f].dst != edge.src]
        for edge in edges.values()
    }
    pred: dict[str, list[str]] = defaultdict(list)
    for edge_id, nexts in succ.items():
        for f in nexts:
            pred[f].append(edge_id)

    def reach(start: str, graph: dict[str, list[str]]) -> int:
        seen, todo = {start}, [start]
        while todo:
            for f in graph[todo.pop()]:
                if f not in seen:
                    seen.add(f)
                    todo.append(f)
        return len(seen)

    start = next(iter(edges))
    return reach(start, succ) == len(edges) == reach(start, pred)


def _two_core(edges: dict[str, RawEdge]) -> tuple[dict[str, RawEdge], list[str]]:
    alive = dict(edges)
    deleted: list[str] = []
    while True:
        neighbours: dict[str, set[str]] = defaultdict(set)
        for e in alive.values():
            neighbours[e.src].add(e.dst)
            neighbours[e.dst].add(e.src)
        dead = {j for j, nb in neighbours.items() if len(nb) < 2}
        if not dead:
            return alive, deleted
        for e in list(alive.values()):
            if e.src in dead or e.dst in dead:
                deleted.append(e.id)
                del alive[e.id]


def _id_key(edge_id: str) -> tuple[int, str]:
    return (len(edge_id), edge_id)


def cut(seed: int) -> CityCut | None:
    """The city cut of netgenerate's network for ``seed``, or None where it does not fit."""
    spec = maps.get_spec("city")
    with tempfile.TemporaryDirectory(prefix="pepcrl-city-") as tmp:
        edges = _generate(spec, seed, Path(tmp))
    alive, deleted = _two_core(edges)
    junctions = {j for e in alive.values() for j in (e.src, e.dst)}
    if len(junctions) != N_JUNCTIONS or not _strongly_connected(alive):
        return None
    if not EDGE_RANGE[0] <= len(alive) <= EDGE_RANGE[1] + N_ONEWAY:
        return None
    oneway: list[str] = []
    touched: set[str] = set()
    pairs = {(e.src, e.dst) for e in alive.values()}
    for edge_id in sorted(alive, key=_id_key):
        if len(oneway) >= N_ONEWAY or len(alive) <= MIN_EDGES_AFTER_ONEWAY:
            break
        e = alive[edge_id]
        # at most one one-way street per junction, so none funnels two of them together
        if (e.dst, e.src) not in pairs or e.src in touched or e.dst in touched:
            continue
        trial = {k: v for k, v in alive.items() if k != edge_id}
        if _strongly_connected(trial):
            alive = trial
            pairs.discard((e.src, e.dst))
            touched |= {e.src, e.dst}
            oneway.append(edge_id)
    if not EDGE_RANGE[0] <= len(alive) <= EDGE_RANGE[1]:
        return None
    retyped = []
    for e in sorted(alive.values(), key=lambda x: _id_key(x.id)):
        fwd = alive.get(e.id[1:]) if e.id.startswith("-") else None
        if fwd is not None and (fwd.type, fwd.speed, fwd.priority) != (e.type, e.speed, e.priority):
            retyped.append(replace(e, type=fwd.type, speed=fwd.speed, priority=fwd.priority))
    final = dict(alive) | {e.id: e for e in retyped}
    incoming: dict[str, float] = defaultdict(float)
    neighbours: dict[str, set[str]] = defaultdict(set)
    for e in final.values():
        incoming[e.dst] += float(e.speed)
        neighbours[e.src].add(e.dst)
        neighbours[e.dst].add(e.src)
    tls = sorted(
        (j for j in junctions if len(neighbours[j]) >= 3 and incoming[j] >= TLS_MIN_INCOMING_SPEED),
        key=_id_key,
    )
    return CityCut(
        seed=seed,
        deleted=tuple(sorted(deleted, key=_id_key)),
        oneway=tuple(oneway),
        retyped=tuple(retyped),
        tls=tuple(tls),
        n_junctions=len(junctions),
        n_edges=len(final),
    )


def write_patch(c: CityCut, path: Path) -> None:
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "",
        f"<!-- Edge patch of the `city` map (netgenerate seed {c.seed}), written by",
        "     `python -m maps.city_search derive`: dead-end spurs and one direction of",
        f"     {len(c.oneway)} one-way streets deleted; reverse edges retyped to match",
        "     their street. -->",
        "<edges>",
    ]
    lines += [f'    <delete id="{i}"/>' for i in sorted({*c.deleted, *c.oneway}, key=_id_key)]
    lines += [
        f'    <edge id="{e.id}" type="{e.type}" speed="{e.speed}" priority="{e.priority}"/>'
        for e in c.retyped
    ]
    lines.append("</edges>")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m maps.city_search")
    sub = parser.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("search", help="list seeds whose cut fits")
    s.add_argument("first", type=int)
    s.add_argument("last", type=int)
    sub.add_parser("derive", help="write the patch for the recipe's seed, print tls.set")
    args = parser.parse_args(argv)
    if args.cmd == "search":
        for seed in range(args.first, args.last + 1):
            c = cut(seed)
            if c is not None:
                print(
                    f"seed {seed}: {c.n_junctions} junctions, {c.n_edges} edges, "
                    f"{len(c.oneway)} one-way, {len(c.tls)} traffic lights",
                    flush=True,
                )
        return 0
    seed = int(dict(maps.get_spec("city").netgenerate)["seed"])
    c = cut(seed)
    if c is None:
        print(f"seed {seed} does not give a fitting city", file=sys.stderr)
        return 1
    write_patch(c, maps.MAPS_DIR / PATCH_FILE)
    print(f"wrote {maps.MAPS_DIR / PATCH_FILE}: {c.n_junctions} junctions, {c.n_edges} edges")
    print('"tls.set" = [' + ", ".join(f'"{j}"' for j in c.tls) + "]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
