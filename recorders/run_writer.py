"""A run folder: its manifest, its lock, and the rotated MCAP files of :class:`RunWriter`.

Split out of :mod:`recorders.writer` (which still exports ``RunWriter``, ``lock_run``,
``unlock_run`` and ``LOCK_NAME``); the rotation rule is in that module's docstring.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from pepcrl_tools.procs import section
from recorders import writer as _writer
from recorders.episode_writer import EpisodeWriter
from recorders.errors import LogError
from recorders.meta import EpisodeMeta, _json_default, _net_bytes, coerce_meta
from recorders.writer import (
    DEFAULT_BATCH_FRAMES,
    DEFAULT_CHUNK_BYTES,
    DEFAULT_ROTATE_BYTES,
    LogWriter,
    map_sha256,
)

log = logging.getLogger("recorders.writer")


LOCK_NAME = ".lock"
_HELD: dict[Path, list[Any]] = {}
"""Run folders this process holds the lock of: resolved path -> [fd, holders]."""


def lock_run(run_dir: str | Path) -> None:
    """Take the run folder's lock (``RUN/.lock``, an exclusive ``flock``), or raise a
    one-line :class:`LogError` if another process holds it: two ``--resume`` of one run
    at once would number their files alike. Reentrant within a process; the kernel
    drops the lock when the process dies, so a crash never leaves a stale lock."""
    key = Path(run_dir).resolve()
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        return
    path = key / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise LogError(f"{run_dir}: cannot lock the run folder ({exc.strerror})") from None
    try:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        finally:
            os.close(fd)
        raise LogError(
            f"{run_dir}: another pepcrl-tools process (pid {other}) is recording into this "
            "run; wait for it to end"
        ) from None
    except ImportError:  # no flock on this platform: no lock
        pass
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
    _HELD[key] = [fd, 1]


def unlock_run(run_dir: str | Path) -> None:
    """Release one hold of :func:`lock_run` (the last one closes the lock)."""
    key = Path(run_dir).resolve()
    held = _HELD.get(key)
    if held is None:
        return
    held[1] -= 1
    if held[1] <= 0:
        del _HELD[key]
        with contextlib.suppress(OSError):
            os.close(held[0])


class _GuardedFile:
    """A log file that turns a failed write (a full disk, say) into one-line
    :class:`LogError` naming the file, and refuses every write after the first failure,
    so what is on disk stays a clean prefix the reader recovers."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh = open(path, "xb")  # noqa: SIM115 - closed in close()
        self.failed: str | None = None

    def _fail(self, exc: OSError) -> LogError:
        self.failed = exc.strerror or str(exc)
        return LogError(
            f"{self.path}: cannot write ({self.failed}); the episodes finished before it are kept"
        )

    def write(self, data: bytes) -> int:
        if self.failed is not None:
            raise LogError(f"{self.path}: not written after an earlier error ({self.failed})")
        try:
            return self._fh.write(data)
        except OSError as exc:
            raise self._fail(exc) from None

    def flush(self) -> None:
        if self.failed is not None:
            return
        try:
            self._fh.flush()
        except OSError as exc:
            raise self._fail(exc) from None

    def tell(self) -> int:
        return self._fh.tell()

    def fileno(self) -> int:
        return self._fh.fileno()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._fh.close()


class RunWriter:
    """A run folder: ``manifest.json`` plus rotated ``part-NNNNN.mcap`` files.

    ``manifest`` is stored as given, with ``schema_version`` and ``format`` added. The
    folder must not already hold a run (nothing recorded is ever overwritten); to add to
    a recorded run use :meth:`reopen`. See the module docstring for the rotation rule and
    crash safety.
    """

    def __init__(
        self,
        run_dir: str | Path,
        *,
        manifest: Mapping[str, Any],
        net_xml: bytes | str | Path | None = None,
        rotate_bytes: int = DEFAULT_ROTATE_BYTES,
        rotate_on_epoch: bool = False,
        chunk_size: int = DEFAULT_CHUNK_BYTES,
        fsync: bool = True,
        wall_times: bool = True,
        batch_frames: int = DEFAULT_BATCH_FRAMES,
    ) -> None:
        self.run_dir = Path(run_dir)
        self._batch_frames = batch_frames
        if self.run_dir.exists():
            if not self.run_dir.is_dir():
                raise LogError(f"{self.run_dir}: exists and is not a folder")
            if (self.run_dir / "manifest.json").exists() or any(self.run_dir.glob("*.mcap")):
                raise LogError(f"{self.run_dir}: already holds a recorded run; pick a new folder")
        net = _net_bytes(net_xml)
        manifest = dict(manifest)
        manifest.setdefault("format", "pepcrl-log")
        manifest["schema_version"] = _writer.SCHEMA_VERSION  # (patchable there)
        if net is not None:
            manifest.setdefault("map_sha256", map_sha256(net))
        manifest.setdefault("run_id", str(manifest.get("run_id") or self.run_dir.name))
        try:
            text = json.dumps(
                manifest, indent=2, sort_keys=True, default=_json_default, allow_nan=False
            )
        except ValueError as exc:  # NaN or infinity somewhere in the configs
            raise LogError(f"{self.run_dir}: the manifest would hold {exc}") from None
        made_dir = not self.run_dir.exists()
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise LogError(
                f"{self.run_dir}: cannot create the run folder ({exc.strerror or exc})"
            ) from None
        lock_run(self.run_dir)
        tmp = self.run_dir / "manifest.json.tmp"
        try:
            tmp.write_text(text)
            os.replace(tmp, self.run_dir / "manifest.json")
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            self._made_dir = made_dir
            self._undo_start()
            raise LogError(
                f"{self.run_dir}: cannot write the manifest ({exc.strerror or exc})"
            ) from None
        self._configure(
            manifest, net, rotate_bytes=rotate_bytes, rotate_on_epoch=rotate_on_epoch,
            chunk_size=chunk_size, fsync=fsync, wall_times=wall_times,
        )  # fmt: skip
        self._new_run = True
        self._made_dir = made_dir

    def _configure(
        self,
        manifest: dict[str, Any],
        net: bytes | None,
        *,
        rotate_bytes: int,
        rotate_on_epoch: bool,
        chunk_size: int,
        fsync: bool,
        wall_times: bool,
        part: int = -1,
        clock: int = 0,
        counters: tuple[int, int] = (0, 0),
    ) -> None:
        self._net = net
        self.manifest = manifest
        self.run_id = str(manifest.get("run_id") or self.run_dir.name)
        self.rotate_bytes = rotate_bytes
        self.rotate_on_epoch = rotate_on_epoch
        self._chunk_size = chunk_size
        self._fsync = fsync
        self._wall_times = wall_times
        self._part = part
        self._file: _GuardedFile | None = None
        self._log: LogWriter | None = None
        self._clock = clock
        self._counters = counters
        self.files: list[Path] = []
        self._closed = False
        self._new_run = False
        self._made_dir = False
        self._recorded = False
        """A finished episode or a learner record went to one of this writer's files."""

    @classmethod
    def reopen(
        cls,
        run_dir: str | Path,
        *,
        net_xml: bytes | str | Path | None = None,
        rotate_bytes: int = DEFAULT_ROTATE_BYTES,
        rotate_on_epoch: bool = False,
        chunk_size: int = DEFAULT_CHUNK_BYTES,
        fsync: bool = True,
        wall_times: bool = True,
        batch_frames: int = DEFAULT_BATCH_FRAMES,
    ) -> RunWriter:
        """Add to a recorded run (e.g. a resumed training): new files are numbered after
        the last part, the run clock and the update numbers continue after the last
        record found. Nothing already in the folder is changed, the manifest included; a
        file cut short by a crash stays as it is (the reader recovers it)."""
        from recorders.reader import open_run

        run_dir = Path(run_dir)
        if not (run_dir / "manifest.json").is_file():
            raise LogError(f"{run_dir}: no recorded run to reopen (no manifest.json)")
        lock_run(run_dir)
        try:
            run = open_run(run_dir)
        except BaseException:
            unlock_run(run_dir)
            raise
        parts = [int(p.stem.split("-")[-1]) for p in run_dir.glob("part-*.mcap")
                 if p.stem.split("-")[-1].isdigit()]  # fmt: skip
        clock = max((f.last_clock for f in run.files), default=-1) + 1
        counters = (
            max((u.update for u in run.updates()), default=-1) + 1,
            max((u.update for u in run.pn_updates()), default=-1) + 1,
        )
        self = cls.__new__(cls)
        self.run_dir = run_dir
        self._batch_frames = batch_frames
        self._configure(
            dict(run.manifest), _net_bytes(net_xml), rotate_bytes=rotate_bytes,
            rotate_on_epoch=rotate_on_epoch, chunk_size=chunk_size, fsync=fsync,
            wall_times=wall_times, part=max(parts, default=-1), clock=clock, counters=counters,
        )  # fmt: skip
        return self

    # -- files -------------------------------------------------------------------------
    def _open_next(self) -> LogWriter:
        counters = self._counters
        if self._log is not None:
            counters = (self._log.next_update, self._log.next_pn_update)
            self._counters = counters
        self._close_file("rotated")
        self._part += 1
        path = self.run_dir / f"part-{self._part:05d}.mcap"
        try:
            self._file = _GuardedFile(path)
        except OSError as exc:
            raise LogError(f"{path}: cannot create the log file ({exc.strerror})") from None
        self.files.append(path)
        self._log = LogWriter(
            self._file,  # type: ignore[arg-type]
            net_xml=self._net,
            run_id=self.run_id,
            part=self._part,
            clock=self._clock,
            chunk_size=self._chunk_size,
            fsync=self._fsync,
            wall_times=self._wall_times,
            batch_frames=self._batch_frames,
        )
        self._log.next_update, self._log.next_pn_update = counters
        log.debug("recording to %s", path)
        return self._log

    def _close_file(self, reason: str) -> None:
        try:
            if self._log is not None:
                self._recorded = self._recorded or self._log.has_records
                if self._file is not None and self._file.failed is not None:
                    pass  # a file that failed a write gets nothing more: it stays a prefix
                else:
                    self._log.close(reason)
                self._clock = self._log.clock
        finally:
            self._log = None
            if self._file is not None:
                self._file.close()
                self._file = None

    def _current(self) -> LogWriter:
        if self._closed:
            raise LogError(f"{self.run_dir}: run writer is closed")
        return self._log if self._log is not None else self._open_next()

    # -- API ---------------------------------------------------------------------------
    def _rotating(self, epoch: int) -> LogWriter:
        """The file to write to, after rotating if the rule says so (module docstring)."""
        cur = self._current()
        if not cur.episode_open and cur.has_records:
            if cur.tell() >= self.rotate_bytes or (
                self.rotate_on_epoch and epoch >= 0 and cur.epochs and epoch not in cur.epochs
            ):
                cur = self._open_next()
        return cur

    @section
    def begin_episode(self, meta: EpisodeMeta | Mapping[str, Any] | Any) -> EpisodeWriter:
        """Start an episode (in a new file if the rotation rule says so)."""
        m = coerce_meta(meta)
        return self._rotating(m.epoch).begin_episode(m)

    @section
    def write_update(self, **kwargs: Any) -> None:
        """See :meth:`LogWriter.write_update`."""
        self._rotating(int(kwargs.get("epoch", -1))).write_update(**kwargs)

    @section
    def write_pn_update(self, **kwargs: Any) -> None:
        """See :meth:`LogWriter.write_pn_update`."""
        self._rotating(int(kwargs.get("epoch", -1))).write_pn_update(**kwargs)

    @section
    def write_checkpoint(self, **kwargs: Any) -> None:
        """See :meth:`LogWriter.write_checkpoint`."""
        self._rotating(int(kwargs.get("epoch", -1))).write_checkpoint(**kwargs)

    @section
    def flush(self) -> None:
        """Make everything written so far durable (closes the current chunk)."""
        if self._log is not None:
            self._log.flush()

    @section
    def close(self, reason: str = "closed", *, failed: bool = False) -> None:
        """Abort an open episode with ``reason`` and finish the current file.

        ``failed`` (an exception ends the ``with`` block): a new run in which nothing was
        recorded yet (no finished episode, no learner record) is removed again, so the
        folder does not block a retry; anything recorded is kept, always."""
        if self._closed:
            return
        self._closed = True
        try:
            self._close_file(reason)
        finally:
            if failed and self._new_run and not self._recorded:
                self._undo_start()
            unlock_run(self.run_dir)

    def _undo_start(self) -> None:
        """Remove what a start that recorded nothing made: its empty log files, the
        manifest, the lock, and the folder if this writer created it and it is empty."""
        made = [*getattr(self, "files", []), self.run_dir / "manifest.json"]
        for path in [*made, self.run_dir / LOCK_NAME]:
            with contextlib.suppress(OSError):
                path.unlink()
        unlock_run(self.run_dir)
        if getattr(self, "_made_dir", False):
            with contextlib.suppress(OSError):
                self.run_dir.rmdir()
        log.info("nothing was recorded: removed the run folder's start in %s", self.run_dir)

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close("closed")
        else:
            self.close(f"interrupted: {exc_type.__name__}", failed=True)
