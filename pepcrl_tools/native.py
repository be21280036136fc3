"""The package's compiled helpers, built on first use (issue 17): the switch that turns
them on or off, and the build cache they share.

Two small C++ extension modules take the hot loops of a recorded step out of Python:
``pepcrl_tools/sim/_fastpath.cpp`` (the world's libsumo reads, :mod:`pepcrl_tools.sim.fastpath`)
and ``recorders/_stepcodec.cpp`` (a drained batch of frames as MCAP message records,
:mod:`recorders.stepcodec`). Each is compiled with the C++ compiler found (``$CXX``, else
``c++`` or ``g++``) into a cache folder (``$PEPCRL_FASTPATH_CACHE``, else
``$XDG_CACHE_HOME/pepcrl-tools``, else ``~/.cache/pepcrl-tools``) under a name that hashes
its source, the compiler command, whatever else it was built against and Python's
version, atomically (worker processes that build at once each install a whole file);
later processes load it from there, and a new build removes the earlier builds of the
same module. Nothing is installed with the package, and nothing else needs them: each
has a Python path that gives the same values and bytes.

``PEPCRL_FASTPATH`` chooses for both: ``auto`` (the default) uses a module where it
builds and falls back to Python where it does not, with one log line saying why; ``off``
never uses them; ``on`` raises :class:`FastPathError` where one cannot be had.
Imports nothing of the package but its error type.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType

from pepcrl_tools.errors import UserError

log = logging.getLogger(__name__)

FLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-ffp-contract=off")


class FastPathError(UserError, ValueError):
    """``PEPCRL_FASTPATH`` is not auto, on or off, or is on and a compiled module cannot
    be had (a configuration error: the CLI reports it in one line)."""


def mode() -> str:
    """``auto``, ``on`` or ``off``, from ``PEPCRL_FASTPATH``."""
    value = os.environ.get("PEPCRL_FASTPATH", "auto").strip().lower() or "auto"
    aliases = {"1": "on", "true": "on", "yes": "on", "0": "off", "false": "off", "no": "off"}
    value = aliases.get(value, value)
    if value not in ("auto", "on", "off"):
        raise FastPathError(f"PEPCRL_FASTPATH must be auto, on or off, not {value!r}")
    return value


def cache_dir() -> Path:
    explicit = os.environ.get("PEPCRL_FASTPATH_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pepcrl-tools"


def compiler() -> str | None:
    for name in (os.environ.get("CXX"), "c++", "g++"):
        if name and shutil.which(name):
            return name
    return None


def python_include() -> Path:
    """Python's own headers (``Python.h``); OSError where they are not installed."""
    path = Path(sysconfig.get_paths()["include"])
    if not (path / "Python.h").is_file():
        raise OSError(f"Python's headers are not in {path}")
    return path


def _build(target: Path, command: list[str]) -> None:
    """Compile into a temporary file beside ``target`` and move it there (atomic)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=target.stem + "-", suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        done = subprocess.run(
            [*command, "-o", tmp], capture_output=True, text=True, timeout=300, check=False
        )
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["(no message)"])[0]
            raise OSError(f"{command[0]} failed: {first}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def build(
    stem: str,
    source: Path,
    includes: Sequence[Path],
    built_against: str = "",
    link: Sequence[str] = (),
) -> Path:
    """The cached build of ``source`` (compiling it first where it is missing), named
    ``STEM-<16 hex>.so``, with the linker arguments ``link`` after it; OSError where there
    is no compiler or it fails."""
    cxx = compiler()
    if cxx is None:
        raise OSError("no C++ compiler (set CXX, or install g++)")
    command = [cxx, *FLAGS]
    for path in (*includes, python_include()):
        command += ["-I", str(path)]
    command += [str(source), *link]
    key = hashlib.sha256()
    key.update(source.read_bytes())
    key.update("\0".join(command).encode())
    key.update(f"{built_against}\0{sys.version}".encode())
    target = cache_dir() / f"{stem}-{key.hexdigest()[:16]}.so"
    if not target.is_file():
        _build(target, command)
        finished = re.compile(re.escape(stem) + r"-[0-9a-f]{16}\.so")
        for old in target.parent.glob(f"{stem}-*.so"):  # earlier versions' builds
            if old != target and finished.fullmatch(old.name):
                old.unlink(missing_ok=True)
    return target


class Helper:
    """One compiled helper: opened (built if need be) once a process, under the switch.

    ``opener`` builds and imports the module, raising OSError (or ImportError) where it
    cannot; ``what`` names it in errors and ``fallback`` says what is used instead."""

    def __init__(self, opener: Callable[[], ModuleType], what: str, fallback: str) -> None:
        self._open = opener
        self.what = what
        self.fallback = fallback
        self.load = functools.cache(self._load)
        """(the module or None, "compiled" or why not); ``load.cache_clear()`` retries."""
        self._warned: set[str] = set()

    def _load(self) -> tuple[ModuleType | None, str]:
        try:
            lib = self._open()
        except (OSError, ImportError, subprocess.SubprocessError, AttributeError) as exc:
            return None, str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return lib, "compiled"

    def library(self) -> ModuleType | None:
        """The module, or None where it is off or cannot be had (``auto``: one log line
        says why, once)."""
        chosen = mode()
        if chosen == "off":
            return None
        lib, why = self.load()
        if lib is None:
            if chosen == "on":
                raise FastPathError(f"PEPCRL_FASTPATH=on, but {self.what} failed: {why}")
            if why not in self._warned:
                self._warned.add(why)
                log.info("%s unavailable (%s); %s", self.what, why, self.fallback)
        return lib

    def status(self, used: str, fallback: str) -> str:
        """One phrase for a status report: ``used`` where the module is used, else
        ``fallback (why not)``."""
        if mode() == "off":
            return f"{fallback} (PEPCRL_FASTPATH=off)"
        lib, why = self.load()
        return used if lib is not None else f"{fallback} ({why})"


def load(name: str, path: Path, abi: int) -> ModuleType:
    """Import the extension module ``name`` (its ``PyInit_`` name) from ``path``; OSError
    unless its ``abi()`` is ``abi`` (the version its Python side drives)."""
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:
        raise OSError(f"{path} cannot be imported")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    if module.abi() != abi:
        raise OSError(f"{path} is not this version's library")
    return module


__all__ = ["FLAGS", "FastPathError", "Helper", "build", "cache_dir", "compiler", "load", "mode"]
