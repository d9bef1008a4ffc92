"""`ehmpp convert` (being built)."""

from __future__ import annotations

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `convert` command to `app`."""

    @app.command("convert")
    def _cmd() -> None:
        raise UserError(None, "'convert' is not available yet")
