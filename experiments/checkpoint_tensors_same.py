"""Two training runs' checkpoints, tensor by tensor: did they learn the same weights?

For every epoch folder and checkpoint file of run A, the file of the same name in run B
must hold the same tensor names and every tensor exactly equal (``torch.equal``). The
files' metadata (which holds the run's spec) may differ, and each difference is
printed: a run with more test episodes per epoch differs there and nowhere else. Exit 0
only if every tensor agrees.

    .venv/bin/python experiments/checkpoint_tensors_same.py RUN_A.train RUN_B.train
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import torch

from pepcrl_tools.agents.checkpoint import read_state_file


def _leaves(x: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(x, dict):
        out: dict[str, Any] = {}
        for k, v in x.items():
            out.update(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: x}


def main() -> int:
    a, b = (Path(p) / "checkpoints" for p in sys.argv[1:3])
    files = sorted(p.relative_to(a) for p in a.glob("epoch_*/*.ckpt"))
    bad: list[str] = []
    meta: set[tuple[str, str, str]] = set()
    for rel in files:
        if not (b / rel).is_file():
            bad.append(f"{rel}: missing in {b}")
            continue
        ta, ma = read_state_file(a / rel)
        tb, mb = read_state_file(b / rel)
        if ta.keys() != tb.keys() or not all(torch.equal(ta[k], tb[k]) for k in ta):
            bad.append(f"{rel}: tensors differ")
        la, lb = _leaves(ma), _leaves(mb)
        for k in la.keys() | lb.keys():
            if la.get(k) != lb.get(k):
                meta.add((k, repr(la.get(k)), repr(lb.get(k))))
    epochs = len({r.parts[0] for r in files})
    print(f"{len(files)} checkpoint files of {epochs} epochs compared")
    for k, x, y in sorted(meta):
        print(f"metadata {k}: {x} in A, {y} in B")
    for line in bad:
        print(line)
    print("tensors: all equal" if not bad else f"tensors: {len(bad)} files differ")
    return 0 if files and not bad else 1


if __name__ == "__main__":
    sys.exit(main())
