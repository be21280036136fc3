"""Per-chunk recovery: a damaged chunk costs only the episodes with a message in it, and
`inspect` names them and the damaged byte range; byte flips in the attached map, a
message index or the summary section are reported, never accepted in silence."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from recorders import open_run, scan_file

runner = CliRunner()


@pytest.fixture(scope="module")
def ten(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 10-episode run recorded by the CLI (one file)."""
    out = tmp_path_factory.mktemp("ten") / "run"
    res = runner.invoke(app, ["record", "--map", "tiny", "--scenario", "P2-E1", "--episodes",
                              "10", "--seed", "3", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


def _chunks(path: Path) -> list[tuple[int, int]]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length)
            for c in summary.chunk_indexes]  # fmt: skip


def _episode_chunks(run_dir: Path) -> dict[int, set[int]]:
    """Episode id -> indexes of the chunks its messages lie in (from the good file)."""
    part = run_dir / "part-00000.mcap"
    chunks = _chunks(part)
    out = {}
    for e in open_run(part).episodes:
        out[e.episode_id] = {i for i, (a, b) in enumerate(chunks)
                             if a >= e.byte_start and b <= e.byte_end}  # fmt: skip
    return out


def _copy_with(run_dir: Path, dest: Path, flips: dict[int, int]) -> Path:
    shutil.copytree(run_dir, dest)
    part = dest / "part-00000.mcap"
    data = bytearray(part.read_bytes())
    for at, mask in flips.items():
        data[at] ^= mask
    part.write_bytes(bytes(data))
    return dest


@pytest.mark.parametrize("where, nbytes", [(0.25, 4), (0.90, 1)])
def test_flipped_bytes_in_one_chunk_cost_only_its_episodes(
    ten: Path, tmp_path: Path, where: float, nbytes: int
) -> None:
    part = ten / "part-00000.mcap"
    chunks = _chunks(part)
    first, last = chunks[0][0], chunks[-1][1]
    at = first + int((last - first) * where)  # that far into the episodes' data
    hit = next(i for i, (a, b) in enumerate(chunks) if a <= at < b)
    a, b = chunks[hit]
    at = max(a + 40, min(at, b - nbytes - 1))  # inside the compressed data of chunk `hit`
    owners = _episode_chunks(ten)
    touched = {k for k, cs in owners.items() if hit in cs}
    assert touched and len(touched) < 10
    bad = _copy_with(ten, tmp_path / "bad", {at + i: 0x5A for i in range(nbytes)})

    res = runner.invoke(app, ["inspect", str(bad), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    kept = {e["episode_id"] for e in info["episodes"]}
    assert kept == set(range(10)) - touched
    (damage,) = info["files"][0]["damaged"]
    assert damage["start"] == a and damage["end"] >= b and damage["what"] == "chunk"
    assert set(damage["episodes"]) == touched
    line = next(p for p in info["problems"] if "damaged" in p)
    assert f"bytes {a}-{damage['end']}" in line
    assert all(str(k) in line for k in touched)

    res = runner.invoke(app, ["inspect", str(bad)])  # the table names them too
    assert res.exit_code == 0 and f"bytes {a}-" in res.output.replace("\n", "")
    res = runner.invoke(app, ["report", str(bad), "--format", "csv"])
    assert res.exit_code == 0, res.output
    import csv

    rows = list(csv.DictReader(io.StringIO(res.output[res.output.index("algo,") :])))
    assert rows and {r["n"] for r in rows} == {str(len(kept))}
    # every kept episode reads back frame for frame as in the good file
    good, damaged = open_run(ten), open_run(bad)
    for ref in damaged.episodes:
        want = good.load_episode(ref.episode_id)
        got = damaged.load_episode(ref)
        assert got.n_frames == want.n_frames and (got.pursuer_xy == want.pursuer_xy).all()


def test_cutting_at_90_percent_and_flipping_there_agree(ten: Path, tmp_path: Path) -> None:
    data = (ten / "part-00000.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.9)])
    n_cut = len(open_run(cut).episodes)
    flipped = bytearray(data)
    flipped[int(len(data) * 0.9)] ^= 0x01
    (tmp_path / "flip.mcap").write_bytes(bytes(flipped))
    n_flip = len(open_run(tmp_path / "flip.mcap").episodes)
    assert n_cut >= 8 and n_flip >= n_cut


def _first_index_record(data: bytes, chunk_end: int) -> int:
    assert data[chunk_end] == 0x07  # a message index follows the chunk
    return chunk_end


def test_flips_in_the_attachment_and_a_message_index_are_reported(
    ten: Path, tmp_path: Path
) -> None:
    from mcap.reader import make_reader

    part = ten / "part-00000.mcap"
    data = part.read_bytes()
    with open(part, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    att = summary.attachment_indexes[0]
    a, b = _chunks(part)[3]
    index_at = _first_index_record(data, b)
    cases = {
        "attachment": att.offset + att.length // 2,
        "index": index_at + 9 + 2 + 4 + 3,  # a log time in the first (time, offset) pair
    }
    for what, at in cases.items():
        bad = _copy_with(ten, tmp_path / what, {at: 0x10})
        info = scan_file(bad / "part-00000.mcap")
        assert [d.what for d in info.damaged] == [what], info.damaged
        assert len(info.episodes) == 10  # no message lost
        assert any("damaged" in p and what in p for p in info.problems)
        if what == "attachment":
            assert not info.has_net
    # the summary section (chunk indexes, statistics) is covered by its CRC
    foot = len(data) - 8 - 29
    start = int.from_bytes(data[foot + 9 : foot + 17], "little")
    bad = _copy_with(ten, tmp_path / "summary", {start + 20: 0x01})
    info = scan_file(bad / "part-00000.mcap")
    assert [d.what for d in info.damaged] == ["summary"] and len(info.episodes) == 10


def test_good_files_report_no_damage_and_pass_rerun_check(ten: Path) -> None:
    import subprocess
    import sys

    part = ten / "part-00000.mcap"
    info = scan_file(part)
    assert not info.damaged and not info.problems and info.complete
    rerun = Path(sys.executable).parent / "rerun"
    if not rerun.exists():
        pytest.skip("rerun CLI not installed")
    out = subprocess.run([str(rerun), "mcap", "check", str(part)], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr


def test_a_flipped_length_in_a_cut_file_is_damage_not_the_cut(ten: Path, tmp_path: Path) -> None:
    """Found by the fuzz suite: the attachment's length field flipped in a file without
    footer read as a crash at byte 135, losing every episode after it."""
    from mcap.reader import make_reader

    part = ten / "part-00000.mcap"
    with open(part, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    att = summary.attachment_indexes[0].offset
    data = bytearray(part.read_bytes()[: _chunks(part)[-1][1]])  # no summary, no footer
    data[att + 4] ^= 0x01  # the record length grows by 2**24: past the end of the file
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    info = scan_file(bad)
    assert len(info.episodes) == 10 and not info.has_net
    assert [d.what for d in info.damaged] == ["attachment"]
