"""Entry point of the ``ehmpp`` command: global options, command registration, clean user errors.

Exit codes: 0 success, 1 a check failed (``validate`` found problems) or an internal error,
2 a user error (bad option, file, config or output location: one line on stderr), 130 Ctrl-C,
143 SIGTERM. ``--debug`` (before or after the command) shows full tracebacks.
"""

from __future__ import annotations

import importlib.machinery
import signal
import sys
import traceback
from pathlib import Path
from typing import Any

import typer
from typer import TyperException

from ehmpp_cli import (cmd_convert, cmd_info, cmd_make_logs, cmd_oracle, cmd_replay, cmd_report, cmd_sweep,
                       cmd_validate,
                       cmd_vehicle, cmd_view)
from planner.errors import UserError

app = typer.Typer(
    name="ehmpp",
    help=(
        "How much energy would an energy-aware motion planner (EHMPP) have saved on a recorded "
        "drive, and at what cost in time, comfort and safety?\n\n"
        "Example: ehmpp replay sample_logs/urban_udds.mcap --out ehmpp_out"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

_INTERRUPTED = "ehmpp: interrupted; outputs are written atomically, so no partial file was kept"
_TERMINATED = "ehmpp: terminated (SIGTERM); outputs are written atomically, so no partial file was kept"
_signals = {"term": False}


def version() -> str:
    """The installed ehmpp version."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("ehmpp")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"ehmpp {version()}")
        raise typer.Exit()


@app.callback()
def _global_options(
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks for errors (also accepted after the command)."),
    show_version: bool = typer.Option(False, "--version", callback=_show_version, is_eager=True,
                                      help="Print the version and exit."),
) -> None:
    # --debug is taken out of argv by run() wherever it stands; this option only documents it
    del debug, show_version


for _module in (cmd_info, cmd_validate, cmd_vehicle, cmd_replay, cmd_sweep, cmd_report, cmd_view, cmd_convert,
                cmd_make_logs, cmd_oracle):
    _module.register(app)


def _plain_flags(cmd: Any) -> Any:
    """The click command of ``cmd`` with on/off flags shown as plain flags in the help (Typer
    prints ``--force <bool>``, which reads as if ``--force true`` were the way to write it) and
    every argument in capitals (``LOG``, ``DIR``)."""
    for param in getattr(cmd, "params", []):
        if getattr(param, "is_flag", False) and param.metavar is None:
            param.metavar = ""
        elif param.param_type_name == "argument" and param.metavar is None:
            param.metavar = param.name.upper()
    help_option = cmd.get_help_option

    def plain_help_option(ctx: Any) -> Any:  # -h/--help is made on demand, outside params
        opt = help_option(ctx)
        if opt is not None and opt.metavar is None:
            opt.metavar = ""
        return opt

    cmd.get_help_option = plain_help_option
    for sub in getattr(cmd, "commands", {}).values():
        _plain_flags(sub)
    return cmd


def command() -> Any:
    """The ``ehmpp`` click command (what `run` invokes; tests may call it too)."""
    return _plain_flags(typer.main.get_command(app))


def _on_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM unwinds like Ctrl-C: every atomic writer removes its temporary on the way out."""
    _signals["term"] = True
    raise KeyboardInterrupt


def _unraisable(info: Any) -> None:
    """A signal's KeyboardInterrupt raised inside a finaliser or weakref callback is swallowed
    by Python ("Exception ignored in ..."), and the run would go on: deliver the signal again."""
    if isinstance(info.exc_value, KeyboardInterrupt):
        signal.raise_signal(signal.SIGTERM if _signals["term"] else signal.SIGINT)
        return
    sys.__unraisablehook__(info)


def _stopped() -> int:
    """Print the one line for an interrupted run; the exit code (130 Ctrl-C, 143 SIGTERM)."""
    print(_TERMINATED if _signals["term"] else _INTERRUPTED, file=sys.stderr)
    return 143 if _signals["term"] else 130


def _usage_error(err: Any) -> int:
    """Print a usage error (bad option, missing argument, bad value) on one line, with the
    command to ask for help; a bare command group prints its help. Returns the exit code."""
    ctx = getattr(err, "ctx", None)
    message = err.format_message()
    if not message and ctx is not None:  # `ehmpp` alone: the help, as before
        print(ctx.get_help(), file=sys.stderr)
    else:
        hint = f" (see '{ctx.command_path} -h')" if ctx is not None else ""
        print(f"ehmpp: error: {message}{hint}", file=sys.stderr)
    return int(getattr(err, "exit_code", 2))


# The names pip gives the console script (``ehmpp``; ``ehmpp-script.py`` on some Windows setups).
_SCRIPT_STEMS = frozenset({"ehmpp", "ehmpp-script"})


def _spawned_workers_skip_the_script() -> None:
    """A spawned worker (`multiprocessing`'s "spawn") first re-runs the parent's main module
    from its path, so that functions defined there unpickle. For the ``ehmpp`` console script
    that is only ``from ehmpp_cli.main import run``: every planner worker would import the whole
    CLI (Typer and every command, ~0.3 s of CPU each) before its task, on the critical path of a
    replay. Naming the script as a package's ``__main__`` (what ``python -m ehmpp_cli`` gives)
    makes the workers skip it, as they skip any ``__main__`` module run by name. Only the
    console script itself is renamed: a user's own script that calls `run` keeps its main."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or getattr(main, "__spec__", None) is not None or not path:
        return
    if Path(path).stem in _SCRIPT_STEMS and getattr(main, "run", None) is run:
        main.__spec__ = importlib.machinery.ModuleSpec("ehmpp_cli.__main__", None)


def run(argv: list[str] | None = None) -> None:
    """Console-script entry: run the app; user errors become one line and exit code 2."""
    _spawned_workers_skip_the_script()
    args = list(sys.argv[1:] if argv is None else argv)
    cut = args.index("--") if "--" in args else len(args)
    debug = "--debug" in args[:cut]
    args = [a for a in args[:cut] if a != "--debug"] + args[cut:]
    signal.signal(signal.SIGTERM, _on_sigterm)
    sys.unraisablehook = _unraisable
    try:
        code = command().main(args=args, prog_name="ehmpp", standalone_mode=False)
    except UserError as err:
        if debug:
            traceback.print_exc()
        print(f"ehmpp: error: {err.one_line()}", file=sys.stderr)
        sys.exit(err.exit_code)
    except TyperException as err:  # click's usage errors (Typer vendors click)
        if debug:
            traceback.print_exc()
        sys.exit(_usage_error(err))
    except (KeyboardInterrupt, typer.Abort):
        sys.exit(_stopped())
    except OSError as err:  # the system refused a file operation: say which file and why
        if debug:
            traceback.print_exc()
        where = f"{err.filename}: " if err.filename else ""
        print(f"ehmpp: error: {where}{err.strerror or err}", file=sys.stderr)
        sys.exit(2)
    except Exception as err:  # noqa: BLE001 - a bug: one line unless --debug asks for the traceback
        if debug:
            raise
        print(f"ehmpp: internal error: {type(err).__name__}: {err} (rerun with --debug for the traceback)",
              file=sys.stderr)
        sys.exit(1)
    if code == 130:  # Typer turns Ctrl-C inside a command into Exit(130), silently
        code = _stopped()
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    run()
