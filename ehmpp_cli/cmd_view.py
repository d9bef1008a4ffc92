"""`ehmpp view` (being built)."""

from __future__ import annotations

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `view` command to `app`."""

    @app.command("view")
    def _cmd() -> None:
        raise UserError(None, "'view' is not available yet")
