"""Progress of a training run without a terminal (issue 15, item 9): lines that move
within an epoch, each with an ETA until the last."""

from __future__ import annotations

import re
import sys

import pytest

from pepcrl_tools.cli.main import main


def test_training_progress_moves_within_an_epoch(capsys, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("PEPCRL_PROGRESS_EVERY", "0")  # a line at every change
    args = ["record", "--map", "tiny", "--scenario", "P2-E1", "--algo", "pepcrl"]
    args += ["--epochs", "2", "--episodes-per-epoch", "2", "--test-episodes", "1"]
    args += ["--updates-per-epoch", "5", "--max-steps", "60", "--seed", "1"]
    monkeypatch.setattr(sys, "argv", ["pepcrl-tools", *args, "--out", str(tmp_path / "r")])
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code in (0, None)
    out = capsys.readouterr().out
    counts = re.findall(r"^pepcrl tiny P2-E1: ([\d.]+)/2 (.*)$", out, re.M)
    shown = [float(c) for c, _ in counts]
    # three episodes an epoch: 1/3 and 2/3 of the way through it, then the epoch's end
    assert shown == [0.3, 0.7, 1.0, 1.3, 1.7, 2.0], out
    assert "epoch 1: episode 1/3" in counts[0][1] and "epoch 2: episode 2/3" in counts[4][1]
    assert all("ETA" in rest for _, rest in counts[:-1]) and "ETA" not in counts[-1][1]
    assert "updates" in counts[2][1]  # the epoch's line keeps its update count


def test_a_progress_line_shows_the_callers_eta_where_it_gives_one() -> None:
    """LineProgress's ETA is elapsed / done x left, unless the caller gives its own
    (``eta_s``, the sweep's cost-model clock); no ETA once everything is done."""
    import io

    from rich.console import Console

    from pepcrl_tools.cli.common import LineProgress

    buf = io.StringIO()
    with LineProgress(Console(file=buf, width=200), every_s=0.0) as bar:
        task = bar.add_task("cells", total=4, status="", eta_s=None)
        bar.update(task, advance=1, eta_s=3725.0)
        bar.update(task, advance=1, eta_s=None)
        bar.update(task, advance=2, eta_s=10.0)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("cells: 1/4") and lines[0].endswith("ETA 1:02:05")
    assert "ETA" in lines[1] and "ETA 1:02:05" not in lines[1]  # proportional again
    assert lines[2].startswith("cells: 4/4") and "ETA" not in lines[2]
