"""`pepcrl-tools view RUN --serve`: the episode in Rerun's web viewer, for headless machines.

The default suite checks the server: 127.0.0.1 unless told otherwise, the URL printed,
the page served, and Ctrl-C ending it and its ``rerun`` child. The slow test opens the
URL in headless Chromium (``tests/webshot.py``) and checks from the screenshot's pixels
that the map has been drawn.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import webshot
from typer.testing import CliRunner

from analysis.rerun_serve import viewer_url
from pepcrl_tools.cli.main import app

TOOL = Path(sys.executable).with_name("pepcrl-tools")
MAP_BACKGROUND = np.array([24, 24, 28])  # the map view's background (analysis/rerun_blueprint)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serve") / "run"
    args = ["record", "--map", "tiny", "--scenario", "P3-E1", "--algo", "greedy"]
    args += ["--episodes", "1", "--seed", "3", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return out


def listening(port: int) -> list[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} has them) that listen on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            addr, hexport = fields[1].rsplit(":", 1)
            if int(hexport, 16) == port and fields[3] == "0A":  # 0A: LISTEN
                found.append(addr)
    return found


def children_serving(port: int) -> list[int]:
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"--serve-web" in cmd and str(port).encode() in cmd:
            pids.append(int(proc.name))
    return pids


class Served:
    """`pepcrl-tools view RUN --serve` in a subprocess, up to its URL line."""

    def __init__(self, run: Path, *extra: str, timeout: float = 180.0) -> None:
        self.web, self.grpc = free_port(), free_port()
        self.proc = subprocess.Popen(
            [str(TOOL), "view", str(run), "--serve", "--web-port", str(self.web)]
            + ["--grpc-port", str(self.grpc), *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "COLUMNS": "200"},
        )
        self.lines: list[str] = []
        deadline = time.monotonic() + timeout
        self.url = ""
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            found = re.search(r"web viewer: (\S+)", line)
            if found:
                self.url = found.group(1)
                self.lines.append(self.proc.stdout.readline())
                break
        assert self.url, "".join(self.lines)

    def stop(self) -> int:
        # generous: on a loaded machine the interpreter's own exit (torch, libsumo) is slow
        self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=120)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()


def test_serve_binds_loopback_prints_url_and_stops_on_ctrl_c(run: Path) -> None:
    served = Served(run)
    try:
        assert served.url == viewer_url("127.0.0.1", served.web, served.grpc)
        assert served.url.startswith(f"http://127.0.0.1:{served.web}/?url=rerun%2Bhttp")
        for port in (served.web, served.grpc):
            addrs = listening(port)
            assert addrs and set(addrs) == {"0100007F"}, (port, addrs)  # 127.0.0.1 only
        with urllib.request.urlopen(f"http://127.0.0.1:{served.web}/", timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read(4096).lower()
        assert children_serving(served.web)
    finally:
        code = served.stop()
    assert code == 130
    deadline = time.monotonic() + 10
    while children_serving(served.web) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not children_serving(served.web), "the rerun server outlived the command"


def test_serve_port_in_use_is_one_line_exit_2(run: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        result = CliRunner().invoke(app, ["view", str(run), "--serve", "--web-port", str(port)])
    assert result.exit_code == 2
    text = result.output.strip()
    assert len(text.splitlines()) == 1 and str(port) in text and "Traceback" not in text


def test_viewer_url_forms() -> None:
    assert viewer_url("127.0.0.1", 9090, 9876) == (
        "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
    )
    assert viewer_url("::1", 1, 2).startswith("http://[::1]:1/?url=rerun%2Bhttp%3A%2F%2F%5B")
    assert socket.gethostname() in viewer_url("0.0.0.0", 1, 2)


def map_pixels(png: Path) -> tuple[int, int]:
    """(pixels of the map view's background, pixels drawn on it) in a screenshot.

    The map view is the largest area of its dark background colour; what differs from
    that colour by more than 40 inside its bounding box is road, lane, vehicle or label.
    """
    from PIL import Image

    rgb = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    bg = np.abs(rgb - MAP_BACKGROUND).max(axis=2) <= 3
    if bg.sum() == 0:
        return 0, 0
    rows, cols = np.flatnonzero(bg.any(axis=1)), np.flatnonzero(bg.any(axis=0))
    box = rgb[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    drawn = np.abs(box - MAP_BACKGROUND).max(axis=2) > 40
    return int(bg.sum()), int(drawn.sum())


@pytest.mark.slow
def test_served_view_draws_the_map_in_headless_chromium(run: Path, tmp_path: Path) -> None:
    if webshot.find_chromium() is None:
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium)")
    served = Served(run)
    png = tmp_path / "served.png"
    seen: list[tuple[int, int]] = []
    try:
        with webshot.Chromium(width=1400, height=800) as browser:
            browser.screenshot(served.url, png, wait_s=25.0)
            seen.append(map_pixels(png))
            # a busy machine loads the viewer slowly: look again every 10 s, up to 3 min
            deadline = time.monotonic() + 180
            while not drawn_map(*seen[-1]) and time.monotonic() < deadline:
                time.sleep(10)
                browser.capture(png)
                seen.append(map_pixels(png))
    finally:
        served.stop()
    # the map view fills a good part of the page, and roads and agents are drawn on it
    assert drawn_map(*seen[-1]), seen


def drawn_map(background: int, drawn: int) -> bool:
    return background > 0.15 * 1400 * 800 and drawn > 2000
