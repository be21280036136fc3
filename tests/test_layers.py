"""The layers of ARCHITECTURE.md hold: import-linter's contracts (pyproject.toml) pass, the
layers contract catches an upward import, and no CLI module imports another CLI command."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pepcrl_tools", "recorders", "analysis", "maps")
CLI_SHARED = {"pepcrl_tools.cli", "pepcrl_tools.cli.common", "pepcrl_tools.cli.main"}
"""The CLI's shared helpers and the app that assembles the verbs (by name, lazily)."""


@pytest.fixture()
def graph() -> grimp.ImportGraph:
    return grimp.build_graph(*PACKAGES, cache_dir=None)


def _layers() -> list[grimp.Layer]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (contract,) = [c for c in config["contracts"] if c["type"] == "layers"]
    out = []
    for layer in contract["layers"]:
        sep = "|" if "|" in layer else ":"
        names = [n.strip() for n in layer.split(sep)]
        out.append(grimp.Layer(*names, independent=sep == "|"))
    return out


def cli_command_imports(g: grimp.ImportGraph) -> list[str]:
    """``a -> b`` for every CLI module ``a`` (or bench module) that imports a CLI command
    module ``b``: commands parse options and call down, never across."""
    commands = {m for m in g.find_children("pepcrl_tools.cli") if m not in CLI_SHARED}
    sources = commands | g.find_descendants("pepcrl_tools.bench")
    return sorted(
        f"{a} -> {b}" for a in sources for b in g.find_modules_directly_imported_by(a) & commands
        if b != a  # fmt: skip
    )


def test_import_contracts_kept() -> None:
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run(
        [str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


def test_layers_contract_catches_an_upward_import(graph: grimp.ImportGraph) -> None:
    layers = _layers()
    assert len(layers) >= 6
    assert graph.find_illegal_dependencies_for_layers(layers=layers) == set()
    graph.add_import(importer="recorders.writer", imported="pepcrl_tools.agents.train")
    found = graph.find_illegal_dependencies_for_layers(layers=layers)
    assert {(d.importer, d.imported) for d in found} == {("recorders", "pepcrl_tools.agents")}
    graph.remove_import(importer="recorders.writer", imported="pepcrl_tools.agents.train")


def test_no_cli_module_imports_another_command(graph: grimp.ImportGraph) -> None:
    assert "pepcrl_tools.cli.record" in graph.find_children("pepcrl_tools.cli")
    assert cli_command_imports(graph) == []
    graph.add_import(importer="pepcrl_tools.cli.report", imported="pepcrl_tools.cli.record")
    assert cli_command_imports(graph) == ["pepcrl_tools.cli.report -> pepcrl_tools.cli.record"]
    graph.remove_import(importer="pepcrl_tools.cli.report", imported="pepcrl_tools.cli.record")
