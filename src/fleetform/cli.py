"""The ``fleetform`` command: a thin front door.

Each stage's commands live in ``fleetform._cli.<stage>`` and are registered here. Commands parse
arguments, call the library and write files; no algorithm lives in them. Every error fleetform raises
on purpose (``FleetformError``), and every malformed input file (pydantic ``ValidationError``), becomes
one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import sys
from typing import Any

import typer

from fleetform import __version__
from fleetform.errors import FleetformError

app = typer.Typer(
    name="fleetform",
    help="Build formations with a fleet of identical robots that see each other with cameras.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"fleetform {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Build formations with a fleet of identical robots that see each other with cameras."""


def _register() -> None:
    # One module per stage; each exposes register(app). Heavy imports stay inside the commands.
    from fleetform._cli import agent, localize, mission, montecarlo, nao, plan, sim, vision

    for module in (mission, plan, vision, sim, montecarlo, localize, nao, agent):
        module.register(app)
    _plain_help(app)


class _PlainHelpCommand(typer.core.TyperCommand):
    """A command whose ``--help`` is click's plain layout: rich's table of options cuts long
    option names to fit 80 columns (``--noise-distan…``), click's puts a long one on a line of
    its own. The groups keep rich's panels: click's list of commands cuts their summaries."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rich_markup_mode = None


class _PlainFlagsGroup(typer.core.TyperGroup):
    """A group whose rich help shows a flag (``--help``, ``--version``) as a flag, as the
    commands' plain help does: rich's panel gave it the metavar ``<bool>``, which reads as if it
    took a value."""

    def get_params(self, ctx: Any) -> list[Any]:
        params = super().get_params(ctx)
        for param in params:
            if getattr(param, "is_flag", False) and param.metavar is None:
                param.metavar = ""
        return params


def _plain_help(group: typer.Typer) -> None:
    """Every command of ``group`` and of its subgroups a `_PlainHelpCommand`, every group a
    `_PlainFlagsGroup`."""
    cls = group.info.cls
    if isinstance(cls, typer.models.DefaultPlaceholder):  # typer.Typer() without cls=
        cls = cls.value
    if cls in (None, typer.core.TyperGroup):
        group.info.cls = _PlainFlagsGroup
    for command in group.registered_commands:
        if command.cls in (None, typer.core.TyperCommand):
            command.cls = _PlainHelpCommand
    for sub in group.registered_groups:
        if sub.typer_instance is not None:
            _plain_help(sub.typer_instance)


_register()


def _one_line(exc: BaseException | str) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _usage_line(exc: Any) -> str:
    """One line for a usage error (an unknown option, a value out of range), like the commands' own
    checks, instead of click's usage box."""
    ctx = getattr(exc, "ctx", None)
    where = ctx.command_path if ctx is not None else "fleetform"
    return f"fleetform: error: {_one_line(exc.format_message())} (see '{where} --help')"


_INTERRUPTED = 130  # 128 + SIGINT: the exit code of a command stopped by Ctrl-C
_STOPPED = {143: "SIGTERM", 129: "SIGHUP"}  # 128 + the signal's number


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``fleetform`` console script."""
    from pydantic import ValidationError

    from fleetform._parallel import WorkerDied, stop_with_parent

    stop_with_parent()  # a virtual NAO server or agent that `fleet up` started ends with it

    try:
        from typer._click import exceptions as click_exceptions
    except ImportError:  # typer before it carried its own click
        from click import exceptions as click_exceptions  # type: ignore[no-redef]

    try:
        # Not standalone: usage errors come here as exceptions, and a command's exit code is
        # returned, not raised.
        code = app(args=argv, prog_name="fleetform", standalone_mode=False)
        if code == _INTERRUPTED:  # typer's answer to Ctrl-C, which said nothing
            print("fleetform: interrupted", file=sys.stderr)
        sys.exit(code if isinstance(code, int) else 0)
    except click_exceptions.NoArgsIsHelpError as exc:
        # `fleetform`, `fleetform sim`: the help, as before.
        typer.echo(exc.ctx.get_help())
        sys.exit(2)
    except click_exceptions.UsageError as exc:
        print(_usage_line(exc), file=sys.stderr)
        sys.exit(2)
    except click_exceptions.ClickException as exc:
        print(f"fleetform: error: {_one_line(exc.format_message())}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except SystemExit as exc:
        # SIGTERM or SIGHUP (``stop_on_signals``) ended the command: said, as Ctrl-C is
        if exc.code in _STOPPED:
            print(f"fleetform: stopped by {_STOPPED[exc.code]}", file=sys.stderr)
        raise
    except typer.Abort:
        print("fleetform: aborted", file=sys.stderr)
        sys.exit(1)
    except FleetformError as exc:
        print(f"fleetform: error: {_one_line(exc)}", file=sys.stderr)
        sys.exit(2)
    except OSError as exc:
        # A file the commands did not foresee (a disk that fills up, a folder that vanished).
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"fleetform: error: {where}{exc.strerror or exc}", file=sys.stderr)
        sys.exit(2)
    except MemoryError as exc:
        # numpy's names the array it could not allocate; a worker killed by the kernel says so
        what = "" if isinstance(exc, WorkerDied) else "out of memory: "
        print(f"fleetform: error: {what}{_one_line(exc)}", file=sys.stderr)
        sys.exit(1)
    except ValidationError as exc:
        errs = exc.errors()
        where = ".".join(str(p) for p in errs[0]["loc"]) if errs else ""
        msg = errs[0]["msg"] if errs else str(exc)
        print(f"fleetform: error: invalid input at '{where}': {msg}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
