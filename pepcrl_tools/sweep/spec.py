"""A sweep spec: a TOML grid of maps x scenarios x algorithms x seeds x capture rules,
and the cells it expands to.

A cell is one training run (``record --epochs``) followed by the evaluation of its last
checkpoint (``record --checkpoint``); a heuristic's cell is its evaluation alone. A cell
is described by the ``record`` arguments of its two runs, so it runs exactly as a user
would type it, and two cells are the same cell when those arguments are (``--workers``
aside, which never changes a run's result).

The spec's tables (every key optional except the grid's lists)::

    [grid]       maps, scenarios, algorithms, seeds, capture   (lists)
    [world]      max_steps, detail, background
    [train]      epochs, episodes_per_epoch, updates_per_epoch, test_episodes, max_cap,
                 workers, set (record --set items for every training run)
    [eval]       episodes, seed, workers, capture (the rules each cell is evaluated
                 under; default: the cell's own, under which it trains)
    [algorithms.NAME]  set (record --set items for that algorithm's training runs)

``--set KEY=VALUE`` overrides a key of these tables (``train.epochs=2``,
``grid.algorithms=["dqn","ppo"]``, values in TOML syntax); any other ``SECTION.FIELD``
(``dqn.lr=1e-3``, ``algo.clip=0.1``, ``train.deterministic=true``) is passed to every
training run's ``record --set``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pepcrl_tools.sim.config import ConfigError, Scenario

Detail = Literal["full", "agents"]

HEURISTICS = ("random", "greedy")
"""Algorithms that do not learn: their cell is an evaluation run only."""
CAPTURE_RULES = ("swept", "point")
CONFIG_SECTIONS = ("train", "dqn", "pn", "cognition", "algo")
"""Sections of ``record --set`` (the training configs)."""


class SpecError(ConfigError):
    """A spec that cannot be run: a one-line reason."""


@dataclass(frozen=True, kw_only=True)
class TrainPlan:
    """The ``[train]`` table: how every learning cell trains."""

    epochs: int = 100
    """Training epochs (``record --epochs``)."""
    episodes_per_epoch: int = 2
    """Algorithm 2's exploring episodes per epoch."""
    updates_per_epoch: int = 100
    """Gradient steps per agent per Algorithm 1 call."""
    test_episodes: int = 1
    """Greedy test episodes after each epoch (the training curves)."""
    max_cap: int | None = None
    """Capacity of G in entries (None: record's default for the algorithm)."""
    workers: int = 1
    """Processes inside one training run (never changes its result)."""
    sets: tuple[str, ...] = ()
    """``record --set`` items for every training run."""


@dataclass(frozen=True, kw_only=True)
class EvalPlan:
    """The ``[eval]`` table: how every cell's checkpoint (or heuristic) is evaluated."""

    episodes: int = 100
    """Evaluation episodes per cell."""
    seed: int = 7
    """Evaluation seed, the same for every cell, so cells are paired episode by episode."""
    workers: int = 1
    """Processes inside one evaluation run (never changes its result)."""
    captures: tuple[str, ...] | None = None
    """Capture rules every cell is evaluated under, one evaluation run each (None: the
    cell's own rule only). A learning cell still trains under its grid rule, so
    ``capture = ["swept"]`` in [grid] with ``capture = ["swept", "point"]`` here trains
    once and evaluates the checkpoint under both rules."""


@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """A parsed spec: the grid and how each of its cells runs."""

    maps: tuple[str, ...]
    """Standard map names (``maps list``)."""
    scenarios: tuple[str, ...]
    """P{N}-E{M} names."""
    algorithms: tuple[str, ...]
    """Algorithm names as ``record --algo`` takes them."""
    seeds: tuple[int, ...]
    """Training seeds (a heuristic's cell ignores them but for its identity)."""
    captures: tuple[str, ...] = ("swept",)
    """Capture rules, swept and/or point; a cell trains and evaluates under its rule."""
    max_steps: int = 800
    """Step limit st of every episode."""
    detail: Detail = "agents"
    """What each step logs: full, or agents (no background positions)."""
    background: int | None = None
    """Background vehicles (None: each map's own count)."""
    train: TrainPlan = field(default_factory=TrainPlan)
    """The ``[train]`` table."""
    eval: EvalPlan = field(default_factory=EvalPlan)
    """The ``[eval]`` table."""
    algo_sets: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """(algorithm, ``record --set`` items) from ``[algorithms.NAME]`` tables."""

    def cells(self) -> list[Cell]:
        """Every cell of the grid, in the spec's order (map, scenario, algorithm, seed,
        capture rule; heuristics once per seed)."""
        out = []
        for m in self.maps:
            for sc in self.scenarios:
                for algo in self.algorithms:
                    for seed in self.seeds:
                        for rule in self.captures:
                            out.append(self._cell(m, sc, algo, seed, rule))
        return out

    def _cell(self, map_name: str, scenario: str, algo: str, seed: int, rule: str) -> Cell:
        world = ["--map", map_name, "--scenario", scenario, "--capture", rule,
                 "--detail", self.detail, "--max-steps", str(self.max_steps)]  # fmt: skip
        if self.background is not None:
            world += ["--background", str(self.background)]
        train: tuple[str, ...] | None = None
        if algo not in HEURISTICS:
            t = self.train
            args = ["record", *world, "--algo", algo, "--epochs", str(t.epochs),
                    "--seed", str(seed), "--episodes-per-epoch", str(t.episodes_per_epoch),
                    "--updates-per-epoch", str(t.updates_per_epoch),
                    "--test-episodes", str(t.test_episodes)]  # fmt: skip
            if t.max_cap is not None:
                args += ["--max-cap", str(t.max_cap)]
            for item in (*t.sets, *dict(self.algo_sets).get(algo, ())):
                args += ["--set", item]
            train = tuple(args)
        evaluate = ["record", *world, "--episodes", str(self.eval.episodes),
                    "--seed", str(self.eval.seed)]  # fmt: skip
        if train is None:
            evaluate += ["--algo", algo]
        return Cell(
            map_name=map_name,
            scenario=scenario,
            algo=algo,
            seed=seed,
            capture=rule,
            train_args=train,
            eval_args=tuple(evaluate),
            epochs=self.train.epochs if train is not None else 0,
            train_workers=self.train.workers,
            eval_workers=self.eval.workers,
            # empty: the cell's own rule (as cells from before [eval] capture)
            eval_rules=() if self.eval.captures in (None, (rule,)) else self.eval.captures,
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True, kw_only=True)
class Cell:
    """One experiment: a training run and its evaluation (a heuristic: the evaluation)."""

    map_name: str
    """Standard map name."""
    scenario: str
    """P{N}-E{M}."""
    algo: str
    """Algorithm name."""
    seed: int
    """Training seed."""
    capture: str
    """Capture rule of both runs."""
    train_args: tuple[str, ...] | None
    """``record`` arguments of the training run without ``--out`` and ``--workers``
    (None: a heuristic, nothing to train)."""
    eval_args: tuple[str, ...]
    """``record`` arguments of the evaluation without ``--out``, ``--checkpoint`` and
    ``--workers``."""
    epochs: int
    """Training epochs (0 for a heuristic)."""
    train_workers: int = 1
    """``--workers`` of the training run."""
    eval_workers: int = 1
    """``--workers`` of the evaluation run."""
    eval_rules: tuple[str, ...] = ()
    """Capture rules the cell is evaluated under, one run each (empty: its own rule).
    ``eval_args`` holds the cell's own rule; :meth:`eval_args_for` gives the others."""

    @property
    def rules(self) -> tuple[str, ...]:
        """The capture rules of the cell's evaluation runs."""
        return self.eval_rules or (self.capture,)

    def eval_args_for(self, rule: str) -> tuple[str, ...]:
        """``eval_args`` with ``--capture`` set to ``rule``."""
        args = list(self.eval_args)
        args[args.index("--capture") + 1] = rule
        return tuple(args)

    @property
    def id(self) -> str:
        """The cell's folder stem in the sweep folder, e.g. ``grid3x3_P6-E3_dqn_swept_s0``."""
        return f"{self.map_name}_{self.scenario}_{self.algo}_{self.capture}_s{self.seed}"

    @property
    def fingerprint(self) -> str:
        """sha256 (16 hex digits) of what decides the cell's result: its commands (the
        evaluation rules only where they are not just the cell's own, so a cell of a
        spec from before ``[eval] capture`` keeps its fingerprint)."""
        parts: list[Any] = [self.train_args, self.eval_args]
        if self.rules != (self.capture,):
            parts.append(list(self.rules))
        return hashlib.sha256(json.dumps(parts).encode()).hexdigest()[:16]

    @property
    def learns(self) -> bool:
        return self.train_args is not None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if self.rules == (self.capture,):
            del d["eval_rules"]  # as manifests from before the field
        d["id"] = self.id
        d["fingerprint"] = self.fingerprint
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Cell:
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw["train_args"] = tuple(kw["train_args"]) if kw.get("train_args") else None
        kw["eval_args"] = tuple(kw["eval_args"])
        kw["eval_rules"] = tuple(kw.get("eval_rules") or ())
        return cls(**kw)


# --------------------------------------------------------------------------- parsing

_GRID: dict[str, type] = {
    "maps": str, "scenarios": str, "algorithms": str, "seeds": int, "capture": str,
}  # fmt: skip
_WORLD: dict[str, type] = {"max_steps": int, "detail": str, "background": int}
_TRAIN: dict[str, type] = {"epochs": int, "episodes_per_epoch": int, "updates_per_epoch": int,
          "test_episodes": int, "max_cap": int, "workers": int, "set": list}  # fmt: skip
_EVAL: dict[str, type] = {"episodes": int, "seed": int, "workers": int, "capture": list}
_TABLES: dict[str, dict[str, type]] = {
    "grid": _GRID, "world": _WORLD, "train": _TRAIN, "eval": _EVAL,
}  # fmt: skip


def load_spec(path: Path, overrides: list[str] | None = None) -> SweepSpec:
    """Read a spec file and apply ``--set`` overrides; SpecError names the problem."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SpecError(f"{path}: no such spec file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: not a valid TOML file ({exc})") from None
    return parse_spec(raw, overrides, where=str(path))


def parse_spec(
    raw: dict[str, Any], overrides: list[str] | None = None, *, where: str = "spec"
) -> SweepSpec:
    """A spec from its TOML tables (see the module doc) and ``--set`` overrides."""
    raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in raw.items()}
    for name in raw:
        if name not in (*_TABLES, "algorithms"):
            known = ", ".join([*_TABLES, "algorithms"])
            raise SpecError(f"{where}: unknown table [{name}] (known: {known})")
    passed: list[str] = []
    for item in overrides or []:
        _override(raw, item, passed)
    for table, keys in _TABLES.items():
        got = raw.setdefault(table, {})
        if not isinstance(got, dict):
            raise SpecError(f"{where}: {table} must be a table")
        for key in got:
            if key not in keys:
                raise SpecError(f"{where}: [{table}] has no key {key!r} (known: {', '.join(keys)})")
    grid = raw["grid"]
    for key in ("maps", "scenarios", "algorithms", "seeds"):
        if key not in grid:
            raise SpecError(f"{where}: [grid] needs {key} (a list)")
    lists = {k: _list(grid, k, t, where) for k, t in _GRID.items() if k in grid}
    captures = lists.get("capture", ["swept"])
    for rule in captures:
        if rule not in CAPTURE_RULES:
            raise SpecError(f"{where}: capture rule {rule!r}: expected swept or point")
    for sc in lists["scenarios"]:
        try:
            Scenario.parse(sc)
        except ConfigError as exc:
            raise SpecError(f"{where}: {exc}") from None
    lists["scenarios"] = [Scenario.parse(s).name for s in lists["scenarios"]]
    _check_maps(lists["maps"], where)
    _check_algorithms(lists["algorithms"], where)
    if any(s < 0 for s in lists["seeds"]):
        raise SpecError(f"{where}: seeds must be >= 0")
    for key in ("maps", "scenarios", "algorithms", "seeds"):
        values = lists[key]
        if len(set(values)) != len(values):
            raise SpecError(f"{where}: [grid] {key} lists a value twice")
    world = {k: _scalar(raw["world"], k, t, where) for k, t in _WORLD.items() if k in raw["world"]}
    if world.get("detail", "agents") not in ("full", "agents"):
        raise SpecError(f"{where}: [world] detail {world['detail']!r}: expected full or agents")
    train_raw = raw["train"]
    train = {k: _scalar(train_raw, k, t, where) for k, t in _TRAIN.items()
             if k in train_raw and k != "set"}  # fmt: skip
    sets = tuple(_sets(train_raw.get("set", []), f"{where}: [train] set")) + tuple(passed)
    evaluation: dict[str, Any] = {k: _scalar(raw["eval"], k, t, where) for k, t in _EVAL.items()
                                  if k in raw["eval"] and k != "capture"}  # fmt: skip
    if "capture" in raw["eval"]:
        rules = _list(raw["eval"], "capture", str, where, "eval")
        for rule in rules:
            if rule not in CAPTURE_RULES:
                raise SpecError(f"{where}: [eval] capture rule {rule!r}: expected swept or point")
        if len(set(rules)) != len(rules):
            raise SpecError(f"{where}: [eval] capture lists a rule twice")
        evaluation["captures"] = tuple(rules)
    algo_sets = []
    for name, table in (raw.get("algorithms") or {}).items():
        if not isinstance(table, dict) or set(table) - {"set"}:
            raise SpecError(f"{where}: [algorithms.{name}] takes only set = [...]")
        if name not in lists["algorithms"]:
            continue  # settings of an algorithm this grid does not run
        algo_sets.append(
            (name, tuple(_sets(table.get("set", []), f"{where}: [algorithms.{name}]")))
        )
    try:
        spec = SweepSpec(
            maps=tuple(lists["maps"]),
            scenarios=tuple(lists["scenarios"]),
            algorithms=tuple(lists["algorithms"]),
            seeds=tuple(lists["seeds"]),
            captures=tuple(captures),
            train=TrainPlan(**train, sets=sets),
            eval=EvalPlan(**evaluation),
            algo_sets=tuple(algo_sets),
            **world,
        )
    except TypeError as exc:
        raise SpecError(f"{where}: {exc}") from None
    _check_numbers(spec, where)
    return spec


def _override(raw: dict[str, Any], item: str, passed: list[str]) -> None:
    key, sep, value = item.partition("=")
    table, dot, name = key.strip().partition(".")
    if not sep or not dot or not name:
        raise SpecError(f"--set {item!r}: expected SECTION.FIELD=VALUE, e.g. train.epochs=2")
    name = name.strip()
    if table in _TABLES and (name in _TABLES[table] or table != "train"):
        if name not in _TABLES[table]:
            known = ", ".join(_TABLES[table])
            raise SpecError(f"--set {key}: [{table}] has no key {name!r} (known: {known})")
        raw.setdefault(table, {})[name] = _toml_value(value.strip())
        return
    if table in CONFIG_SECTIONS:
        passed.append(f"{table}.{name}={value.strip()}")
        return
    known = ", ".join([*_TABLES, *CONFIG_SECTIONS[1:]])
    raise SpecError(f"--set {key}: unknown section {table!r} (known: {known})")


def _toml_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def _list(
    table: dict[str, Any], key: str, kind: type, where: str, name: str = "grid"
) -> list[Any]:
    value = table[key]
    if not isinstance(value, list):
        value = [value]
    if not value:
        raise SpecError(f"{where}: [{name}] {key} is empty")
    for v in value:
        if not isinstance(v, kind) or isinstance(v, bool):
            raise SpecError(f"{where}: [{name}] {key}: {v!r} is not a {kind.__name__}")
    return value


def _scalar(table: dict[str, Any], key: str, kind: type, where: str) -> Any:
    v = table[key]
    if not isinstance(v, kind) or isinstance(v, bool):
        raise SpecError(f"{where}: {key} = {v!r}: expected a {kind.__name__}")
    return v


def _sets(items: Any, where: str) -> list[str]:
    if not isinstance(items, list) or not all(isinstance(s, str) for s in items):
        raise SpecError(f"{where}: set must be a list of 'SECTION.FIELD=VALUE' strings")
    for s in items:
        key, sep, _ = s.partition("=")
        section, dot, _name = key.partition(".")
        if not sep or not dot or section.strip() not in CONFIG_SECTIONS:
            raise SpecError(
                f"{where}: {s!r}: expected SECTION.FIELD=VALUE with SECTION one of "
                f"{', '.join(CONFIG_SECTIONS)}"
            )
    return [s.strip() for s in items]


def _check_maps(names: list[str], where: str) -> None:
    import maps

    for name in names:
        if name not in maps.MAP_NAMES:
            raise SpecError(
                f"{where}: unknown map {name!r}; known maps: {', '.join(maps.MAP_NAMES)}"
            )


def known_algorithms() -> tuple[str, ...]:
    from pepcrl_tools.agents.registry import BASELINES

    return (*HEURISTICS, "pepcrl", "a-mvp", "b-mvp", *BASELINES)


def _check_algorithms(names: list[str], where: str) -> None:
    known = known_algorithms()
    for name in names:
        if name not in known:
            raise SpecError(f"{where}: unknown algorithm {name!r}; known: {', '.join(known)}")


def _check_numbers(spec: SweepSpec, where: str) -> None:
    t, e = spec.train, spec.eval
    checks = [
        (spec.max_steps >= 1, "[world] max_steps must be >= 1"),
        (spec.background is None or spec.background >= 0, "[world] background must be >= 0"),
        (t.epochs >= 1, "[train] epochs must be >= 1"),
        (t.episodes_per_epoch >= 1, "[train] episodes_per_epoch must be >= 1"),
        (t.updates_per_epoch >= 1, "[train] updates_per_epoch must be >= 1"),
        (t.test_episodes >= 0, "[train] test_episodes must be >= 0"),
        (t.max_cap is None or t.max_cap >= 1, "[train] max_cap must be >= 1"),
        (t.workers >= 1 and e.workers >= 1, "workers must be >= 1"),
        (e.episodes >= 1, "[eval] episodes must be >= 1"),
        (e.seed >= 0, "[eval] seed must be >= 0"),
    ]
    for ok, message in checks:
        if not ok:
            raise SpecError(f"{where}: {message}")
