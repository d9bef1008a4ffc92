"""`ehmpp info` (being built)."""

from __future__ import annotations

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `info` command to `app`."""

    @app.command("info")
    def _cmd() -> None:
        raise UserError(None, "'info' is not available yet")
