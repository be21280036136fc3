"""The standard SUMO maps, and the recipe that regenerates them byte for byte.

Every map is written by SUMO's own ``netgenerate`` (the binary in the eclipse-sumo
wheel, optionally followed by ``netconvert``) from the options in ``recipes.toml``,
the one place they live. The generated ``NAME.net.xml`` files are committed and ship
as package data; :func:`build` regenerates them. netgenerate stamps each file with the
time of generation and its output path; that header comment is replaced by a fixed
one naming the map, the tool and its options, so two builds give the same bytes.

Usage::

    path, n_background, name = maps.resolve("grid3x3")   # or a path to a .net.xml
    maps.build(["tiny"], out_dir=tmp)                     # rebuild elsewhere

:mod:`maps.city_search` is the search that picked the city map's recipe. May import
``pepcrl_tools.sim``'s network parser (to count junctions, lanes and background room)
and SUMO's tools; nothing above ``sim``.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import re
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

from pepcrl_tools.sim.network import NetworkError, RoadNetwork

__all__ = [
    "BACKGROUND_PER_LANE_KM",
    "MAP_NAMES",
    "MAPS_DIR",
    "MapBuildError",
    "MapSpec",
    "build",
    "default_background",
    "get_spec",
    "lane_km",
    "net_path",
    "resolve",
    "sumo_binary",
]

log = logging.getLogger(__name__)

MAPS_DIR = Path(__file__).resolve().parent
"""The folder holding the recipe and the committed networks."""
RECIPE_FILE = MAPS_DIR / "recipes.toml"
NET_SUFFIX = ".net.xml"

_PATH_OPTIONS = frozenset({"type-files", "edge-files", "node-files"})
"""Recipe options whose value is a file path (or a comma list), relative to :data:`MAPS_DIR`."""


class MapBuildError(NetworkError):
    """A map could not be generated: SUMO's tools are missing or failed."""


@dataclass(frozen=True, kw_only=True)
class MapSpec:
    """One standard map, as its recipe describes it."""

    name: str
    """Map name, also the stem of its file ``NAME.net.xml``."""
    n_background: int
    """Background vehicles kept on the map during an episode."""
    block_length: float | None
    """Length of a grid block in metres; None where blocks are irregular."""
    description: str
    """One line for ``maps list``."""
    netgenerate: tuple[tuple[str, str], ...]
    """netgenerate options as (key, value) pairs, in recipe order, paths unresolved."""
    netconvert: tuple[tuple[str, str], ...] = ()
    """netconvert options applied to netgenerate's output; empty for none."""

    def command(self, tool: str, *, resolve_paths: bool = True) -> list[str]:
        """The ``--key=value`` arguments of ``tool`` ('netgenerate' or 'netconvert')."""
        options = self.netgenerate if tool == "netgenerate" else self.netconvert
        args = []
        for key, value in options:
            if resolve_paths and key in _PATH_OPTIONS:
                value = ",".join(str(MAPS_DIR / v) for v in value.split(","))
            args.append(f"--{key}={value}")
        return args


def _option_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return ",".join(_option_value(v) for v in value)
    if isinstance(value, (int, float, str)):
        return str(value)
    raise NetworkError(f"{RECIPE_FILE.name}: unsupported option value {value!r}")


def _load_recipes() -> tuple[str, dict[str, MapSpec]]:
    with RECIPE_FILE.open("rb") as fh:
        data = tomllib.load(fh)
    version = str(data.pop("sumo_version", ""))
    specs: dict[str, MapSpec] = {}
    for name, table in data.items():
        block = table.get("block_length")
        specs[name] = MapSpec(
            name=name,
            n_background=int(table["n_background"]),
            block_length=None if block is None else float(block),
            description=str(table["description"]),
            netgenerate=tuple((k, _option_value(v)) for k, v in table["netgenerate"].items()),
            netconvert=tuple((k, _option_value(v)) for k, v in table.get("netconvert", {}).items()),
        )
    return version, specs


SUMO_VERSION, _SPECS = _load_recipes()
MAP_NAMES: tuple[str, ...] = tuple(_SPECS)
"""Names of the standard maps, in recipe order."""


BACKGROUND_PER_LANE_KM = 12.0
"""Background vehicles per km of lane that a user network (--net) gets by default: the
standard maps' density (grid3x3 10.3, grid4x5 13.2, city 12.3; 12.2 over all three)."""


def lane_km(network: RoadNetwork) -> float:
    """Kilometres of lane on the network's main component (where background drives)."""
    return sum(ln.length for ln in network.lanes if network.main_component[ln.edge]) / 1000.0


def default_background(network: RoadNetwork) -> int:
    """Background vehicles for a network without a recipe: :data:`BACKGROUND_PER_LANE_KM`
    times its lane length."""
    return round(BACKGROUND_PER_LANE_KM * lane_km(network))


def get_spec(name: str) -> MapSpec:
    """The recipe entry of a standard map; NetworkError for an unknown name."""
    try:
        return _SPECS[name]
    except KeyError:
        raise NetworkError(f"unknown map {name!r}; known maps: {', '.join(MAP_NAMES)}") from None


def net_path(name: str) -> Path:
    """The committed network file of a standard map."""
    return MAPS_DIR / f"{get_spec(name).name}{NET_SUFFIX}"


def resolve(name_or_path: str) -> tuple[Path, int | None, str]:
    """(network file, background vehicles or None, display name) for a map name or file.

    A standard map name gives its committed file and background count. A path to an
    existing ``.net.xml`` file gives that path, None, and the file name without
    ``.net.xml``. Anything else raises NetworkError with a one-line message.
    """
    if name_or_path in _SPECS:
        spec = _SPECS[name_or_path]
        return net_path(spec.name), spec.n_background, spec.name
    path = Path(name_or_path)
    if name_or_path.endswith(NET_SUFFIX):
        if not path.is_file():
            raise NetworkError(f"{path}: network file not found")
        return path, None, path.name[: -len(NET_SUFFIX)]
    if path.is_file():
        raise NetworkError(f"{path}: not a SUMO network file (expected a {NET_SUFFIX} file)")
    if os.sep in name_or_path or name_or_path.endswith(".xml"):
        raise NetworkError(f"{path}: network file not found")
    raise NetworkError(
        f"unknown map {name_or_path!r}; known maps: {', '.join(MAP_NAMES)}, "
        f"or a path to a {NET_SUFFIX} file"
    )


# ------------------------------------------------------------------ building


def _sumo_home() -> Path | None:
    """The folder of the eclipse-sumo wheel's ``sumo`` package, found without importing it."""
    spec = importlib.util.find_spec("sumo")
    if spec is None or not spec.submodule_search_locations:
        return None
    for location in spec.submodule_search_locations:
        if (Path(location) / "bin").is_dir():
            return Path(location)
    return None


def sumo_binary(tool: str) -> Path:
    """Path of a SUMO tool such as netgenerate, from the eclipse-sumo wheel.

    Looks in the wheel's ``sumo/bin`` first, then beside the running interpreter
    (the wheel's launcher scripts). SUMO_HOME and PATH are not consulted, so the
    maps are always built by the SUMO version the project pins.
    """
    home = _sumo_home()
    candidates = [home / "bin" / tool] if home is not None else []
    candidates.append(Path(sys.executable).parent / tool)
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise MapBuildError(
        f"{tool} not found; install the eclipse-sumo wheel (pip install 'eclipse-sumo==1.28.*')"
    )


def _run(tool: str, args: list[str], cwd: Path) -> None:
    env = dict(os.environ)
    home = _sumo_home()
    if home is not None:
        env["SUMO_HOME"] = str(home)  # the wheel's own schemas and data
    cmd = [str(sumo_binary(tool)), *args]
    log.debug("running %s", " ".join(cmd))
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    for line in proc.stderr.splitlines():
        log.debug("%s: %s", tool, line)
    if proc.returncode != 0:
        errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("Error")]
        detail = (errors or proc.stderr.strip().splitlines() or ["no output"])[0]
        raise MapBuildError(f"{tool} failed (exit {proc.returncode}): {detail}")


_HEADER = re.compile(
    rb"\A(<\?xml[^>]*\?>\s*)<!-- generated on \S+ by Eclipse SUMO (\w+) (\S+)\n.*?-->\s*",
    re.DOTALL,
)


def _normalise(data: bytes, spec: MapSpec) -> bytes:
    """Replace SUMO's header comment (timestamp, paths) with a fixed one."""
    match = _HEADER.match(data)
    if match is None:
        raise MapBuildError(f"{spec.name}: unexpected SUMO output (no generator header)")
    version = match.group(3).decode()
    if SUMO_VERSION and version != SUMO_VERSION:
        log.warning(
            "%s: built with SUMO %s, the recipe was made with %s; bytes may differ",
            spec.name,
            version,
            SUMO_VERSION,
        )
    lines = [
        f"map {spec.name!r}: generated by `pepcrl-tools maps build {spec.name}` "
        f"from maps/{RECIPE_FILE.name}",
        f"with Eclipse SUMO {version}; timestamp and paths removed. Options:",
        "netgenerate " + " ".join(f"{k}={v}" for k, v in spec.netgenerate),
    ]
    if spec.netconvert:
        lines.append("netconvert " + " ".join(f"{k}={v}" for k, v in spec.netconvert))
    comment = "\n     ".join(lines)
    if "--" in comment:
        raise MapBuildError(f"{spec.name}: recipe option contains '--', not allowed in XML")
    return match.group(1) + f"<!-- {comment}\n-->\n\n".encode() + data[match.end() :]


def build_one(spec: MapSpec, out_dir: Path) -> Path:
    """Generate one map into ``out_dir/NAME.net.xml``; returns the path."""
    target = out_dir / f"{spec.name}{NET_SUFFIX}"
    with tempfile.TemporaryDirectory(prefix=f"pepcrl-map-{spec.name}-") as tmp:
        work = Path(tmp)
        raw = work / f"netgenerate{NET_SUFFIX}"
        _run("netgenerate", [*spec.command("netgenerate"), f"--output-file={raw.name}"], work)
        if spec.netconvert:
            converted = work / f"netconvert{NET_SUFFIX}"
            _run(
                "netconvert",
                [
                    f"--sumo-net-file={raw.name}",
                    *spec.command("netconvert"),
                    f"--output-file={converted.name}",
                ],
                work,
            )
            raw = converted
        data = _normalise(raw.read_bytes(), spec)
    out_dir.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".part")
    partial.write_bytes(data)
    partial.replace(target)
    log.info("built %s (%d bytes)", target, len(data))
    return target


def build(names: list[str] | None = None, out_dir: Path | None = None) -> list[Path]:
    """Regenerate the named maps (all when None) into ``out_dir`` (default: this package).

    Unknown names raise NetworkError before anything is built.
    """
    specs = [get_spec(n) for n in (names if names else MAP_NAMES)]
    target_dir = Path(out_dir) if out_dir is not None else MAPS_DIR
    return [build_one(spec, target_dir) for spec in specs]
