"""Derive the inputs of the ``city`` recipe from a netgenerate random network.

A tool for whoever changes the city recipe; the package never imports it. The city is
netgenerate's random network of 46 junctions (``[city.netgenerate]`` in recipes.toml),
dead ends included, made into a downtown by netconvert:

1. dead ends stay (a downtown has cul-de-sacs); vehicles turn around there and only
   there (``no-turnarounds.except-deadend``);
2. a few streets become one-way (one direction deleted) where the network stays
   strongly connected with turnarounds at dead ends only, at most one per junction;
3. netgenerate draws a road type per directed edge; the reverse edge of each street
   is given its forward edge's type, speed and priority so a street has one limit;
4. traffic lights go to the ``N_TLS`` junctions of three or more streets with the
   highest sum of incoming speed limits (ties by id); other junctions keep
   netgenerate's priority rule.

Steps 2-3 are written to ``city.patch.edg.xml`` (SUMO's own edge-patch format, read by
netconvert's ``edge-files``); step 4 is printed as the ``tls.set`` list to paste into
recipes.toml. Usage::

    python -m maps.city_search search 1 300     # seeds that fit (46 junctions, ...)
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
MIN_DEAD_ENDS = 8
EDGE_RANGE = (100, 115)
N_ONEWAY = 6
"""Streets made one-way, at most; fewer when the edge count would drop below the range."""
N_TLS = 7
"""Traffic lights: the real downtown of issue 11 has 7 among 46 junctions."""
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
    oneway: tuple[str, ...]
    retyped: tuple[RawEdge, ...]
    tls: tuple[str, ...]
    n_junctions: int
    n_dead_ends: int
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


def _neighbours(edges: dict[str, RawEdge]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = defaultdict(set)
    for e in edges.values():
        out[e.src].add(e.dst)
        out[e.dst].add(e.src)
    return out


def _strongly_connected(edges: dict[str, RawEdge], dead_ends: set[str]) -> bool:
    """Whether every edge reaches every other, turning back only at a dead end."""
    if not edges:
        return False
    leaving: dict[str, list[str]] = defaultdict(list)
    for edge in edges.values():
        leaving[edge.src].append(edge.id)
    succ = {
        edge.id: [f for f in leaving[edge.dst] if edges[f].dst != edge.src or edge.dst in dead_ends]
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


def _id_key(edge_id: str) -> tuple[int, str]:
    return (len(edge_id), edge_id)


def cut(seed: int) -> CityCut | None:
    """The city cut of netgenerate's network for ``seed``, or None where it does not fit."""
    spec = maps.get_spec("city")
    with tempfile.TemporaryDirectory(prefix="pepcrl-city-") as tmp:
        alive = _generate(spec, seed, Path(tmp))
    neighbours = _neighbours(alive)
    dead_ends = {j for j, nb in neighbours.items() if len(nb) == 1}
    if len(neighbours) != N_JUNCTIONS or len(dead_ends) < MIN_DEAD_ENDS:
        return None
    if not _strongly_connected(alive, dead_ends):
        return None
    if not EDGE_RANGE[0] <= len(alive) <= EDGE_RANGE[1] + N_ONEWAY:
        return None
    oneway: list[str] = []
    touched: set[str] = set(dead_ends)
    pairs = {(e.src, e.dst) for e in alive.values()}
    for edge_id in sorted(alive, key=_id_key):
        if len(oneway) >= N_ONEWAY or len(alive) <= EDGE_RANGE[0]:
            break
        e = alive[edge_id]
        # at most one one-way street per junction, none at a dead end
        if (e.dst, e.src) not in pairs or e.src in touched or e.dst in touched:
            continue
        trial = {k: v for k, v in alive.items() if k != edge_id}
        if _strongly_connected(trial, dead_ends):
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
    for e in final.values():
        incoming[e.dst] += float(e.speed)
    streets = _neighbours(final)
    candidates = [j for j in streets if len(streets[j]) >= 3]
    candidates.sort(key=lambda j: (-incoming[j], _id_key(j)))
    tls = sorted(candidates[:N_TLS], key=_id_key)
    if len(tls) < N_TLS:
        return None
    return CityCut(
        seed=seed,
        oneway=tuple(oneway),
        retyped=tuple(retyped),
        tls=tuple(tls),
        n_junctions=len(streets),
        n_dead_ends=len(dead_ends),
        n_edges=len(final),
    )


def write_patch(c: CityCut, path: Path) -> None:
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "",
        f"<!-- Edge patch of the `city` map (netgenerate seed {c.seed}), written by",
        "     `python -m maps.city_search derive`: one direction of",
        f"     {len(c.oneway)} one-way streets deleted; reverse edges retyped to match",
        "     their street. -->",
        "<edges>",
    ]
    lines += [f'    <delete id="{i}"/>' for i in sorted(c.oneway, key=_id_key)]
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
                    f"seed {seed}: {c.n_junctions} junctions ({c.n_dead_ends} dead ends), "
                    f"{c.n_edges} edges, {len(c.oneway)} one-way, {len(c.tls)} traffic lights",
                    flush=True,
                )
        return 0
    seed = int(dict(maps.get_spec("city").netgenerate)["seed"])
    c = cut(seed)
    if c is None:
        print(f"seed {seed} does not give a fitting city", file=sys.stderr)
        return 1
    write_patch(c, maps.MAPS_DIR / PATCH_FILE)
    print(
        f"wrote {maps.MAPS_DIR / PATCH_FILE}: {c.n_junctions} junctions "
        f"({c.n_dead_ends} dead ends), {c.n_edges} edges"
    )
    print('"tls.set" = [' + ", ".join(f'"{j}"' for j in c.tls) + "]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
