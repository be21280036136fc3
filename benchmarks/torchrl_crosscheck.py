"""Cross-check of the PPO baseline's GAE against TorchRL's functional estimator.

TorchRL is not a dependency (README, "Baselines": why its loss modules are not used);
this script runs where it is installed next to torch 2.13.0, e.g.

    pip install --target /tmp/trl/site --no-deps torchrl==0.14.1 tensordict==0.14.3 \
        pyvers==0.2.3 hoptorch==0.1.4 importlib_metadata lazy-importer orjson zipp
    PYTHONPATH=/tmp/trl/site .venv/bin/python benchmarks/torchrl_crosscheck.py

It draws random experiences of junction segments (terminated or truncated at their
end), computes the advantages with :func:`pepcrl_tools.agents.ppo.gae` and with
``torchrl.objectives.value.functional.generalized_advantage_estimate`` one experience
at a time, and prints the largest difference.
"""

from __future__ import annotations

import numpy as np
import torch
from torchrl.objectives.value.functional import generalized_advantage_estimate

from pepcrl_tools.agents.ppo import gae

rng = np.random.default_rng(0)
worst = 0.0
for _ in range(200):
    lengths = rng.integers(1, 12, size=rng.integers(1, 6))
    r_all, v_all, vn_all, term_all, last_all, theirs = [], [], [], [], [], []
    for k in lengths:
        r = rng.normal(size=k).astype(np.float32)
        v = rng.normal(size=k).astype(np.float32)
        vn = np.append(v[1:], rng.normal()).astype(np.float32)  # V(s'_k) = V(s_{k+1})
        term = np.zeros(k, bool)
        term[-1] = bool(rng.random() < 0.5)  # else truncated: bootstraps
        last = np.zeros(k, bool)
        last[-1] = True
        done = last.copy()  # an experience ends at its last segment either way
        adv, _ = generalized_advantage_estimate(
            0.9, 0.95, torch.from_numpy(v)[:, None], torch.from_numpy(vn)[:, None],
            torch.from_numpy(r)[:, None], torch.from_numpy(done)[:, None],
            torch.from_numpy(term)[:, None], time_dim=-2,
        )  # fmt: skip
        theirs.append(adv[:, 0].numpy())
        for lst, x in zip((r_all, v_all, vn_all, term_all, last_all), (r, v, vn, term, last),
                          strict=True):  # fmt: skip
            lst.append(x)
    ours, _ = gae(*(np.concatenate(x) for x in (r_all, v_all, vn_all, term_all, last_all)),
                  gamma=0.9, lam=0.95)  # fmt: skip
    worst = max(worst, float(np.abs(ours - np.concatenate(theirs)).max()))
print(f"max |GAE ours - TorchRL| over 200 random batches: {worst:.2e}")
