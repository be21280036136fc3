"""Instructions per world step and per part of it, counted by valgrind (issue 17).

On a shared machine a wall-clock figure moves by tens of percent with the load beside
it, and so does CPU time (a virtual machine counts time stolen by its host as running).
An instruction count does not: the same seed runs the same instructions. So a change to
the Python around ``simulationStep`` can be judged here, A against B, while other work
runs. Instructions are not time (SUMO's C++ and Python's interpreter retire them at
different rates), so the world / bare *ratio* of ``bench env`` is still measured by the
clock, on a quiet machine; this counts what a change removed.

The script runs itself under ``valgrind --tool=callgrind``. Every part of a step that
``benchmarks/step_sections.py`` times (its ``SECTIONS``) is wrapped so that callgrind
dumps its counters on entering and on leaving it (a client request from a two-line C
helper built with callgrind's header: gcc and valgrind are needed, nothing else), each
dump labelled with the part that ran since the one before. Summed per label, that is
each part's own count; a part's figure includes the parts inside it. The steps are
``step_sections.py``'s: P6-E3, every pursuer straight, its nearest evader as target
(chosen outside the counted call). "ours" is everything but SUMO's step: this package's
Python, numpy, and the libsumo calls it makes. A dump costs a few thousand instructions
of the part it ends, the same in A and B.

    .venv/bin/python benchmarks/step_instructions.py [MAP] [DETAIL] [STEPS] [PART]

With PART (a label of ``SECTIONS``, e.g. background), only that part is counted and its
callgrind profile (inclusive, function by function) is printed instead.

grid3x3 at detail agents, 30 steps: about a minute of one core.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

_HELPER = (
    "#include <valgrind/callgrind.h>\n"
    "void cg_dump(const char *label) { CALLGRIND_DUMP_STATS_AT(label); }\n"
    "void cg_toggle(void) { CALLGRIND_TOGGLE_COLLECT; }\n"
)
_OUTSIDE, _REST = "outside the step", "rest of step"


def _build_helper(tmp: Path) -> Path:
    src, lib = tmp / "cg.c", tmp / "cg.so"
    src.write_text(_HELPER)
    subprocess.run(["gcc", "-O1", "-shared", "-fPIC", "-o", str(lib), str(src)], check=True)
    return lib


def _count(helper: str, map_name: str, detail: str, steps: int) -> None:
    """The counted run (inside valgrind)."""
    import numpy as np
    from step_sections import SECTIONS

    import maps
    from pepcrl_tools.agents.heuristics import nearest_targets
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
    from pepcrl_tools.sim.world import PursuitWorld

    lib = ctypes.CDLL(helper)
    dump, toggle = lib.cg_dump, lib.cg_toggle
    dump.argtypes = [ctypes.c_char_p]
    stack = [_OUTSIDE.encode()]
    only = os.environ.get("PEPCRL_CG_ONLY")

    def wrap(owner: Any, name: str, label: str) -> None:
        f: Callable[..., Any] = getattr(owner, name)
        tag = label.strip().encode()

        def collected(*a: Any, **k: Any) -> Any:
            toggle()
            try:
                return f(*a, **k)
            finally:
                toggle()

        def counted(*a: Any, **k: Any) -> Any:
            dump(stack[-1])
            stack.append(tag)
            try:
                return f(*a, **k)
            finally:
                dump(stack.pop())

        if only is None:
            setattr(owner, name, counted)
        elif label.strip() == only:
            setattr(owner, name, collected)

    path, n_bg, _ = maps.resolve(map_name)
    sc = Scenario.parse("P6-E3")
    world = PursuitWorld(
        RoadNetwork.from_file(path), sc, SimConfig(detail=detail), n_background=n_bg or 0
    )
    straight = np.ones(sc.n_pursuers, np.int64)
    n = 0
    try:
        frame = world.reset(seed=0)
        for owner, name, label in SECTIONS:  # after the reset: its calls are not counted
            wrap(owner, name, label)
        for _ in range(steps):
            targets = nearest_targets(frame)
            if only is None:
                dump(_OUTSIDE.encode())
                stack.append(_REST.encode())
            frame = world.step(straight, targets)
            if only is None:
                dump(stack.pop())
            n += 1
            if frame.terminated or frame.truncated:
                break
    finally:
        world.close()
    Path(os.environ["PEPCRL_CG_STEPS"]).write_text(str(n))


def _own_counts(folder: Path) -> dict[str, int]:
    """Instructions per dump label, summed over the dump files."""
    out: dict[str, int] = {}
    for f in folder.iterdir():
        text = f.read_text(errors="replace")
        label = re.search(r"^desc: Trigger: Client Request: (.*)$", text, re.M)
        total = re.search(r"^summary: (\d+)$", text, re.M)
        if label and total:
            out[label[1]] = out.get(label[1], 0) + int(total[1])
    return out


def main() -> None:
    map_name = sys.argv[1] if len(sys.argv) > 1 else "grid3x3"
    detail = sys.argv[2] if len(sys.argv) > 2 else "agents"
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 30
    only = sys.argv[4] if len(sys.argv) > 4 else None
    if os.environ.get("PEPCRL_CG_HELPER"):
        _count(os.environ["PEPCRL_CG_HELPER"], map_name, detail, steps)
        return
    for tool in ("valgrind", "gcc"):
        if shutil.which(tool) is None:
            sys.exit(f"step_instructions: {tool} is not on PATH (it needs valgrind and gcc)")
    from step_sections import SECTIONS

    with tempfile.TemporaryDirectory(prefix="pepcrl-cg-") as tmp_s:
        tmp = Path(tmp_s)
        dumps = tmp / "dumps"
        dumps.mkdir()
        env = dict(
            os.environ,
            PEPCRL_CG_HELPER=str(_build_helper(tmp)),
            PEPCRL_CG_STEPS=str(tmp / "steps"),
            PYTHONHASHSEED="0",
        )
        if only is not None:
            env["PEPCRL_CG_ONLY"] = only
        subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                f"--callgrind-out-file={dumps / 'cg.out'}",
                *(["--collect-atstart=no"] if only is not None else []),
                sys.executable,
                __file__,
                map_name,
                detail,
                str(steps),
            ],  # fmt: skip
            check=True,
            env=env,
            stderr=subprocess.DEVNULL,
        )
        n = int((tmp / "steps").read_text())
        if only is not None:  # one part's own profile, function by function
            text = subprocess.run(
                ["callgrind_annotate", "--inclusive=yes", str(dumps / "cg.out")],
                check=True, capture_output=True, text=True,
            ).stdout  # fmt: skip
            print(f"{map_name}, detail {detail}: '{only}' only, {n} steps (inclusive Ir)")
            print(text)
            return
        own = _own_counts(dumps)
    # a part's figure is its own count plus the parts listed (indented) under it
    figures: dict[str, int] = {}
    parent = ""
    for _o, _a, label in SECTIONS:
        key = label.strip()
        figures[label] = own.get(key, 0)
        if label.startswith(" "):
            figures[parent] += own.get(key, 0)
        else:
            parent = label
    figures[_REST] = own.get(_REST, 0)
    total = sum(v for k, v in figures.items() if not k.startswith(" "))
    sumo = figures[SECTIONS[0][2]]
    print(f"{map_name}, detail {detail}: instructions per world step, {n} steps (seed 0)")
    for label, ir in figures.items():
        print(f"  {label:24s} {ir / n:12,.0f}")
    print(f"  {'TOTAL':24s} {total / n:12,.0f}")
    print(f"  {'ours (all but SUMO)':24s} {(total - sumo) / n:12,.0f}")
    print(f"  SUMO's share {sumo / total:.3f}")


if __name__ == "__main__":
    main()
