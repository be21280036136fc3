"""The world's per-object libsumo reads, compiled (issue 17): lane counts and BV_t, the
pursuers' and evaders' state, the background vehicles' positions, route-index and
waiting-time polls and new destinations, and the small per-step loops around them.

A world step reads one vehicle count per lane (BV_t), five values per agent and, at
detail ``full``, one position per background vehicle, and polls the background
vehicles' route indices and waiting times: a few hundred getter calls a step. Through
libsumo's Python bindings each call costs two to five times SUMO's own work in it (a
str converted to ``std::string``, SWIG's wrapper, a boxed result). ``_fastpath.cpp`` is a
CPython extension module that calls the same libsumo C++ functions on the same
simulation, one loop per read over ID lists converted once an episode, and writes the
results into numpy buffers whose addresses are found once: the same values, at a
fraction of the cost (``benchmarks/fastpath_reads.py`` times both).

It is compiled on first use against the headers the eclipse-sumo wheel ships and
Python's own, into the cache of :mod:`pepcrl_tools.native` (which also holds the
``PEPCRL_FASTPATH`` switch: ``auto``, ``on`` or ``off``), under a name that also hashes
libsumo's build. It is linked against libsumo's compiled module (``-l:_libsumo.so`` with
its folder as run path), so the dynamic loader resolves its libsumo calls to the copy
Python already loaded, the running simulation, while libsumo's symbols stay local (made
global, they had taken the place of other libraries' own, and a process that recorded
and then used Rerun crashed at exit). Frames and logs are the same either way
(``tests/test_frames_fixture.py`` plays its episodes both ways, ``tests/test_fastpath.py``
compares each read value by value); only the time differs.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np

from pepcrl_tools import native
from pepcrl_tools.native import FastPathError, mode

SOURCE = Path(__file__).with_name("_fastpath.cpp")
ABI = 12
"""What ``abi()`` of a library this module can drive returns."""


def _libsumo_module() -> Path:
    import libsumo._libsumo as raw

    return Path(raw.__file__)


def _include_dir() -> Path:
    import sumo

    return Path(sumo.__file__).parent / "include"


def _open() -> ModuleType:
    include = _include_dir()
    if not (include / "libsumo" / "Lane.h").is_file():
        raise OSError(f"libsumo's headers are not in {include}")
    module = _libsumo_module()
    stat = module.stat()
    # linked against libsumo's compiled module (found by its path, already loaded by
    # Python): the library's libsumo symbols resolve to the simulation already running,
    # and libsumo's symbols stay local to it (made global, they took the place of those
    # of libraries loaded later, and rerun's crashed the process at exit)
    link = [f"-L{module.parent}", f"-l:{module.name}", f"-Wl,-rpath,{module.parent}"]
    target = native.build(
        "fastpath", SOURCE, [include], f"{module}\0{stat.st_size}\0{stat.st_mtime_ns}", link
    )
    lib = native.load("_fastpath", target, ABI)
    return lib


_HELPER = native.Helper(_open, "the compiled reads", "using libsumo's bindings")
_load = _HELPER.load
library = _HELPER.library
"""The compiled module, or None where it is off or cannot be had (``auto``)."""


def status() -> str:
    """One phrase: what the world steps with (``bench env`` prints it)."""
    return _HELPER.status("compiled reads", "bindings")


class LaneIndex:
    """SUMO lane IDs to lane indices (``PursuitWorld._lane_of``) on the C++ side."""

    def __init__(self, lib: ModuleType, lane_of: dict[str, int]) -> None:
        self._lib = lib
        self.handle: int = lib.lane_index(lane_of)

    def __del__(self) -> None:
        handle, self.handle = getattr(self, "handle", 0), 0
        if handle:
            self._lib.free_lane_index(handle)


class Names:
    """SUMO IDs held as ``std::string`` on the C++ side, for the life of this object."""

    def __init__(self, lib: ModuleType, ids: list[str]) -> None:
        self._lib = lib
        self.handle: int = lib.names(ids)
        self.n = len(ids)

    def __del__(self) -> None:
        handle, self.handle = getattr(self, "handle", 0), 0
        if handle:
            self._lib.free_names(handle)


def _address(a: np.ndarray) -> int:
    return int(a.__array_interface__["data"][0])


class Reads:
    """One world's compiled reads; each returns None where an item's getter threw, for
    the caller to redo that read through the bindings (which raise as before)."""

    def __init__(
        self,
        lib: ModuleType,
        lane_ids: list[str],
        target: np.ndarray,
        n_lanes: int,
        lane_of: dict[str, int],
        lane_edge: np.ndarray | None = None,
    ) -> None:
        self._lib = lib
        # each lane's edge (the world's array; :meth:`track_edges` reads it)
        self._lane_edge = np.ascontiguousarray(
            lane_edge if lane_edge is not None else np.zeros(n_lanes), np.int32
        )
        self._lane_edge_ptr = _address(self._lane_edge)
        self._lane_index = LaneIndex(lib, lane_of)
        self._agents: Names | None = None
        self._lanes = Names(lib, lane_ids)
        self._target = np.ascontiguousarray(target, np.int64)
        self._bv = np.zeros(n_lanes, np.int64)
        self._lane_args = (self._lanes.handle, _address(self._target), _address(self._bv), n_lanes)
        self._vehicles: Names | None = None
        self._sorted: Names | None = None
        self._xy = np.zeros(0, np.float32)

    def set_background(
        self, ids: list[str], sorted_ids: list[str], route_len: np.ndarray, ask_from: np.ndarray
    ) -> None:
        """The background vehicles of this episode: by index (route indices, waiting
        times) and in ID order (positions); the world's arrays, by index, of their route
        lengths in edges (read by :meth:`route_due`) and of the tick from which each one's
        waiting time is read again (read and written by :meth:`jam_poll`). Both arrays
        are held, and must stay the ones the world updates in place."""
        assert route_len.dtype == np.int64 and route_len.flags.c_contiguous
        assert ask_from.dtype == np.float64 and ask_from.flags.c_contiguous
        self._route_len, self._ask_from = route_len, ask_from
        self._route_len_ptr, self._ask_from_ptr = _address(route_len), _address(ask_from)
        self._vehicles = Names(self._lib, ids)
        self._sorted = Names(self._lib, sorted_ids)
        self._xy = np.zeros(2 * len(sorted_ids), np.float32)
        self._xy_args = (self._sorted.handle, _address(self._xy))
        # what route_due and jam_poll write (one at a time), at an address found once
        self._out = np.zeros(len(ids), np.int64)
        self._out_ptr = _address(self._out)

    def set_agents(self, ids: list[str]) -> None:
        """The pursuers and evaders of this episode, in frame order."""
        self._agents = Names(self._lib, ids)
        self._agent_lane = np.zeros(len(ids), np.int32)
        self._agent_internal = np.zeros(len(ids), np.uint8)
        self._agent_bv = np.zeros(len(self._bv), np.int16)
        self._agent_args = (
            self._agents.handle,
            self._lane_index.handle,
            _address(self._agent_lane),
            _address(self._agent_internal),
        )
        self._bv_args = (_address(self._bv), len(self._bv), _address(self._agent_bv))
        # the agents' fields of the last read and of the one before, by turns (numpy's
        # __array_interface__, which gives an address, costs more than a read)
        self._fields = (np.zeros(5 * len(ids), np.float32), np.zeros(5 * len(ids), np.float32))
        self._fields_ptr = (_address(self._fields[0]), _address(self._fields[1]))
        self._turn = 0

    def agents(self) -> tuple[list[int], list[int], np.ndarray, np.ndarray] | None:
        """Each agent's lane index (-1: not a counted lane, -2: SUMO has it on no lane),
        whether that lane is junction-internal, a new float32 array of its fields in the
        frame's layout (lane positions, x y pairs, speeds, angles; an agent on no lane
        has zeros there), and a new int16 BV_t: the last :meth:`lane_counts` less the
        agents on each lane, clipped to 0..32767."""
        assert self._agents is not None, "set_agents() first"
        self._turn = turn = 1 - self._turn
        if self._lib.agents(*self._agent_args, self._fields_ptr[turn], *self._bv_args):
            return None
        return (
            self._agent_lane.tolist(),
            self._agent_internal.tolist(),
            self._fields[turn].copy(),
            self._agent_bv.copy(),
        )

    def track_edges(
        self, cur_edge: list[int], prev_edge: list[int], on_internal: list[bool]
    ) -> bool:
        """The world's per-agent edge bookkeeping after the last :meth:`agents` (as
        ``observe.observe`` does it through the bindings): ``on_internal`` and, for an
        agent on a lane of another edge, ``prev_edge`` and ``cur_edge``, in place.
        Returns whether some agent is on no lane."""
        return bool(
            self._lib.track_edges(
                self._agent_args[2], self._agent_args[3], self._lane_edge_ptr,
                cur_edge, prev_edge, on_internal,
            )
        )  # fmt: skip

    def near_capture(
        self,
        n: int,
        rule: str,
        d_min: float,
        length: float,
        substeps: int,
        captured: list[bool] | None = None,
    ) -> bool:
        """May some pursuer be within ``d_min`` of an evader not yet ``captured`` under
        ``rule`` between the last two reads? Both rules computed in C++ on the reads'
        fields, as ``sim.capture`` computes them in numpy but in its own rounding (some
        1e-13 m at these distances), so it says no only where the distance is at least
        d_min plus a micrometre: where it says yes, ``capture_matrix`` decides."""
        assert self._agents is not None
        now, prev = self._fields_ptr[self._turn], self._fields_ptr[1 - self._turn]
        code = 1 if rule == "swept" else 0
        m = self._agents.n - n
        skip = [False] * m if captured is None else captured
        return bool(self._lib.near_capture(now, prev, n, m, code, d_min, length, substeps, skip))

    def lanes(self) -> np.ndarray:
        """A new int32 array of the last read's lane indices."""
        return self._agent_lane.copy()

    def target_distances(self, targets: list[int], *, before: bool = False) -> list[float]:
        """``observe.target_distances`` on the last read's agent fields (``before``: the
        read before it), pursuer n to evader ``targets[n]``."""
        assert self._agents is not None
        turn = 1 - self._turn if before else self._turn
        n = len(targets)
        return self._lib.target_distances(self._fields_ptr[turn], n, self._agents.n - n, targets)

    def xy_lists(
        self, n: int, *, before: bool = False
    ) -> tuple[list[list[float]], list[list[float]]]:
        """The last read's positions (``before``: the read before it) as nested lists,
        pursuers (the first ``n`` agents) and evaders."""
        assert self._agents is not None
        v = self._agents.n
        f = self._fields[1 - self._turn if before else self._turn]
        return f[v : v + 2 * n].reshape(-1, 2).tolist(), f[v + 2 * n : 3 * v].reshape(
            -1, 2
        ).tolist()

    def keep(self, fields: np.ndarray) -> None:
        """The last read's fields as the frame has them (where it kept a missing agent's
        last state): what :meth:`may_capture` compares with the next read's."""
        self._fields[self._turn][:] = fields

    def may_capture(self, n: int, m: int, slack: float) -> bool:
        """:func:`~pepcrl_tools.sim.capture.capture_possible` between the last two reads
        of the agents' fields (:meth:`agents`, as :meth:`keep` left them), with
        ``slack`` = d_min + both lengths."""
        now, prev = self._fields_ptr[self._turn], self._fields_ptr[1 - self._turn]
        return bool(self._lib.may_capture(now, prev, n, m, slack))

    def lane_counts(self) -> np.ndarray | None:
        """Vehicles of every kind per normal lane (a new array)."""
        if self._lib.lane_counts(*self._lane_args):
            return None
        return self._bv.copy()

    def _rows(self, rows: np.ndarray | None) -> tuple[np.ndarray | None, int, int]:
        assert self._vehicles is not None, "set_background() first"
        if rows is None:
            return None, 0, self._vehicles.n
        rows = np.ascontiguousarray(rows, np.int64)
        return rows, _address(rows), len(rows)

    def route_due(self, rows: np.ndarray | None) -> list[int]:
        """Of the background vehicles at ``rows`` (all when None), the positions in
        ``rows`` of those on the last two edges of their route (by ``route_len``)."""
        assert self._vehicles is not None
        keep, ptr, n = self._rows(rows)
        count = self._lib.route_due(
            self._vehicles.handle, ptr or None, n, self._route_len_ptr, self._out_ptr
        )
        del keep
        return self._out[:count].tolist()

    def change_target(self, vehicle: str, edge: str, row: int) -> bool:
        """``vehicle.changeTarget(vehicle, edge)`` and its new route's length in edges
        into ``route_len[row]``; False where either call threw (the route length then
        left as it was), as the world's loop through the bindings has it."""
        slot = self._route_len_ptr + 8 * row
        return self._lib.change_target(vehicle, edge, slot) == 0

    def jam_poll(
        self, rows: np.ndarray | None, tick: int, slack: float, dt: float, jam: float
    ) -> list[int]:
        """The jam fuse's poll (``background.maintain_background``) of the background
        vehicles at ``rows`` (all when None): the rows whose ``ask_from`` has come read
        their waiting time (0.0 for one not driving) and move ``ask_from`` on; returns
        the rows of those that waited ``jam`` seconds or more, in order."""
        assert self._vehicles is not None
        keep, ptr, n = self._rows(rows)
        count = self._lib.jam_poll(
            self._vehicles.handle, ptr or None, n, self._ask_from_ptr, tick, slack, dt, jam,
            self._out_ptr,
        )  # fmt: skip
        del keep
        return self._out[:count].tolist()

    def positions(self) -> np.ndarray | None:
        """(B', 2) float32 positions of the background vehicles on the road, in ID order
        (one SUMO has not inserted yet is left out): a view of a buffer the next call
        overwrites."""
        kept = self._lib.positions(*self._xy_args)
        if kept < 0:
            return None
        return self._xy[: 2 * kept].reshape(-1, 2)


__all__ = ["ABI", "FastPathError", "Names", "Reads", "library", "mode", "status"]
