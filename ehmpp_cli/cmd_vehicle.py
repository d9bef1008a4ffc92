"""`ehmpp vehicle` (being built)."""

from __future__ import annotations

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `vehicle` command to `app`."""

    @app.command("vehicle")
    def _cmd() -> None:
        raise UserError(None, "'vehicle' is not available yet")
