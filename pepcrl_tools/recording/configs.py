"""The training configs of ``record --algo A --epochs E``, and ``--set`` overrides.

:func:`training_configs` builds the train, DQN, PN and cognition configs (and a
baseline's own) from ``record``'s options; the ``FAMILY_*`` values are where its
defaults for pepcrl, a-mvp and b-mvp depart from Table II. :func:`apply_overrides`
applies ``--set SECTION.FIELD=VALUE`` with one-line errors for bad values.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pepcrl_tools.errors import UserError
from pepcrl_tools.sim.config import Scenario

# Training defaults of `record --epochs` where they depart from the configs' own defaults
# (Table II's values); README, "Training defaults". The replay and F's learning rate are
# every learner's (a fair Table III); the DQN and PN settings are the PEPCRL family's, and
# the DQN baseline's (agents/dqn.py takes FAMILY_DQN: it is PEPCRL's planner without its
# two contributions).
FAMILY_DQN: dict[str, Any] = {"lr": 1e-3, "tau": 0.01}
"""α 1e-3 (Table II: 1e-4) and τ 0.01 (0.001): offline, 1800 steps at Table II's values
left the TD loss at 181 and the greedy SR at 0.50; at these, SR 0.9."""
COGNITION: dict[str, Any] = {"lr": 1e-3}
"""F's cognition network, the same for every learner (the baselines train it through
their value losses) but those in :data:`COGNITION_BY_ALGO`."""
COGNITION_BY_ALGO: dict[str, dict[str, Any]] = {"ppo": {"lr": 1e-4}}
"""Where a learner's F trains better at its own settings. PPO at F lr 1e-4 against 1e-3,
grid3x3, 100 point-capture episodes each (``experiments/ppo_cognition_lr.sh``, sessions
13 to 15): SR 0.69/0.60 (P6-E3, seed 1), 0.63/0.30 and 0.60/0.30 (P7-E4, seeds 1 and 2;
paired dSR +0.30 [+0.18, +0.42]), 0.63/0.38 and 0.63/0.63 (P8-E5); at 1e-3 its P7-E4
policy always turns left (``experiments/action_shares.py``)."""
FAMILY_PN: dict[str, Any] = {"personal_set_size": 40}
"""Draws into each personalized set (PNConfig's 8 are a few dozen junction transitions)."""
REPLAY_MAX_CAP = 240
"""|G| in entries (one pursuer, one episode) of every learner with replay (all but PPO):
40 episodes at N = 6. The old default, N x episodes per epoch, replaced G wholesale every
epoch; the off-policy baselines kept it until session 14 and learned from the last
epoch's two episodes only."""
REPLAY_LEARN_START = 60
"""Entries in G before Algorithm 1 first runs (5 epochs at N = 6; at most |G|). Waiting
for a full G left the first half of a 40-epoch run untrained while ε decayed."""
ON_POLICY = frozenset({"ppo"})
"""Learners whose G holds exactly one epoch's episodes and is cleared after each update:
|G| is N x episodes per epoch and Algorithm 1 runs every epoch."""
DEFAULT_UPDATES_PER_EPOCH = 100


def training_configs(
    *,
    algo: str,
    epochs: int,
    seed: int,
    scenario: Scenario,
    episodes_per_epoch: int,
    max_cap: int | None,
    updates_per_epoch: int,
    test_episodes: int,
) -> dict[str, Any]:
    from pepcrl_tools.agents import registry
    from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig

    family = not registry.is_baseline(algo)
    replay = algo not in ON_POLICY
    if not replay:  # whatever --max-cap says (README, "PPO, on-policy")
        cap = scenario.n_pursuers * episodes_per_epoch
    elif max_cap is not None:
        cap = max_cap
    else:
        cap = REPLAY_MAX_CAP
    train_cfg = TrainConfig(
        algo=algo,  # type: ignore[arg-type]
        epochs=epochs,
        seed=seed,
        episodes_per_epoch=episodes_per_epoch,
        max_cap=cap,
        learn_start=min(REPLAY_LEARN_START, cap) if replay else 0,
        updates_per_epoch=updates_per_epoch,
        eval_every=1 if test_episodes > 0 else 0,
        eval_episodes=test_episodes,
        checkpoint_every=1,
    )
    dqn_fields = {"eps_decay_epochs": max(1, epochs // 2), **registry.dqn_defaults(algo)}
    if family:
        dqn_fields.update(FAMILY_DQN)
    cfgs: dict[str, Any] = {
        "train": train_cfg,
        # ε falls linearly over the first half of the run, then stays at eps_end
        "dqn": DQNConfig(**dqn_fields),
        "pn": PNConfig(**(FAMILY_PN if family else {})),
        "cognition": CognitionConfig(**{**COGNITION, **COGNITION_BY_ALGO.get(algo, {})}),
    }
    if registry.is_baseline(algo):
        cfgs["algo"] = registry.config_class(algo)()  # the baseline's own settings
    return cfgs


def command_configs(args: Sequence[str]) -> dict[str, Any]:
    """The training configs that a ``record`` training command line (a sweep cell's)
    resolves to with today's defaults: its --scenario, --algo, --epochs, --seed,
    --episodes-per-epoch, --updates-per-epoch, --test-episodes, --max-cap and --set."""
    opts: dict[str, str] = {}
    sets: list[str] = []
    items = list(args)
    for flag, value in zip(items, items[1:], strict=False):
        if flag == "--set":
            sets.append(value)
        elif flag.startswith("--"):
            opts[flag] = value
    cfgs = training_configs(
        algo=opts["--algo"],
        epochs=int(opts.get("--epochs", "1")),
        seed=int(opts.get("--seed", "0")),
        scenario=Scenario.parse(opts.get("--scenario", "P6-E3")),
        episodes_per_epoch=int(opts.get("--episodes-per-epoch", "2")),
        max_cap=int(opts["--max-cap"]) if "--max-cap" in opts else None,
        updates_per_epoch=int(opts.get("--updates-per-epoch", str(DEFAULT_UPDATES_PER_EPOCH))),
        test_episodes=int(opts.get("--test-episodes", "1")),
    )
    return apply_overrides(cfgs, sets)


def stored_configs(manifest: dict[str, Any], where: str) -> dict[str, Any]:
    """The training configs a run's manifest holds (train, dqn, pn, cognition and a
    baseline's algo), loaded as the run was recorded; one-line errors name ``where``."""
    from pepcrl_tools.agents import registry
    from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig

    classes: dict[str, Any] = {
        "train": TrainConfig,
        "dqn": DQNConfig,
        "pn": PNConfig,
        "cognition": CognitionConfig,
    }
    if "algo_config" in manifest:
        classes["algo"] = registry.config_class(str(manifest["algo"]))
    lacking = [f"{k}_config" for k in classes if not isinstance(manifest.get(f"{k}_config"), dict)]
    if lacking:
        raise UserError(f"{where}: no {lacking[0]}; not a training run's manifest")
    try:
        return {k: classes[k].from_dict(manifest[f"{k}_config"]) for k in classes}
    except (TypeError, ValueError, AttributeError) as exc:
        raise UserError(f"{where}: a config that does not load: {exc}") from None


def config_differences(run: dict[str, Any], today: dict[str, Any]) -> list[str]:
    """'SECTION.FIELD: A (the run) against B (today)' for every field whose value differs
    between two sets of training configs (fields a run predates take their legacy value)."""
    import dataclasses

    out = []
    for section in sorted(set(run) | set(today)):
        a, b = run.get(section), today.get(section)
        if a is None or b is None:
            out.append(f"{section}: {'none' if a is None else 'some'} in the run, "
                       f"{'none' if b is None else 'some'} today")  # fmt: skip
            continue
        for f in dataclasses.fields(b):
            va, vb = getattr(a, f.name, None), getattr(b, f.name)
            if va != vb:
                out.append(f"{section}.{f.name}: {va!r} (the run) against {vb!r} (today)")
    return out


def _parse_value(raw: str, current: Any, key: str) -> Any:
    """``raw`` as the type of the field's current value (None: 'none' or a number)."""
    text = raw.strip()
    if text.lower() == "none":
        return None
    try:
        if isinstance(current, bool):
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return text.lower() in ("true", "1", "yes")
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float) or current is None:
            return float(text)
        if isinstance(current, tuple):
            return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        kinds = {bool: "true or false", int: "an integer", tuple: "comma-separated integers"}
        kind = kinds.get(type(current), "a number")
        raise UserError(f"--set {key}={raw}: expected {kind}") from None
    return text


_UNIT = ("lam", "eps_start", "eps_end")
"""Fractions the configs do not check themselves (gamma, tau and beta0 they do)."""


def _check_value(key: str, raw: str, name: str, value: Any, default: Any) -> None:
    """What every numeric ``--set`` must satisfy before a config sees it: finite; not
    negative where the default is not; learning rates > 0; fractions in [0, 1]."""
    import math

    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if not math.isfinite(value):
        raise UserError(f"--set {key}={raw}: expected a finite number")
    if (name == "lr" or name.endswith("_lr")) and value <= 0:
        raise UserError(f"--set {key}={raw}: a learning rate must be > 0")
    if name in _UNIT and not 0 <= value <= 1:
        raise UserError(f"--set {key}={raw}: expected a value in [0, 1]")
    if isinstance(default, (int, float)) and default >= 0 and value < 0:
        raise UserError(f"--set {key}={raw}: must be >= 0")


def apply_overrides(cfgs: dict[str, Any], sets: list[str] | None) -> dict[str, Any]:
    """``--set SECTION.FIELD=VALUE`` (repeatable) on the training configs: SECTION is
    train, dqn, pn or cognition; FIELD any field of that config (see ``agents.config``)."""
    import dataclasses

    from pepcrl_tools.sim.config import ConfigError

    out = dict(cfgs)
    for item in sets or []:
        key, sep, raw = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot:
            raise UserError(f"--set {item!r}: expected SECTION.FIELD=VALUE, e.g. dqn.lr=1e-3")
        if section not in out:
            raise UserError(f"--set {key}: unknown section {section!r} ({', '.join(out)})")
        fields = {f.name for f in dataclasses.fields(out[section])}
        if name not in fields:
            raise UserError(
                f"--set {key}: {section} has no field {name!r} ({', '.join(sorted(fields))})"
            )
        value = _parse_value(raw, getattr(out[section], name), key)
        _check_value(key, raw, name, value, getattr(cfgs[section], name))
        try:
            out[section] = dataclasses.replace(out[section], **{name: value})
        except (ConfigError, TypeError, ValueError) as exc:
            raise UserError(f"--set {key}={raw}: {exc}") from None
    return out
