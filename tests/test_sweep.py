"""`pepcrl-tools sweep`: specs, cells, the sweep folder's manifest, skip and extend, status
and the report's missing cells. The runs that train (local and Ray, kills, a 2-node
cluster) are in test_sweep_run.py, marked slow."""

from __future__ import annotations

import hashlib
import re
import sys
import tomllib
from pathlib import Path

import pytest

from pepcrl_tools.cli.main import main
from pepcrl_tools.sweep import driver
from pepcrl_tools.sweep.cost import estimate
from pepcrl_tools.sweep.spec import SpecError, known_algorithms, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "experiments" / "tiny.toml"
TABLE3 = ROOT / "experiments" / "table3.toml"

GREEDY_SPEC = """
[grid]
maps = ["tiny"]
scenarios = ["P3-E1"]
algorithms = ["greedy"]
seeds = [0]
[world]
max_steps = 40
[eval]
episodes = 1
"""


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


def one_line(result: tuple[int, str, str], *needles: str) -> str:
    code, out, err = result
    assert code == 2, (out, err)
    assert "Traceback" not in out + err
    text = err.strip()
    assert len(text.splitlines()) == 1, text
    for n in needles:
        assert n in text, text
    return text


# --- specs ------------------------------------------------------------------------------
def test_tiny_spec_cells_are_record_commands() -> None:
    spec = load_spec(TINY)
    cells = spec.cells()
    assert [c.id for c in cells] == [
        "tiny_P3-E1_pepcrl_swept_s4", "tiny_P3-E1_dqn_swept_s4", "tiny_P3-E1_greedy_swept_s4",
    ]  # fmt: skip
    pepcrl, _dqn, greedy = cells
    assert pepcrl.train_args is not None and pepcrl.learns and pepcrl.epochs == 3
    args = list(pepcrl.train_args)
    assert args[0] == "record"
    assert args[args.index("--epochs") + 1] == "3" and args[args.index("--seed") + 1] == "4"
    assert args[args.index("--max-cap") + 1] == "6"
    # the evaluation runs on the spec's eval seed, the same for every cell
    for c in cells:
        ev = list(c.eval_args)
        assert ev[ev.index("--seed") + 1] == "7" and ev[ev.index("--episodes") + 1] == "4"
    assert greedy.train_args is None and not greedy.learns
    assert "--algo" in greedy.eval_args and "--algo" not in pepcrl.eval_args


def test_set_overrides_spec_keys_and_passes_config_fields() -> None:
    base = load_spec(TINY).cells()[0]
    spec = load_spec(
        TINY,
        ["train.epochs=2", 'grid.algorithms=["dqn"]', "dqn.lr=1e-3", "train.deterministic=true",
         "eval.episodes=9", "grid.seeds=5"],
    )  # fmt: skip
    (cell,) = spec.cells()
    assert cell.id == "tiny_P3-E1_dqn_swept_s5"
    args = list(cell.train_args or ())
    assert args[args.index("--epochs") + 1] == "2"
    sets = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    assert sets == ["dqn.lr=1e-3", "train.deterministic=true"]
    assert cell.eval_args[cell.eval_args.index("--episodes") + 1] == "9"
    assert cell.fingerprint != base.fingerprint


def test_per_algorithm_sets_and_workers_do_not_change_a_cell() -> None:
    raw = tomllib.loads(TINY.read_text())
    raw["algorithms"] = {"dqn": {"set": ["algo.double=false"]}, "ppo": {"set": ["algo.clip=0.1"]}}
    cells = {c.algo: c for c in parse_spec(raw).cells()}
    assert "algo.double=false" in (cells["dqn"].train_args or ())
    assert "algo.double=false" not in (cells["pepcrl"].train_args or ())
    raw["train"]["workers"] = 2
    raw["eval"] = {**raw["eval"], "workers": 2}
    again = {c.algo: c for c in parse_spec(raw).cells()}
    assert again["dqn"].train_workers == 2
    assert again["dqn"].fingerprint == cells["dqn"].fingerprint  # --workers: same result


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda r: r["grid"].update(maps=["nowhere"]), "unknown map 'nowhere'"),
        (lambda r: r["grid"].update(scenarios=["P3-E3"]), "P3-E3"),
        (lambda r: r["grid"].update(algorithms=["sarsa"]), "unknown algorithm 'sarsa'"),
        (lambda r: r["grid"].update(seeds=[]), "seeds is empty"),
        (lambda r: r["grid"].update(capture=["near"]), "capture rule 'near'"),
        (lambda r: r["grid"].pop("maps"), "needs maps"),
        (lambda r: r["train"].update(epoch=3), "no key 'epoch'"),
        (lambda r: r["train"].update(epochs=0), "epochs must be >= 1"),
        (lambda r: r["train"].update(set=["lr=1"]), "SECTION.FIELD=VALUE"),
        (lambda r: r.update(extra={}), "unknown table [extra]"),
        (lambda r: r["world"].update(detail="most"), "detail 'most'"),
        (lambda r: r["eval"].update(episodes="ten"), "expected a int"),
    ],
)
def test_bad_specs_name_the_problem(change, needle) -> None:  # type: ignore[no-untyped-def]
    raw = tomllib.loads(TINY.read_text())
    change(raw)
    with pytest.raises(SpecError) as exc:
        parse_spec(raw)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_bad_set_names_the_problem() -> None:
    for item, needle in (("epochs=2", "SECTION.FIELD=VALUE"), ("grid.map=x", "no key 'map'"),
                         ("foo.bar=1", "unknown section 'foo'")):  # fmt: skip
        with pytest.raises(SpecError, match="--set") as exc:
            load_spec(TINY, [item])
        assert needle in str(exc.value)


def test_table3_spec_covers_every_map_scenario_and_algorithm() -> None:
    spec = load_spec(TABLE3)
    assert set(spec.maps) == {"grid3x3", "grid4x5", "city"}
    assert set(spec.scenarios) == {"P6-E3", "P7-E4", "P8-E5"}
    assert set(known_algorithms()) <= set(spec.algorithms)
    cells = spec.cells()
    assert len(cells) == 3 * 3 * len(spec.algorithms) * len(spec.seeds) * len(spec.captures)
    assert len({c.id for c in cells}) == len(cells)
    learners = [c for c in cells if c.learns]
    # the budget is the README's training command (its "Training, evaluation, resuming")
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## Training, evaluation, resuming", 1)[1]
    epochs = int(re.search(r"--algo pepcrl --epochs (\d+)", section).group(1))  # type: ignore[union-attr]
    assert learners and all(c.epochs == epochs for c in learners)
    # the cost grows with the work: a grid4x5 cell costs more than the same on grid3x3
    by = {c.id: estimate(c) for c in cells}
    a, b = by["grid3x3_P6-E3_dqn_swept_s1"], by["grid4x5_P6-E3_dqn_swept_s1"]
    # per epoch 2 training and 1 test episode, then 100 evaluation episodes per rule
    assert a.episodes == b.episodes == epochs * 3 + 100 * 2 and b.seconds > a.seconds
    assert all(c.rules == ("swept", "point") for c in cells)
    greedy = by["grid3x3_P6-E3_greedy_swept_s1"]
    assert greedy.grad_steps == 0 and greedy.train_seconds == 0
    assert a.grad_steps == epochs * 100
    # the training part is a learner's alone; its evaluation part grows with its decisions
    assert 0 < a.train_seconds < a.seconds
    assert a.eval_seconds > greedy.seconds == greedy.eval_seconds


# --- the sweep folder -------------------------------------------------------------------
def test_changed_spec_is_refused_and_a_wider_one_extends(tmp_path: Path) -> None:
    spec = load_spec(TINY)
    out = tmp_path / "sweep"
    out.mkdir()
    driver.write_manifest(out, spec, spec.cells(), str(TINY))
    assert driver.plan(spec, out).new == []
    changed = load_spec(TINY, ["train.epochs=4"])
    with pytest.raises(SpecError) as exc:
        driver.plan(changed, out)
    assert "tiny_P3-E1_pepcrl_swept_s4" in str(exc.value) and "--epochs 3 -> 4" in str(exc.value)
    wider = load_spec(TINY, ["grid.seeds=[4, 5]"])
    p = driver.plan(wider, out)
    assert [c.id for c in p.new] == [c.id.replace("_s4", "_s5") for c in spec.cells()]
    driver.write_manifest(out, wider, p.cells, str(TINY))
    assert len(driver.recorded_cells(out)) == 6
    rows = driver.status(out)
    assert {r.status for r in rows} == {"pending"}


def test_a_folder_that_is_not_a_sweep_is_refused(tmp_path: Path) -> None:
    (tmp_path / "x.txt").write_text("mine")
    with pytest.raises(SpecError, match="not a sweep"):
        driver.plan(load_spec(TINY), tmp_path)
    assert (tmp_path / "x.txt").read_text() == "mine"


def _digest(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def test_finished_sweep_does_nothing_and_report_marks_missing_cells(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import maps
    from pepcrl_tools.testing.runs import SyntheticRun, write_run

    spec_file = tmp_path / "greedy.toml"
    spec_file.write_text(GREEDY_SPEC)
    spec = load_spec(spec_file)
    out = tmp_path / "sweep"
    out.mkdir()
    driver.write_manifest(out, spec, spec.cells(), str(spec_file))
    # a finished heuristic cell is its evaluation folder (a genuine log, made without SUMO)
    write_run(out / "tiny_P3-E1_greedy_swept_s0.eval", maps.net_path("tiny"), SyntheticRun())
    code, stdout, err = cli(capsys, "sweep", spec_file, "--out", out)
    assert code == 0 and stdout.strip().splitlines() == [
        f"nothing to do: all 1 cells of {spec_file} are finished in {out}"
    ]
    one_line(cli(capsys, "sweep", spec_file, "--out", out, "--set", "world.max_steps=50"),
             "tiny_P3-E1_greedy_swept_s0", "--max-steps 40 -> 50")  # fmt: skip
    code, stdout, err = cli(capsys, "report", out, "--paper", "--no-cache")
    assert code == 0 and "missing cell" not in err
    wider = load_spec(spec_file, ['grid.algorithms=["greedy", "random"]'])
    code, stdout, err = cli(capsys, "sweep", spec_file, "--out", out, "--dry-run",
                            "--set", 'grid.algorithms=["greedy", "random"]')  # fmt: skip
    assert code == 0 and "1 of 2 cells to run" in stdout
    driver.write_manifest(out, wider, wider.cells(), str(spec_file))
    code, stdout, err = cli(capsys, "report", out, "--paper", "--no-cache")
    assert code == 0, err
    assert "greedy" in stdout
    assert err.count("missing cell:") == 1
    assert "missing cell: tiny P3-E1 random swept seed 0: pending" in err
    code, stdout, err = cli(capsys, "sweep", out, "--status")
    assert code == 0 and "1 finished, 0 running, 0 failed, 1 pending" in stdout


def test_cli_bad_input_is_one_line(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid\nmaps = 1")
    one_line(cli(capsys, "sweep", bad, "--out", tmp_path / "o"), "not a valid TOML file")
    one_line(cli(capsys, "sweep", TINY), "--out")
    one_line(cli(capsys, "sweep", tmp_path, "--status"), "not a sweep folder")
    one_line(cli(capsys, "sweep", TINY, "--out", tmp_path / "o", "--workers", "999"), "--workers")
    assert not (tmp_path / "o").exists()


def test_ray_address_that_answers_nothing_is_one_line(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from pepcrl_tools.sweep.executors import ray_available

    out = tmp_path / "o"
    res = cli(capsys, "sweep", TINY, "--out", out, "--ray", "127.0.0.1:1")
    one_line(res, "no Ray cluster answers there" if ray_available() else "pip install")
    one_line(cli(capsys, "sweep", TINY, "--out", out, "--ray", "nowhere"),
             "HOST:PORT" if ray_available() else "pip install")  # fmt: skip
    assert not out.exists()


def test_eval_capture_rules_add_one_evaluation_per_rule_and_keep_old_cells() -> None:
    import hashlib
    import json

    plain = parse_spec(tomllib.loads(GREEDY_SPEC))
    (cell,) = plain.cells()
    # a cell of a spec without [eval] capture is what it was before the key existed
    assert cell.rules == ("swept",) and "eval_rules" not in cell.to_dict()
    old = hashlib.sha256(json.dumps([cell.train_args, cell.eval_args]).encode()).hexdigest()
    assert cell.fingerprint == old[:16]
    both = parse_spec(tomllib.loads(GREEDY_SPEC + 'capture = ["swept", "point"]\n'))
    (two,) = both.cells()
    assert two.id == cell.id and two.rules == ("swept", "point")
    assert two.fingerprint != cell.fingerprint  # a changed spec for a folder of the old one
    assert two.eval_args_for("swept") == cell.eval_args
    point = two.eval_args_for("point")
    assert point[point.index("--capture") + 1] == "point"
    assert [a for a in point if a != "point"] == [a for a in cell.eval_args if a != "swept"]
    from pepcrl_tools.sweep.cell import eval_dirs
    from pepcrl_tools.sweep.spec import Cell

    names = [p.name for p in eval_dirs(Path("D"), two)]
    assert names == [f"{cell.id}.eval", f"{cell.id}.eval-point"]
    assert Cell.from_dict(two.to_dict()) == two and Cell.from_dict(cell.to_dict()) == cell
    assert estimate(two).episodes == 2 * estimate(cell).episodes
    # a learning cell trains under its grid rule whatever the evaluation rules
    tiny = load_spec(TINY, ['eval.capture=["point"]'])
    learner = next(c for c in tiny.cells() if c.learns)
    assert learner.train_args is not None
    assert learner.train_args[learner.train_args.index("--capture") + 1] == "swept"
    assert [p.name for p in eval_dirs(Path("D"), learner)] == [f"{learner.id}.eval-point"]


@pytest.mark.parametrize(
    ("value", "needle"),
    [('["swept", "nope"]', "[eval] capture rule 'nope'"), ("[]", "[eval] capture is empty"),
     ('["point", "point"]', "[eval] capture lists a rule twice")],
)  # fmt: skip
def test_bad_eval_capture_names_the_problem(value: str, needle: str) -> None:
    with pytest.raises(SpecError, match=re.escape(needle)):
        parse_spec(tomllib.loads(GREEDY_SPEC + f"capture = {value}\n"))


def test_status_counts_a_cell_finished_only_with_every_evaluation(tmp_path: Path) -> None:
    import maps
    from pepcrl_tools.testing.runs import SyntheticRun, write_run

    spec = parse_spec(tomllib.loads(GREEDY_SPEC + 'capture = ["swept", "point"]\n'))
    out = tmp_path / "sweep"
    out.mkdir()
    driver.write_manifest(out, spec, spec.cells(), "spec.toml")
    write_run(out / "tiny_P3-E1_greedy_swept_s0.eval", maps.net_path("tiny"), SyntheticRun())
    (row,) = driver.status(out)
    assert row.status == "pending"
    assert [c.id for c in driver.plan(spec, out).todo] == ["tiny_P3-E1_greedy_swept_s0"]
    write_run(out / "tiny_P3-E1_greedy_swept_s0.eval-point", maps.net_path("tiny"),
              SyntheticRun(sim_fields=(("capture_rule", "point"),)))  # fmt: skip
    (row,) = driver.status(out)
    assert row.status == "finished" and driver.plan(spec, out).todo == []


def test_cells_run_longest_first_and_the_dry_run_times_that_order(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The sweep hands out its cells by estimated cost, the longest first (ties in the
    spec's order), and --dry-run's wall time is that order's on K workers, not CPU / K."""
    from pepcrl_tools.sweep.cost import longest_first, makespan

    assert makespan([4.0, 1.0, 1.0, 1.0, 1.0], 2) == 4.0  # 4 | 1+1+1+1
    assert makespan([1.0, 1.0, 1.0, 1.0, 4.0], 2) == 6.0  # the long one last: 1+1+4 | 1+1
    assert makespan([5.0, 1.0], 1) == 6.0 and makespan([5.0, 1.0], 4) == 5.0
    spec = load_spec(TABLE3, ['grid.maps=["grid3x3"]'])
    cells = spec.cells()
    order = longest_first(cells)
    secs = [estimate(c).seconds for c in order]
    assert sorted(c.id for c in order) == sorted(c.id for c in cells)
    assert secs == sorted(secs, reverse=True) and order[0].algo == "t3omvp"
    spec_order = [estimate(c).seconds for c in cells]
    assert makespan(secs, 2) < makespan(spec_order, 2)
    assert makespan(secs, 2) <= 4 / 3 * max(sum(secs) / 2, max(secs))
    # ties keep the spec's order
    same = [c for c in cells if c.scenario == "P6-E3" and c.algo in ("random", "greedy")]
    assert len(same) == 2 and estimate(same[0]).seconds == estimate(same[1]).seconds
    assert [c.id for c in longest_first(same)] == [c.id for c in same]

    handed: list[str] = []

    class Recording:
        name = "local"

        def run(self, todo, out, on_start=None):  # type: ignore[no-untyped-def]
            handed.extend(c.id for c in todo)
            return iter(())

    driver.run_sweep(spec, tmp_path / "out", Recording())
    assert handed == [c.id for c in order]
    code, stdout, _ = cli(capsys, "sweep", TABLE3, "--out", tmp_path / "dry", "--dry-run",
                          "--workers", "2", "--set", 'grid.maps=["grid3x3"]')  # fmt: skip
    h, m, s = map(int, re.search(r"\((\d+):(\d\d):(\d\d) on 2 workers, longest", stdout).groups())
    assert code == 0 and abs(h * 3600 + m * 60 + s - makespan(secs, 2)) < 1.5


def test_the_sweeps_eta_is_the_cost_model_at_the_pace_so_far() -> None:
    """Time left = the cells not finished, at the cost model's seconds times the pace of
    the finished ones (actual / estimated), running cells counted from their start, the
    queue taken longest first by the free workers. A proportion of cells done would
    say 32x one T3OMVP cell's time after the first one."""
    from pepcrl_tools.sweep.cost import SweepClock, longest_first, makespan

    assert makespan([3.0], 2, busy=[5.0, 1.0]) == 5.0  # 5 | 1+3
    assert makespan([3.0, 3.0], 2, busy=[-2.0]) == 3.0  # an overdue cell counts 0
    cells = load_spec(TABLE3, ['grid.maps=["grid3x3"]']).cells()
    order = longest_first(cells)
    est = {c.id: estimate(c).seconds for c in cells}
    clock = SweepClock(cells, 2)
    assert clock.pace == 1.0
    assert clock.left(0.0) == pytest.approx(makespan([est[c.id] for c in order], 2))
    a, b = order[0].id, order[1].id  # the two longest start first
    clock.start(a, 0.0)
    clock.start(b, 0.0)
    rest = [est[c.id] for c in order[2:]]
    assert clock.left(100.0) == pytest.approx(
        makespan(rest, 2, busy=[est[a] - 100.0, est[b] - 100.0])
    )
    clock.finish(b, 1.2 * est[b])  # 20 % slower than the model
    assert clock.pace == pytest.approx(1.2)
    now = 1.2 * est[b]
    want = makespan([1.2 * s for s in rest], 2, busy=[1.2 * est[a] - now])
    assert clock.left(now) == pytest.approx(want)
    assert clock.left(now) < 0.2 * (len(cells) - 1) * now  # not 32 x the first cell
    # Ray hands out every cell at once: only the first two started count as running
    ray = SweepClock(cells, 2)
    for i, c in enumerate(order):
        ray.start(c.id, float(i))
    assert ray.left(10.0) == pytest.approx(makespan(
        [est[c.id] for c in order[2:]], 2, busy=[est[a] - 10.0, est[b] - 9.0]))  # fmt: skip
