"""Screenshots of the Rerun view as a browser shows it (issue 15, item 13).

Each episode is turned into an .rrd by ``pepcrl-tools view --save``, served by
``rerun FILE.rrd --serve-web --bind 127.0.0.1`` (what ``view --serve`` runs), opened in
headless Chromium over its DevTools protocol (``tests/webshot.py``), left ``--wait``
seconds to load, and captured; the PNG is shrunk and quantised to stay small.

    python experiments/view_screenshots.py --tag after --out docs/screenshots
    python experiments/view_screenshots.py --run RUN --episode 3 --tag after

Without ``--run`` it records what it shows: two epochs of pepcrl on grid3x3 P6-E3
(attention, Q-values and learner updates; a few minutes of CPU) and one greedy episode,
into a temporary folder, or into ``--data DIR`` to be reused by the next call. The
"before" images in docs/screenshots were made by this script before the item-13
changes (after the split of rerun_view.py, whose output is main's at 7bd878b), the
"after" ones at the head.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import webshot  # noqa: E402

from analysis.rerun_serve import serve_rrd  # noqa: E402

BIN = Path(sys.executable).parent
TOOL = str(BIN / "pepcrl-tools")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def record_examples(folder: Path) -> list[tuple[str, Path, int]]:
    """(name, run, episode) of a short pepcrl training run and a greedy episode."""
    common = ["--map", "grid3x3", "--scenario", "P6-E3", "--seed", "1"]
    train = folder / "pepcrl"
    greedy = folder / "greedy"
    examples = [("pepcrl-train", train, 3), ("pepcrl-test", train, 5), ("greedy", greedy, 0)]
    if train.exists() and greedy.exists():  # recorded by an earlier call with this --data
        return examples
    subprocess.run(
        [TOOL, "record", *common, "--algo", "pepcrl", "--epochs", "2"]
        + ["--episodes-per-epoch", "2", "--max-cap", "12", "--updates-per-epoch", "10"]
        + ["--test-episodes", "1", "--out", str(train)],
        check=True,
    )
    subprocess.run(
        [TOOL, "record", *common, "--algo", "greedy", "--episodes", "1", "--out", str(greedy)],
        check=True,
    )
    # episode 3: the first training episode of epoch 1 (after the learner update),
    # episode 5: that epoch's greedy test episode
    return examples


def shoot(rrd: Path, png: Path, *, wait_s: float, width: int, height: int) -> None:
    """Serve ``rrd`` as ``view --serve`` does, and screenshot the web viewer."""
    viewer = serve_rrd(rrd, web_port=free_port(), grpc_port=free_port())
    try:
        with webshot.Chromium(width=width, height=height) as browser:
            browser.screenshot(viewer.url, png, wait_s=wait_s)
    finally:
        viewer.stop()


def shrink(png: Path, width: int) -> None:
    from PIL import Image

    img = Image.open(png).convert("RGB")
    if img.width > width:
        img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(png, optimize=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tag", required=True, help="before or after: the file-name suffix")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshots")
    ap.add_argument("--run", type=Path, help="show this run instead of recording examples")
    ap.add_argument("--episode", type=int, default=0)
    ap.add_argument("--data", type=Path, help="keep (and reuse) the recorded examples here")
    ap.add_argument("--wait", type=float, default=40.0, help="seconds for the viewer to load")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--keep-width", type=int, default=1200, help="width of the saved PNG")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="view-shots-") as tmp:
        folder = Path(tmp)
        if args.run is not None:
            examples = [(args.run.name, args.run, args.episode)]
        else:
            data = args.data or folder
            data.mkdir(parents=True, exist_ok=True)
            examples = record_examples(data)
        for name, run, episode in examples:
            rrd = folder / f"{name}.rrd"
            subprocess.run(
                [TOOL, "view", str(run), "--episode", str(episode), "--save", str(rrd)],
                check=True,
            )
            png = args.out / f"{name}-{args.tag}.png"
            shoot(rrd, png, wait_s=args.wait, width=args.width, height=args.height)
            shrink(png, args.keep_width)
            print(f"{png}  ({png.stat().st_size // 1024} KiB)")


if __name__ == "__main__":
    main()
