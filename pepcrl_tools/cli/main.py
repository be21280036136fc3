"""Entry point of the ``pepcrl-tools`` console script.

Each verb lives in its own module under ``pepcrl_tools.cli`` and is registered here.
Library errors that describe bad input (a broken network, an impossible scenario, a
corrupt log) become one line on stderr and exit code 2; see :func:`main`.
"""

from __future__ import annotations

import importlib
import logging
import sys

import typer

from pepcrl_tools.cli.common import err_console, fail, user_error_types

app = typer.Typer(
    name="pepcrl-tools",
    help="Multi-vehicle pursuit research: run, record, retrain, view and report PEPCRL-MVP.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # plain help: option names are never cut and text wraps between words at 80 columns
    rich_markup_mode=None,
)

# (module, attribute, name): sub-apps are typer.Typer objects, commands are functions.
_VERBS = [
    ("pepcrl_tools.cli.maps", "app", "maps"),
    ("pepcrl_tools.cli.record", "record", "record"),
    ("pepcrl_tools.cli.inspect", "inspect", "inspect"),
    ("pepcrl_tools.cli.retrain", "retrain", "retrain"),
    ("pepcrl_tools.cli.report", "report", "report"),
    ("pepcrl_tools.cli.view", "view", "view"),
    ("pepcrl_tools.cli.bench", "app", "bench"),
    ("pepcrl_tools.cli.sweep_cmd", "sweep", "sweep"),
]


_SHORT = {
    "maps": "List the standard maps, or rebuild them from their recipe.",
    "record": "Run a policy (or train one) and record every episode to MCAP.",
    "inspect": "Show a log's episodes, channels and anything dropped.",
    "retrain": "Train the PN and DQN agents offline from logs, or --replay a run.",
    "report": "Table III metrics, training curves and plots from runs.",
    "view": "Turn an episode into a Rerun recording (save, spawn or serve).",
    "bench": "Benchmarks: each prints its figures.",
    "sweep": "Run a grid of training + evaluation cells from a TOML spec.",
}
"""One line per verb for the command list: whole phrases that fit 80 columns."""


def _register() -> None:
    for module_name, attr, name in _VERBS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # verb not built yet
            raise
        obj = getattr(module, attr)
        if isinstance(obj, typer.Typer):
            app.add_typer(obj, name=name, short_help=_SHORT.get(name))
        else:
            app.command(name=name, short_help=_SHORT.get(name))(obj)


_register()


def main() -> None:
    """The console script: every failure a user can cause is one line and exit code 2."""
    # typer >= 0.29 carries its own copy of click
    try:
        from typer._click import exceptions as click_errors
    except ImportError:  # older typer on top of click
        from click import exceptions as click_errors  # type: ignore[no-redef]

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        code = app(standalone_mode=False)
    except click_errors.NoArgsIsHelpError as exc:
        # a group called without a verb prints its help: that is not an error
        print(exc.ctx.get_help() if exc.ctx else "")
        raise SystemExit(0) from None
    except click_errors.UsageError as exc:  # bad option, missing argument, PATH that does not exist
        err_console.print(
            f"[bold red]error:[/] {exc.format_message()}", highlight=False, soft_wrap=True
        )
        raise SystemExit(2) from None
    except typer.Exit as exc:
        raise SystemExit(exc.exit_code) from None
    except typer.Abort:
        sys.stderr.write("interrupted\n")
        raise SystemExit(130) from None
    except user_error_types() as exc:
        try:
            fail(str(exc))
        except typer.Exit as stop:
            raise SystemExit(stop.exit_code) from None
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        raise SystemExit(130) from None
    raise SystemExit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
