"""Entry point of the ``ehmpp`` command: global options, command registration, clean user errors."""

from __future__ import annotations

import sys
import traceback

import typer

from ehmpp_cli import (cmd_convert, cmd_info, cmd_make_logs, cmd_oracle, cmd_replay, cmd_report, cmd_validate,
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

_state = {"debug": False}
_INTERRUPTED = "ehmpp: interrupted; outputs are written atomically, so no partial file was kept"


@app.callback()
def _global_options(
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks for errors."),
) -> None:
    _state["debug"] = debug


for _module in (cmd_info, cmd_validate, cmd_vehicle, cmd_replay, cmd_report, cmd_view, cmd_convert, cmd_make_logs,
                cmd_oracle):
    _module.register(app)


def run() -> None:
    """Console-script entry: run the app, turning user errors into one line and exit code 2."""
    debug = "--debug" in sys.argv[1:]
    try:
        app()
    except UserError as err:
        if debug:
            traceback.print_exc()
        print(f"ehmpp: error: {err.one_line()}", file=sys.stderr)
        sys.exit(err.exit_code)
    except KeyboardInterrupt:
        print(_INTERRUPTED, file=sys.stderr)
        sys.exit(130)
    except SystemExit as exc:
        if exc.code == 130:  # Typer turns Ctrl-C inside a command into Exit(130), silently
            print(_INTERRUPTED, file=sys.stderr)
        raise


if __name__ == "__main__":
    run()
