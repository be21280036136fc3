"""Serve a saved recording to Rerun's web viewer, for machines without a display.

The SDK's ``serve_grpc``/``serve_web_viewer`` listen on every interface and cannot be
told otherwise, so the recording is saved to an .rrd first and served by the ``rerun``
executable of the same rerun-sdk, which takes a bind address::

    rerun FILE.rrd --serve-web --bind 127.0.0.1 --web-viewer-port 9090 --port 9876

The web viewer is then at ``http://127.0.0.1:9090/?url=rerun+http://127.0.0.1:9876/proxy``
(URL-encoded). On a remote machine, forward both ports (``ssh -L 9090:127.0.0.1:9090
-L 9876:127.0.0.1:9876 host``) and open that URL locally.
"""

from __future__ import annotations

import logging
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

log = logging.getLogger(__name__)

WILDCARDS = ("0.0.0.0", "::", "")


class ServeError(RuntimeError):
    """The web viewer could not be started (no ``rerun`` executable, a port in use...)."""


def rerun_executable() -> str | None:
    """The SDK's own ``rerun`` binary (not its Python launcher, whose child would outlive
    a terminated launcher), else the ``rerun`` beside this interpreter or on PATH."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).parent / "rerun"
        if binary.is_file():
            return str(binary)
    except ImportError:
        pass
    here = Path(sys.executable).parent / "rerun"
    if here.exists():
        return str(here)
    return shutil.which("rerun")


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM when the parent dies, even by SIGKILL."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG


def viewer_url(bind: str, web_port: int, grpc_port: int) -> str:
    """The address to open in a browser; a wildcard bind is shown as this host's name."""
    host = socket.gethostname() if bind in WILDCARDS else bind
    shown = f"[{host}]" if ":" in host else host
    proxy = f"rerun+http://{shown}:{grpc_port}/proxy"
    return f"http://{shown}:{web_port}/?url={quote(proxy, safe='')}"


def port_free(bind: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind if bind not in WILDCARDS else "", port))
        except OSError:
            return False
    return True


def _listening(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


@dataclass(kw_only=True)
class WebViewer:
    """A running ``rerun --serve-web`` child process; :meth:`stop` ends it."""

    process: subprocess.Popen[bytes]
    url: str
    bind: str
    web_port: int
    grpc_port: int

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self, timeout: float = 5.0) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def serve_rrd(
    rrd: str | Path,
    *,
    bind: str = "127.0.0.1",
    web_port: int = 9090,
    grpc_port: int = 9876,
    ready_timeout_s: float = 20.0,
) -> WebViewer:
    """Start the web viewer over ``rrd`` and return once both ports answer.

    The server's own output goes to ``RRD.serve.log`` beside the recording.
    """
    exe = rerun_executable()
    if exe is None:
        raise ServeError("the `rerun` executable (from rerun-sdk) was not found")
    for name, port in (("web", web_port), ("gRPC", grpc_port)):
        if not port_free(bind, port):
            raise ServeError(f"{name} port {port} on {bind or '*'} is in use")
    cmd = [exe, str(rrd), "--serve-web", "--bind", bind]
    cmd += ["--web-viewer-port", str(web_port), "--port", str(grpc_port)]
    log.info("starting %s", " ".join(cmd))
    log_path = Path(rrd).with_suffix(".serve.log")
    with log_path.open("wb") as sink:  # the child keeps its own copy of the descriptor
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=sink,
            stderr=sink,
            preexec_fn=_die_with_parent,
        )
    probe = "127.0.0.1" if bind in WILDCARDS else bind
    probe = "::1" if bind == "::" else probe
    deadline = time.monotonic() + ready_timeout_s
    while not (_listening(probe, web_port) and _listening(probe, grpc_port)):
        if proc.poll() is not None:
            err = log_path.read_text(errors="replace")
            last = [line for line in err.splitlines() if line.strip()][-1:] or ["no output"]
            raise ServeError(f"`rerun --serve-web` exited with code {proc.returncode}: {last[0]}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise ServeError(f"`rerun --serve-web` did not listen within {ready_timeout_s:.0f} s")
        time.sleep(0.2)
    return WebViewer(
        process=proc,
        url=viewer_url(bind, web_port, grpc_port),
        bind=bind,
        web_port=web_port,
        grpc_port=grpc_port,
    )
