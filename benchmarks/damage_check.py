"""Byte flips and cuts in a real 10-episode log (issue 15, item 2).

Records 10 greedy episodes (default: grid3x3 P6-E3, one file), then reads damaged copies
and prints, per case: the episodes read, and each damaged range with what it cost:

* 4 bytes flipped at 25 % of the file, 1 byte at 90 %, and the file cut at 90 %;
* a byte flipped inside the attached net.xml, in a message index, in the summary.

    .venv/bin/python benchmarks/damage_check.py [MAP SCENARIO]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from recorders import scan_file


def main() -> None:
    map_name, scenario = (sys.argv[1:3] + ["grid3x3", "P6-E3"][len(sys.argv[1:3]):])[:2]
    root = Path(tempfile.mkdtemp(prefix="damage-"))
    args = ["record", "--map", map_name, "--scenario", scenario, "--episodes", "10",
            "--seed", "3", "--out", str(root / "r")]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    part = root / "r" / "part-00000.mcap"
    data = part.read_bytes()
    with open(part, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunks = summary.chunk_indexes
    first = chunks[0].chunk_start_offset
    last = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    att = summary.attachment_indexes[0]
    index_at = chunks[3].chunk_start_offset + chunks[3].chunk_length  # its message index
    foot = len(data) - 8 - 29
    summary_at = int.from_bytes(data[foot + 9 : foot + 17], "little")
    print(f"{part.name}: {len(data):,} bytes, {len(chunks)} chunks, "
          f"{len(scan_file(part).episodes)} episodes")  # fmt: skip

    def at(share: float) -> int:  # that far into the episodes' data
        return first + int((last - first) * share)

    cases = {
        "4 bytes flipped at 25 %": (data, {at(0.25) + i: 0x5A for i in range(4)}),
        "1 byte flipped at 90 %": (data, {at(0.90): 0x01}),
        "cut at 90 %": (data[: at(0.90)], {}),
        "1 byte flipped in net.xml": (data, {att.offset + att.length // 2: 0x10}),
        "1 byte flipped in a message index": (data, {index_at + 20: 0x10}),
        "1 byte flipped in the summary": (data, {summary_at + 20: 0x01}),
    }
    for name, (base, flips) in cases.items():
        bad = bytearray(base)
        for pos, mask in flips.items():
            bad[pos] ^= mask
        path = root / "bad.mcap"
        path.write_bytes(bytes(bad))
        info = scan_file(path)
        ids = [e.episode_id for e in info.episodes]
        print(f"- {name}: {len(ids)} episodes read {ids}")
        for d in info.damaged:
            print(f"    {d.describe(Path(path.name))}")
        if not info.complete:
            print(f"    no footer: cut at byte {info.cut_at}")


if __name__ == "__main__":
    main()
