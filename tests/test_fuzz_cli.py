"""Fuzzing the command line (Hypothesis): random bad option values and random manifests.

Properties:

* every bad option value of ``record``, ``report``, ``inspect``, ``retrain`` and
  ``view`` exits with code 2 and exactly one line on stderr, never a traceback, and
  ``record`` leaves no run folder behind;
* whatever ``manifest.json`` holds (any JSON value, or an object whose known fields have
  random types), ``inspect`` and ``report`` still read the run's episodes, and
  ``record --resume`` either continues or stops with one line and exit code 2.

The console script runs in-process (``main()``), so the one-line path is the user's.
``HYPOTHESIS_PROFILE=slow`` runs 25 times the default number of cases. Default: 20 record
values, 15 --set items, 8 each for report, retrain and view, 10 inspect paths, 10
manifests.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

import pytest
from fuzzing import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from pepcrl_tools.cli.main import main
from pepcrl_tools.runner import max_workers

TINY = ["--map", "tiny", "--scenario", "P2-E1", "--max-steps", "5"]


def cli(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    old = sys.argv
    sys.argv = ["pepcrl-tools", *map(str, args)]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        sys.argv = old
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_one_line(result: tuple[int, str, str], what: object) -> None:
    code, out, err = result
    assert "Traceback" not in out + err, (what, err)
    assert code == 2, (what, code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), (what, err)


# --- bad values ------------------------------------------------------------------------
def _not_int(text: str) -> bool:
    """Not a number at all (typer takes "0.0" or "1e3" for an integer)."""
    for parse in (int, float):
        try:
            parse(text)
        except ValueError:
            continue
        return False
    return True


def _not_float(text: str) -> bool:
    try:
        return not math.isfinite(float(text))
    except ValueError:
        return True


_clean = st.text(st.characters(exclude_categories=["Cs", "Cc"]), min_size=1, max_size=12).filter(
    lambda t: not t.startswith("-") and t.strip() == t and t != ""
)
not_an_int = _clean.filter(_not_int)
not_positive = st.integers(max_value=0).map(str)
negative = st.integers(max_value=-1).map(str)
bad_count = st.one_of(not_positive, not_an_int)

RECORD_BAD = st.one_of(
    st.tuples(st.just("--seed"), st.one_of(negative, not_an_int)),
    st.tuples(st.just("--episodes"), bad_count),
    st.tuples(st.just("--max-steps"), bad_count),
    st.tuples(st.just("--workers"), st.one_of(bad_count, st.integers(max_workers() + 1,
                                                                   10**6).map(str))),
    st.tuples(st.just("--background"), st.one_of(negative, not_an_int)),
    st.tuples(st.just("--scenario"), st.one_of(
        _clean.filter(lambda t: not t.upper().startswith("P")),
        st.builds(lambda n, m: f"P{n}-E{m}", st.integers(0, 9), st.integers(0, 20)).filter(
            lambda s: not int(s[1]) > int(s.split("E")[1]) >= 1
        ),
    )),
    st.tuples(st.just("--algo"), _clean.filter(
        lambda t: t.lower() not in ("random", "greedy", "pepcrl", "a-mvp", "b-mvp"))),
    st.tuples(st.just("--map"), _clean.filter(
        lambda t: t not in ("tiny", "grid3x3", "grid4x5", "city"))),
    st.tuples(st.just("--capture"), _clean.filter(lambda t: t not in ("swept", "point"))),
    st.tuples(st.just("--detail"), _clean.filter(lambda t: t not in ("full", "agents"))),
    st.tuples(st.just("--checkpoint"), _clean.map(lambda t: f"/nonexistent/{t}")),
)  # fmt: skip
"""(option, value) pairs that are wrong whatever else is given."""

FLOAT_FIELDS = ["dqn.lr", "pn.lr", "cognition.lr", "dqn.tau", "dqn.gamma", "pn.beta0",
                "pn.lam", "dqn.eps_end", "pn.zeta", "dqn.reward_scale"]  # fmt: skip
INT_FIELDS = ["dqn.batch_size", "pn.k", "train.max_cap", "pn.personal_set_size"]
bad_float = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "NaN", "-1", "-1e-9", "1e400"]),
    _clean.filter(lambda t: _not_float(t) and t.lower() != "none"),
)
SET_BAD = st.one_of(
    st.tuples(st.sampled_from(FLOAT_FIELDS), bad_float).map(lambda kv: f"{kv[0]}={kv[1]}"),
    st.tuples(st.sampled_from(INT_FIELDS), st.one_of(negative, not_an_int.filter(
        lambda t: t.lower() != "none"))).map(lambda kv: f"{kv[0]}={kv[1]}"),
    _clean.filter(lambda t: "=" not in t),
    st.tuples(_clean.filter(lambda t: t not in ("train", "dqn", "pn", "cognition")
                            and "." not in t and "=" not in t),
              _clean).map(lambda kv: f"{kv[0]}.lr={kv[1]}"),
)  # fmt: skip


@given(bad=RECORD_BAD)
@settings(max_examples=examples(20))
def test_record_bad_values(capsys, tmp_path, bad) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "run"
    shutil.rmtree(out, ignore_errors=True)
    assert_one_line(cli(capsys, "record", *TINY, "--episodes", "1", *bad, "--out", out), bad)
    assert not out.exists()


@given(item=SET_BAD, gamma_ok=st.booleans())
@settings(max_examples=examples(15))
def test_record_bad_set(capsys, tmp_path, item, gamma_ok) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "run"
    shutil.rmtree(out, ignore_errors=True)
    extra = ["--set", "dqn.gamma=0.5"] if gamma_ok else []
    args = ["record", *TINY, "--algo", "pepcrl", "--epochs", "1", *extra, "--set", item]
    assert_one_line(cli(capsys, *args, "--out", out), item)
    assert not out.exists()


@given(
    bad=st.one_of(
        st.tuples(st.just("--format"), _clean.filter(
            lambda t: t not in ("table", "md", "csv", "parquet"))),
        st.tuples(st.just("--kind"), _clean.filter(lambda t: t not in ("eval", "test", "train"))),
    )
)  # fmt: skip
@settings(max_examples=examples(8))
def test_report_bad_values(capsys, run_folder, bad) -> None:  # type: ignore[no-untyped-def]
    assert_one_line(cli(capsys, "report", run_folder, *bad), bad)


@given(
    bad=st.one_of(
        st.tuples(st.just("--capacity"), bad_count),
        st.tuples(st.just("--passes"), bad_count),
        st.tuples(st.just("--episodes-per-update"), bad_count),
        st.tuples(st.just("--checkpoint-every"), st.one_of(negative, not_an_int)),
        st.tuples(st.just("--seed"), st.one_of(negative, not_an_int)),
    )
)
@settings(max_examples=examples(8))
def test_retrain_bad_values(capsys, tmp_path, run_folder, bad) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "retrained"
    shutil.rmtree(out, ignore_errors=True)
    assert_one_line(cli(capsys, "retrain", run_folder, "--out", out, *bad), bad)


@given(
    bad=st.one_of(
        st.tuples(st.just("--episode"), st.one_of(st.integers(1000, 10**9).map(str),
                                                  negative, not_an_int)),
        st.tuples(st.just("--detail"), _clean.filter(lambda t: t not in ("full", "agents"))),
        st.tuples(st.just("--save"), _clean.filter(lambda t: not t.endswith(".rrd"))),
    )
)  # fmt: skip
@settings(max_examples=examples(8))
def test_view_bad_values(capsys, run_folder, bad) -> None:  # type: ignore[no-untyped-def]
    assert_one_line(cli(capsys, "view", run_folder, *bad), bad)


@given(path=_clean)
@settings(max_examples=examples(10))
def test_inspect_paths_that_are_not_logs(capsys, tmp_path, path) -> None:  # type: ignore[no-untyped-def]
    target = tmp_path / "x" / ("log_" + path.replace("/", "_"))  # a file, never "." or ".."
    target.parent.mkdir(exist_ok=True)
    target.write_text(path)
    assert_one_line(cli(capsys, "inspect", target), path)


# --- manifests -------------------------------------------------------------------------
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                  max_size=4),
    max_leaves=12,
)  # fmt: skip
KNOWN = ["algo", "run_id", "seed", "scenario", "n_pursuers", "n_evaders", "kind", "epochs",
         "sim_config", "train_config", "dqn_config", "pn_config", "map_sha256",
         "n_background"]  # fmt: skip
"""Fields code reads (schema_version aside: a newer major refuses the run, by design)."""
manifests = st.one_of(
    json_values,
    st.dictionaries(st.sampled_from(KNOWN), json_values, min_size=1, max_size=6),
)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 1-epoch training run (train and test episodes, checkpoints)."""
    out = tmp_path_factory.mktemp("fuzzrun") / "run"
    old = sys.argv
    sys.argv = ["pepcrl-tools", "record", "--map", "tiny", "--scenario", "P2-E1", "--algo",
                "pepcrl", "--epochs", "1", "--updates-per-epoch", "2", "--max-steps", "40",
                "--seed", "3", "--out", str(out)]  # fmt: skip
    try:
        with pytest.raises(SystemExit) as exc:
            main()
    finally:
        sys.argv = old
    assert exc.value.code == 0
    return out


@given(manifest=manifests)
@settings(max_examples=examples(10))
def test_random_manifests(capsys, tmp_path, run_folder, manifest) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(run_folder, run)
    (run / "manifest.json").write_text(json.dumps(manifest))
    code, out, err = cli(capsys, "inspect", run, "--json")
    assert code == 0 and "Traceback" not in err, err
    assert len(json.loads(out)["episodes"]) == 3  # 2 train + 1 test episodes, whatever
    code, out, err = cli(capsys, "report", run, "--kind", "test", "--format", "csv")
    assert "Traceback" not in out + err
    assert code == 0 or len(err.strip().splitlines()) == 1, err
    code, out, err = cli(capsys, "record", "--map", "tiny", "--scenario", "P2-E1", "--algo",
                         "pepcrl", "--epochs", "1", "--updates-per-epoch", "2", "--max-steps",
                         "40", "--seed", "3", "--out", run, "--resume")  # fmt: skip
    assert "Traceback" not in out + err
    assert code == 0 or (code == 2 and len(err.strip().splitlines()) == 1), err
