"""Every range check of the learners' configs at its edges (issue 12, must-show 6: the gap
sessions 9 and 10 named in mutmut's survivors, ``<`` against ``<=`` and ``or`` against
``and`` in the ``__post_init__`` checks): the edge value a range includes is accepted,
the one beside it is refused with the field's own message, and each field of a joint
check is refused on its own."""

from __future__ import annotations

import pytest

from pepcrl_tools.agents.baseline import BaselineConfig
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.sim.config import ConfigError

TINY = 1e-9

ACCEPTED = [
    (CognitionConfig, {"n_heads": 1}), (CognitionConfig, {"key_dim": 1}),
    (CognitionConfig, {"feature_dim": 1}), (CognitionConfig, {"conv_channels": (1,)}),
    (DQNConfig, {"reward_scale": TINY}), (DQNConfig, {"gamma": 0.0}),
    (DQNConfig, {"gamma": 1.0 - TINY}), (DQNConfig, {"tau": 1.0}), (DQNConfig, {"tau": TINY}),
    (DQNConfig, {"batch_size": 1}),
    (PNConfig, {"beta0": 1.0}), (PNConfig, {"beta0": TINY}), (PNConfig, {"zeta": TINY}),
    (PNConfig, {"k": 1}), (PNConfig, {"personal_set_size": 1}),
    (TrainConfig, {"epochs": 1}), (TrainConfig, {"episodes_per_epoch": 1}),
    (TrainConfig, {"max_cap": 1}), (TrainConfig, {"max_cap": 10, "learn_start": 10}),
    (TrainConfig, {"learn_start": 0}),
    (BaselineConfig, {"time_scale": TINY}),
]  # fmt: skip

REFUSED = [
    (CognitionConfig, {"n_heads": 0}, "n_heads"),
    (CognitionConfig, {"key_dim": 0}, "key_dim"),
    (CognitionConfig, {"feature_dim": 0}, "feature_dim"),
    (CognitionConfig, {"conv_channels": ()}, "conv_channels"),
    (CognitionConfig, {"target_rule": "nearest"}, "target_rule"),
    (CognitionConfig, {"target_teacher": "oracle"}, "target_teacher"),
    (DQNConfig, {"reward_scale": 0.0}, "reward_scale"),
    (DQNConfig, {"gamma": 1.0}, "gamma"), (DQNConfig, {"gamma": -TINY}, "gamma"),
    (DQNConfig, {"tau": 0.0}, "tau"), (DQNConfig, {"tau": 1.0 + TINY}, "tau"),
    (DQNConfig, {"batch_size": 0}, "batch_size"),
    (DQNConfig, {"decision": "sometimes"}, "decision"),
    (DQNConfig, {"discount": "episode"}, "discount"),
    (PNConfig, {"beta0": 0.0}, "beta0"), (PNConfig, {"beta0": 1.0 + TINY}, "beta0"),
    (PNConfig, {"zeta": 0.0}, "zeta"), (PNConfig, {"k": 0}, "k and"),
    (PNConfig, {"personal_set_size": 0}, "personal_set_size"),
    (PNConfig, {"personal_pool": "some"}, "personal_pool"),
    (PNConfig, {"is_normalization": "sum"}, "is_normalization"),
    (TrainConfig, {"epochs": 0}, "epochs"), (TrainConfig, {"episodes_per_epoch": 0}, "epochs"),
    (TrainConfig, {"max_cap": 0}, "max_cap"),
    (TrainConfig, {"max_cap": 10, "learn_start": 11}, "learn_start"),
    (TrainConfig, {"learn_start": -1}, "learn_start"),
    (TrainConfig, {"algo": "sarsa"}, "unknown algorithm 'sarsa'"),
    (BaselineConfig, {"time_scale": 0.0}, "time_scale"),
]  # fmt: skip


@pytest.mark.parametrize(("cls", "kw"), ACCEPTED, ids=lambda v: str(v))
def test_a_range_accepts_its_edge(cls, kw):
    cfg = cls(**kw)
    assert all(getattr(cfg, k) == v for k, v in kw.items())


@pytest.mark.parametrize(("cls", "kw", "message"), REFUSED, ids=lambda v: str(v))
def test_a_range_refuses_what_lies_beside_its_edge_by_name(cls, kw, message):
    with pytest.raises(ConfigError, match=message):
        cls(**kw)
