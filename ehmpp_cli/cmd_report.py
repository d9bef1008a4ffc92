"""`ehmpp report` (being built)."""

from __future__ import annotations

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""

    @app.command("report")
    def _cmd() -> None:
        raise UserError(None, "'report' is not available yet")
