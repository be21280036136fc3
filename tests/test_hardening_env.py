"""Several PursuitParallelEnv in one process: each one past the first runs its world in
a worker process of its own, so PettingZoo's ``parallel_seed_test`` passes and two envs
step side by side with the frames each would give alone."""

from __future__ import annotations

import numpy as np
import pytest

import maps
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.env import PursuitParallelEnv

SC = Scenario.parse("P3-E1")


@pytest.fixture(scope="module")
def tiny() -> tuple[RoadNetwork, int]:
    path, n_bg, _ = maps.resolve("tiny")
    return RoadNetwork.from_file(path), int(n_bg or 0)


def _env(tiny, **kw) -> PursuitParallelEnv:  # type: ignore[no-untyped-def]
    net, n_bg = tiny
    return PursuitParallelEnv(net, SC, SimConfig(max_steps=60), n_background=n_bg, **kw)


def test_parallel_seed_test(tiny) -> None:  # type: ignore[no-untyped-def]
    from pettingzoo.test import parallel_seed_test

    made: list[PursuitParallelEnv] = []

    def make() -> PursuitParallelEnv:
        made.append(_env(tiny))
        return made[-1]

    parallel_seed_test(make, num_cycles=60)
    assert [e.world_process for e in made] == ["inline", "worker"]


def _episode(env: PursuitParallelEnv, seed: int, steps: int = 40) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [np.concatenate([obs[a] for a in env.possible_agents])]
    for _ in range(steps):
        if not env.agents:
            break
        acts = {a: int(rng.integers(3)) for a in env.agents}
        obs, rewards, _t, _tr, _i = env.step(acts)
        out.append(np.concatenate([obs[a] for a in env.possible_agents]
                                  + [np.array(list(rewards.values()), np.float32)]))  # fmt: skip
    return out


def test_two_envs_step_side_by_side_as_each_would_alone(tiny) -> None:  # type: ignore[no-untyped-def]
    alone = _env(tiny)
    try:
        want = {seed: _episode(alone, seed) for seed in (5, 8)}
    finally:
        alone.close()
    a, b = _env(tiny), _env(tiny)
    try:
        assert (a.world_process, b.world_process) == ("inline", "worker")
        obs_a, _ = a.reset(seed=5)
        obs_b, _ = b.reset(seed=8)
        got = {5: [np.concatenate([obs_a[k] for k in a.possible_agents])],
               8: [np.concatenate([obs_b[k] for k in b.possible_agents])]}  # fmt: skip
        rngs = {5: np.random.default_rng(5), 8: np.random.default_rng(8)}
        for _ in range(40):  # interleaved: a step of one, then a step of the other
            for seed, env in ((5, a), (8, b)):
                if not env.agents:
                    continue
                acts = {k: int(rngs[seed].integers(3)) for k in env.agents}
                obs, rewards, _t, _tr, _i = env.step(acts)
                got[seed].append(np.concatenate([obs[k] for k in env.possible_agents]
                                 + [np.array(list(rewards.values()), np.float32)]))  # fmt: skip
        for seed in (5, 8):
            assert len(got[seed]) == len(want[seed])
            for x, y in zip(got[seed], want[seed], strict=True):
                np.testing.assert_array_equal(x, y)
        assert not np.array_equal(got[5][-1], got[8][-1])
    finally:
        a.close()
        b.close()


def test_a_worker_world_ends_with_its_env(tiny) -> None:  # type: ignore[no-untyped-def]
    env = _env(tiny, world_process="worker")
    proc = env.world._proc
    env.reset(seed=1)
    env.close()
    proc.join(5)
    assert not proc.is_alive()
    with pytest.raises(ValueError):
        _env(tiny, world_process="elsewhere")  # type: ignore[arg-type]
