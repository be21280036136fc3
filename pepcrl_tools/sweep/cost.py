"""What a cell will cost, for ``sweep --dry-run``: episodes, simulated steps, gradient
steps, and CPU seconds at rates for one idle core; ``sweep --dry-run`` sets what a
folder's finished cells took beside their estimate, which is the better guide on a given
machine.

The rates were measured on the 2-core machine while it ran nothing else (session 7):
``bench train`` (env 1.1 ms and decisions 0.4 ms per step, a pepcrl gradient step of
all six pursuers 19 ms; experiments/bench-logs/train-3rounds.log), 100 random episodes
on grid3x3 P6-E3 (64,200 steps in 35 s on 2 workers), and the 80-epoch trainings of
experiments/session_queue.sh (T3OMVP's learner about 0.3 s a step). Each algorithm's
gradient-step rate beside pepcrl's is the ratio measured before (a shared machine, every
rate then about 3x slower).

The estimate's ``steps`` is an upper bound (every episode counted at the step limit);
its seconds count episodes at ``FILL`` of the limit, what training and evaluation
episodes took on average on grid3x3 P6-E3 (a trained pursuit ends sooner, random and
untrained play later)."""

from __future__ import annotations

from dataclasses import dataclass

from pepcrl_tools.sweep.spec import Cell

STEP_S = {"tiny": 0.0004, "grid3x3": 0.0011, "grid4x5": 0.0016, "city": 0.0011}
"""Seconds per simulated 1 s step of one episode under a heuristic, by map (random on
P6-E3 with its background)."""
DECIDE_S = 0.0004
"""Extra seconds per step for a learner's batched decision (all pursuers, one call)."""
DECIDE_S_BY_ALGO = {"t3omvp": {"P6-E3": 0.0024, "P7-E4": 0.0028, "P8-E5": 0.0045}}
"""Where a learner's decision costs more than :data:`DECIDE_S`, by scenario: T3OMVP's
transformer. Unlike the other rates these were taken as the sweep runs, beside a second
cell: session 12's grid3x3 evaluations (100 episodes under each rule) took 465, 573 and
810 s, which is 3.5, 3.9 and 5.7 ms a step at their ATS, less the map's step.
benchmarks/t3omvp_step_ab.sh put it at 0.9-1.1 ms at P6-E3 on one idle core; two
processes of matrix products on the 2-core machine slow each other down about twice as
much as pepcrl's Python does (its cells ran at 0.95x-1.10x the idle rates). A scenario
not listed is scaled from P6-E3's by N (N + M) / 54: N sequences of 2N + 2M tokens."""
GRAD_S = {
    "pepcrl": 0.020, "a-mvp": 0.017, "b-mvp": 0.018, "dqn": 0.004, "ddpg": 0.013,
    "maddpg": 0.018, "td3-dmap": 0.018, "ppo": 0.007, "t3omvp": 0.18,
}  # fmt: skip
"""Seconds per gradient step of all pursuers together (Algorithm 1's inner step), by
algorithm, at P6-E3 (scaled by N / 6 for other scenarios). T3OMVP's: session 9's sweep
cells put its step at about 0.36 s under two workers (they ran at 1.17x to 1.30x the
0.30 s the model had, once its decisions are counted at their own rate); session 10's
table path (``AgentMath.table_q``) halves it: 211-231 ms against 100-105 ms a step on one
idle core (benchmarks/t3omvp_step_ab.sh, log t3omvp-step-ab-session10.log). DDPG's,
MADDPG's and TD3-DMAP's are the mean of the rates fitted to the grid3x3 sweeps of
sessions 13 and 15 (``experiments/cost_fit.py``: 0.013 and 0.013, 0.021 and 0.015, 0.019
and 0.017; the rates before, 0.007, 0.010 and 0.010, put their training runs at 1.18x to
1.32x). The other learners' fits scatter with their episodes' length, which training
shortens, so their rates stay as measured."""
FILL = 0.65
"""Average episode length as a fraction of the step limit (module doc)."""
FILL_BY_ALGO = {"t3omvp": 0.88}
"""Where a learner's episodes run longer: T3OMVP's six grid3x3 evaluations of session 12
averaged 702 steps of 800 (ATS 649-746; SR 0.28-0.45)."""
START_S = 4.0
"""Seconds a ``record`` child needs before its first episode (imports, the map, SUMO)."""


@dataclass(frozen=True, kw_only=True)
class Cost:
    """A cell's estimated work."""

    episodes: int
    """Training, test and evaluation episodes."""
    steps: int
    """Simulated steps, every episode at the step limit (an upper bound)."""
    grad_steps: int
    """Gradient steps (per agent) of the training run."""
    seconds: float
    """CPU seconds at this module's rates: ``train_seconds`` plus the evaluation runs'."""
    train_seconds: float = 0.0
    """Of ``seconds``, the training run's (0 for a heuristic), which a sweep cell's state
    holds as ``train_s`` beside ``eval_s`` once it has run."""

    @property
    def eval_seconds(self) -> float:
        """Of ``seconds``, the evaluation runs' (a sweep cell's state: ``eval_s``)."""
        return self.seconds - self.train_seconds


def _opt(args: tuple[str, ...] | None, name: str, default: int) -> int:
    if not args or name not in args:
        return default
    return int(args[args.index(name) + 1])


def _sets(args: tuple[str, ...] | None) -> dict[str, str]:
    out = {}
    items = list(args or ())
    for i, a in enumerate(items[:-1]):
        if a == "--set":
            key, _, value = items[i + 1].partition("=")
            out[key.strip()] = value.strip()
    return out


def _decide_s(algo: str, scenario: str) -> float:
    """Seconds of one step's decision (:data:`DECIDE_S`, :data:`DECIDE_S_BY_ALGO`)."""
    from pepcrl_tools.sim.config import Scenario

    by = DECIDE_S_BY_ALGO.get(algo)
    if by is None:
        return DECIDE_S
    if scenario in by:
        return by[scenario]
    sc = Scenario.parse(scenario)
    return by["P6-E3"] * sc.n_pursuers * (sc.n_pursuers + sc.n_evaders) / 54


def estimate(cell: Cell) -> Cost:
    """The cell's cost (module doc). ``--set train.FIELD`` overrides are honoured for
    epochs, episodes_per_epoch, updates_per_epoch and eval_episodes."""
    from pepcrl_tools.sim.config import Scenario

    max_steps = _opt(cell.eval_args, "--max-steps", 800)
    n = Scenario.parse(cell.scenario).n_pursuers
    step_s = STEP_S.get(cell.map_name, STEP_S["city"]) * (0.7 + 0.05 * n)
    eval_eps = _opt(cell.eval_args, "--episodes", 1)
    eval_eps *= len(cell.rules)  # one evaluation run per capture rule
    episode_steps = FILL_BY_ALGO.get(cell.algo, FILL) * max_steps  # the average (FILL)
    decide_s = _decide_s(cell.algo, cell.scenario) if cell.learns else 0.0
    seconds = START_S * len(cell.rules) + eval_eps * episode_steps * (step_s + decide_s)
    train_eps = grad = 0
    train_s = 0.0
    if cell.learns:
        t = cell.train_args
        sets = _sets(t)
        epochs = int(sets.get("train.epochs", _opt(t, "--epochs", 1)))
        per_epoch = int(sets.get("train.episodes_per_epoch", _opt(t, "--episodes-per-epoch", 2)))
        tests = int(sets.get("train.eval_episodes", _opt(t, "--test-episodes", 1)))
        updates = int(sets.get("train.updates_per_epoch", _opt(t, "--updates-per-epoch", 100)))
        train_eps = epochs * (per_epoch + tests)
        grad = epochs * updates  # an upper bound: none before G is full
        train_s = START_S + train_eps * episode_steps * (step_s + decide_s)
        train_s += grad * GRAD_S.get(cell.algo, 0.05) * n / 6
    episodes = train_eps + eval_eps
    return Cost(
        episodes=episodes, steps=episodes * max_steps, grad_steps=grad,
        seconds=seconds + train_s, train_seconds=train_s,
    )  # fmt: skip


class SweepClock:
    """The time left of a running sweep, for its progress line: the cost model's
    estimates scaled by the pace of the cells finished so far (actual / estimated
    seconds; 1 before the first), the running cells counted from their start, the rest
    taken longest first by the free workers (:func:`makespan`)."""

    def __init__(self, cells: list[Cell], workers: int) -> None:
        self.workers = workers
        self._est = {c.id: estimate(c).seconds for c in cells}
        # longest_first's order, from the estimates just made (a stable sort: ties keep
        # the spec's order)
        self._queued = sorted(self._est, key=lambda c: -self._est[c])
        self._started: dict[str, float] = {}
        self._spent = self._planned = 0.0

    def start(self, cell_id: str, now: float) -> None:
        if cell_id in self._queued:
            self._queued.remove(cell_id)
        self._started[cell_id] = now

    def finish(self, cell_id: str, now: float) -> None:
        t0 = self._started.pop(cell_id, None)
        if cell_id in self._queued:
            self._queued.remove(cell_id)
        if t0 is not None:
            self._spent += now - t0
            self._planned += self._est[cell_id]

    @property
    def pace(self) -> float:
        return self._spent / self._planned if self._planned > 0 else 1.0

    def left(self, now: float) -> float:
        """Seconds until the last cell ends, at the pace so far. Of the cells started, the
        ``workers`` earliest count as running; any more were only handed out (Ray submits
        every task at once) and wait in the queue at their whole estimate."""
        k = self.pace
        started = sorted(self._started.items(), key=lambda item: item[1])
        running, waiting = started[: self.workers], [c for c, _ in started[self.workers :]]
        busy = [self._est[c] * k - (now - t0) for c, t0 in running]
        queue = sorted(waiting, key=lambda c: -self._est[c]) + self._queued
        return makespan([self._est[c] * k for c in queue], self.workers, busy)


def longest_first(cells: list[Cell]) -> list[Cell]:
    """``cells`` by estimated seconds, the longest first (ties keep the spec's order).

    A pool of K workers that takes cells in this order finishes within 4/3 of the best
    possible time (Graham's bound for longest-processing-time-first); in the spec's order
    a long cell that comes last (T3OMVP's, at the end of a scenario) runs alone while the
    other workers sit idle: grid3x3's 33 cells at 2 workers take 3:29 at this module's rates
    in the spec's order and 3:04 longest first (the bound: 3:03)."""
    return sorted(cells, key=lambda c: -estimate(c).seconds)


def makespan(seconds: list[float], workers: int, busy: list[float] | None = None) -> float:
    """Wall seconds for K workers that each take the next of ``seconds`` (in that order)
    as soon as they are free; ``busy``: seconds each of the first workers still needs
    for the cell it is on."""
    free = [0.0] * max(1, workers)
    for i, b in enumerate((busy or [])[: len(free)]):
        free[i] = max(0.0, b)
    for s in seconds:
        i = free.index(min(free))
        free[i] += s
    return max(free)
