"""A run folder (or one log file) opened for reading: :func:`open_run` and :class:`Run`.

A run lists the complete episodes of all its files in recording order, says in
``problems`` what it dropped, loads episodes' frames on request and iterates the learner
records (updates, PN updates, checkpoints). :func:`read_manifest` reads and checks a run
folder's ``manifest.json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from recorders.decode import _build, _EpisodeCollector, _Parts
from recorders.errors import LogError
from recorders.mcap_walk import _NS, _check_version, _read_bytes, _walk
from recorders.records import (
    CheckpointRecord,
    EpisodeData,
    EpisodeRef,
    FileInfo,
    PNUpdateRecord,
    UpdateRecord,
)
from recorders.scan import scan_file
from recorders.schema import (
    MESSAGES,
    parse_version,
)


class Run:
    """A run folder or a single log file, opened by :func:`open_run`."""

    def __init__(
        self, path: Path, manifest: dict[str, Any], files: list[FileInfo], problems: list[str]
    ) -> None:
        self.path = path
        self.manifest = manifest
        self.files = files
        self.problems = problems
        self.episodes: list[EpisodeRef] = [e for f in files for e in f.episodes]
        """Complete episodes, in recording order."""

    @property
    def schema_version(self) -> str:
        for f in self.files:
            if f.schema_version:
                return f.schema_version
        return str(self.manifest.get("schema_version", ""))

    def network_xml(self) -> bytes:
        """The ``net.xml`` attached to the first file that carries one."""
        for f in self.files:
            if f.has_net:
                w = _walk(f.path, _read_bytes(f.path), lambda *a: None, stop_after_header=True)
                if w.net_xml is not None:
                    return w.net_xml
        raise LogError(f"{self.path}: no log file carries the road network (net.xml)")

    def _collect(
        self,
        refs: Iterable[EpisodeRef] | None,
        build: Callable[[EpisodeRef, _Parts], Any],
        *,
        background: bool,
        policy: bool,
    ) -> Iterator[tuple[EpisodeRef, Any]]:
        chosen = self.episodes if refs is None else list(refs)
        by_file: dict[Path, list[EpisodeRef]] = {}
        for r in chosen:
            by_file.setdefault(r.file, []).append(r)
        for path, rs in by_file.items():
            col = _EpisodeCollector(rs, build, background=background, policy=policy)
            window = None
            if all(r.byte_end for r in rs):
                window = (min(r.byte_start for r in rs), max(r.byte_end for r in rs))
            _walk(path, _read_bytes(path), col, byte_range=window, only=col.topics)
            built = {id(r): out for r, out in col.finish()}
            for r in rs:
                yield r, built[id(r)]

    def iter_episode_data(
        self,
        refs: Iterable[EpisodeRef] | None = None,
        *,
        background: bool = True,
        policy: bool = True,
    ) -> Iterator[EpisodeData]:
        """Frames of ``refs`` (default: every complete episode), one pass per file.
        ``background=False`` / ``policy=False`` skip decoding those channels."""
        for _r, data in self._collect(refs, _build, background=background, policy=policy):
            yield data

    def load_episode(self, ref: EpisodeRef | int) -> EpisodeData:
        """All frames of one complete episode (a ref, or an episode id of this run)."""
        if not isinstance(ref, EpisodeRef):
            found = [e for e in self.episodes if e.episode_id == int(ref)]
            if not found:
                raise LogError(f"{self.path}: no complete episode {ref}")
            ref = found[0]
        return next(self.iter_episode_data([ref]))

    def _learner(self, topic: str, make: Callable[[Path, int, Any], Any]) -> Iterator[Any]:
        cls_name = {
            "/learner/update": "LearnerUpdate",
            "/learner/pn": "PNUpdate",
            "/learner/checkpoint": "Checkpoint",
        }[topic]
        cls = MESSAGES[cls_name]
        for f in self.files:
            if f.channels.get(topic) is None:
                continue
            out: list[Any] = []

            def visit(
                t: str,
                log_time: int,
                _s: int,
                body: memoryview,
                _f: Path = f.path,
                _out: list[Any] = out,
            ) -> None:
                if t == topic:
                    _out.append(make(_f, log_time // _NS, cls.FromString(bytes(body))))

            _walk(f.path, _read_bytes(f.path), visit)
            yield from out

    def updates(self) -> Iterator[UpdateRecord]:
        """Every ``/learner/update`` record, in order."""
        return self._learner(
            "/learner/update",
            lambda p, c, m: UpdateRecord(
                file=p,
                clock=c,
                update=int(m.update),
                epoch=int(m.epoch),
                agent=int(m.agent),
                pn_scores=np.array(m.pn_scores, np.float32),
                sampling_probs=np.array(m.sampling_probs, np.float32),
                chosen_ids=np.array(m.chosen_ids, np.int64),
                beta=float(m.beta),
                is_weights=np.array(m.is_weights, np.float32),
                dqn_loss=float(m.dqn_loss),
                epsilon=float(m.epsilon),
                target_loss=float(m.target_loss),
                actor_loss=float(m.actor_loss),
                entropy=float(m.entropy),
                losses=dict(zip(m.loss_names, (float(x) for x in m.loss_values), strict=False)),
            ),
        )

    def pn_updates(self) -> Iterator[PNUpdateRecord]:
        """Every ``/learner/pn`` record, in order."""
        return self._learner(
            "/learner/pn",
            lambda p, c, m: PNUpdateRecord(
                file=p,
                clock=c,
                update=int(m.update),
                epoch=int(m.epoch),
                delta_r=np.array(m.delta_r, np.float32),
                pn_loss=float(m.pn_loss),
            ),
        )

    def checkpoints(self) -> Iterator[CheckpointRecord]:
        """Every ``/learner/checkpoint`` record, in order."""
        return self._learner(
            "/learner/checkpoint",
            lambda p, c, m: CheckpointRecord(
                file=p,
                clock=c,
                epoch=int(m.epoch),
                agent=int(m.agent),
                sha256=m.sha256,
                path=m.path,
            ),
        )


_MANIFEST_TYPES: dict[str, tuple[type, ...]] = {
    "algo": (str,), "run_id": (str,), "map_name": (str,), "map_sha256": (str,),
    "scenario": (str,), "kind": (str,), "schema_version": (str,), "format": (str,),
    "net_file": (str,), "seed": (int,), "n_pursuers": (int,), "n_evaders": (int,),
    "n_background": (int,), "epochs": (int,), "episodes": (int,), "workers": (int,),
    "sim_config": (dict,), "train_config": (dict,), "dqn_config": (dict,),
    "pn_config": (dict,), "cognition_config": (dict,), "offline_config": (dict,),
}  # fmt: skip
"""The manifest fields that code reads, and their JSON types (null is allowed)."""


def read_manifest(path: str | Path) -> tuple[dict[str, Any], list[str]]:
    """A run's ``manifest.json`` as a dict, and what is wrong with it: unreadable, not a
    JSON object, or a known field of the wrong type (such fields are left out, so the
    rest can still be used). Never raises for a bad manifest."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return {}, [f"{path}: unreadable manifest: {exc}"]
    if not isinstance(raw, dict):
        return {}, [f"{path}: the manifest is a JSON {type(raw).__name__}, not an object"]
    problems = []
    out: dict[str, Any] = {}
    for key, value in raw.items():
        want = _MANIFEST_TYPES.get(key)
        bad = (
            want is not None
            and value is not None
            and (not isinstance(value, want) or (isinstance(value, bool) and bool not in want))
        )
        if bad and want is not None:
            names = {str: "a string", int: "an integer", dict: "an object"}
            problems.append(
                f"{path}: field {key!r} is {type(value).__name__} {json.dumps(value)[:40]}, "
                f"expected {names.get(want[0], want[0].__name__)}"
            )
            continue
        out[key] = value
    return out, problems


def open_run(
    path: str | Path, *, collect: Callable[[EpisodeRef, _Parts], Any] | None = None
) -> Run:
    """Open a run folder or one ``.mcap`` file. See the module docstring for errors.
    ``collect`` is passed to :func:`scan_file` for every file."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file or folder")
    if path.is_file():
        info = scan_file(path, collect=collect)
        manifest: dict[str, Any] = {}
        side = path.parent / "manifest.json"
        if side.is_file():
            manifest, _ignored = read_manifest(side)
        return Run(path, manifest, [info], list(info.problems))
    problems: list[str] = []
    manifest = {}
    mpath = path / "manifest.json"
    files = sorted(path.glob("*.mcap"))
    if mpath.is_file():
        manifest, bad = read_manifest(mpath)
        problems.extend(bad)
        if "schema_version" in manifest:
            try:
                parse_version(str(manifest["schema_version"]))
            except ValueError:
                problems.append(
                    f"{mpath}: unreadable schema version {manifest['schema_version']!r}"
                )
            else:  # a newer major refuses the run
                _check_version(mpath, str(manifest["schema_version"]), "manifest")
    elif not files:
        raise LogError(f"{path}: not a run folder (no manifest.json and no .mcap files)")
    else:
        problems.append(f"{path}: no manifest.json")
    infos: list[FileInfo] = []
    for f in files:
        try:
            info = scan_file(f, collect=collect)
        except LogError as exc:
            problems.append(str(exc))
            continue
        infos.append(info)
        problems.extend(info.problems)
    return Run(path, manifest, infos, problems)
