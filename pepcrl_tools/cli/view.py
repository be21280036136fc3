"""``pepcrl-tools view``: one recorded episode in Rerun, from the log alone."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal, cast

import typer

from pepcrl_tools.cli.common import UserError, cli_errors, console


@cli_errors
def view(
    path: Annotated[
        Path,
        typer.Argument(exists=True, help="A run folder or a single .mcap log file."),
    ],
    episode: Annotated[
        int | None,
        typer.Option("--episode", "-e", help="Episode id (default: the first complete one)."),
    ] = None,
    save: Annotated[
        Path | None,
        typer.Option("--save", help="Write the recording, blueprint included, to this .rrd file."),
    ] = None,
    spawn: Annotated[bool, typer.Option("--spawn", help="Open it in a new Rerun viewer.")] = False,
    serve: Annotated[
        bool,
        typer.Option(
            "--serve", help="Serve it in Rerun's web viewer until Ctrl-C (prints the URL)."
        ),
    ] = False,
    bind: Annotated[
        str,
        typer.Option(help="--serve: address to listen on (0.0.0.0 for every interface)."),
    ] = "127.0.0.1",
    web_port: Annotated[
        int, typer.Option(min=1, max=65535, help="--serve: HTTP port of the web viewer.")
    ] = 9090,
    grpc_port: Annotated[
        int, typer.Option(min=1, max=65535, help="--serve: gRPC port the viewer reads from.")
    ] = 9876,
    detail: Annotated[
        str,
        typer.Option(help="full: background vehicles too (when recorded); agents: only agents."),
    ] = "full",
) -> None:
    """Turn a recorded episode into a Rerun recording: map, congestion, vehicles, trails,
    targets, captures, attention W_g, rewards and Q-values, training views.

    Without --save/--spawn/--serve the recording is saved as RUN-epK.rrd in the current
    folder (open it with `rerun FILE.rrd`). --serve needs no display: it serves the
    episode to a browser, on 127.0.0.1 unless --bind says otherwise (from another
    machine: ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 HOST, then open the URL).
    """
    from analysis.rerun_view import view_run

    chosen = [
        name
        for name, on in (("--save", save is not None), ("--spawn", spawn), ("--serve", serve))
        if on
    ]
    if len(chosen) > 1:
        raise UserError(f"choose one of --save, --spawn, --serve (got {' and '.join(chosen)})")
    if detail not in ("full", "agents"):
        raise UserError(f"--detail {detail!r}: expected 'full' or 'agents'")
    sink: Literal["save", "spawn", "serve"] = "spawn" if spawn else "serve" if serve else "save"
    out: Path | Callable[[Any], Path] | None = None
    if serve:
        if web_port == grpc_port:
            raise UserError(f"--web-port and --grpc-port are both {web_port}")
        _serve(path, episode, detail, bind=bind, web_port=web_port, grpc_port=grpc_port)
        return
    if sink == "save" and save is None:
        out = lambda info: Path.cwd() / _default_name(path, info.episode_id)  # noqa: E731
    elif sink == "save" and save is not None:
        out = save
        if out.suffix != ".rrd":
            raise UserError(f"--save {out}: the file name must end in .rrd")
        if out.exists() and out.is_dir():
            raise UserError(f"--save {out}: is a folder")
        if not out.parent.is_dir():
            raise UserError(f"--save {out}: folder {out.parent} does not exist")
        if out.resolve() == path.resolve():
            raise UserError(f"--save {out}: would overwrite the log itself")

    if sink == "spawn":
        _check_spawn()
    with console.status(f"reading {path} and building the recording…"):
        try:
            result = view_run(
                path,
                episode=episode,
                sink=sink,
                out=out,
                detail=cast(Literal["full", "agents"], detail),
            )
        except RuntimeError as exc:
            if sink != "spawn":
                raise
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else "no answer"
            raise UserError(
                f"--spawn: no Rerun viewer reachable ({first}); use --save FILE.rrd or --serve"
            ) from None
    _report(result)
    if sink == "save":
        console.print(f"saved {result.out}  (open with: rerun {result.out})", highlight=False)
    else:
        console.print("sent to a spawned Rerun viewer", highlight=False)


def _report(result: Any) -> None:
    info, stats = result.info, result.stats
    for problem in result.problems:
        console.print(f"[yellow]note:[/] {problem}", highlight=False)
    outcome = "success" if info.success else "truncated"
    console.print(
        f"episode {info.episode_id}: {info.map_name} {info.scenario} {info.algo}, "
        f"{info.steps} steps, {outcome}"
        + (f", {result.updates} learner updates" if result.updates else ""),
        highlight=False,
    )
    console.print(
        f"{len(stats.rows)} entities in {result.load_seconds + result.log_seconds:.2f} s "
        f"(read {result.load_seconds:.2f} s, build {result.log_seconds:.2f} s)",
        highlight=False,
    )


def _serve(
    path: Path, episode: int | None, detail: str, *, bind: str, web_port: int, grpc_port: int
) -> None:
    """Save the recording to a temporary .rrd and serve it with `rerun --serve-web`."""
    import tempfile

    from analysis.rerun_serve import ServeError, port_free, serve_rrd
    from analysis.rerun_view import view_run

    for name, port in (("--web-port", web_port), ("--grpc-port", grpc_port)):
        if not port_free(bind, port):
            raise UserError(f"{name} {port}: in use on {bind} (pick another port)")
    with tempfile.TemporaryDirectory(prefix="pepcrl-view-") as tmp:
        rrd = Path(tmp) / _default_name(path, 0 if episode is None else episode)
        with console.status(f"reading {path} and building the recording…"):
            result = view_run(
                path,
                episode=episode,
                sink="save",
                out=rrd,
                detail=cast(Literal["full", "agents"], detail),
            )
        _report(result)
        try:
            viewer = serve_rrd(rrd, bind=bind, web_port=web_port, grpc_port=grpc_port)
        except ServeError as exc:
            raise UserError(f"--serve: {exc}") from None
        try:
            console.print(f"web viewer: {viewer.url}", highlight=False, soft_wrap=True)
            console.print(
                f"listening on {bind} (ports {web_port} and {grpc_port}); press Ctrl-C to stop",
                highlight=False,
            )
            while viewer.alive():
                time.sleep(0.5)
            raise UserError(f"--serve: the viewer server exited (code {viewer.process.returncode})")
        finally:
            viewer.stop()


def _check_spawn() -> None:
    """--spawn starts a native viewer: it needs the ``rerun`` executable and a display."""
    import os
    import shutil
    import sys

    here = Path(sys.executable).parent / "rerun"
    if shutil.which("rerun") is None and not here.exists():
        raise UserError(
            "--spawn: the `rerun` viewer is not on PATH; use --save FILE.rrd or --serve"
        )
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise UserError(
            "--spawn: no display (DISPLAY and WAYLAND_DISPLAY are unset) to open a viewer "
            "on; use --save FILE.rrd, or --serve for a browser"
        )


def _default_name(path: Path, episode: int) -> str:
    stem = path.name[: -len(".mcap")] if path.name.endswith(".mcap") else path.name
    return f"{stem or 'run'}-ep{episode}.rrd"
