"""`ehmpp replay` (being built)."""

from __future__ import annotations

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `replay` command to `app`."""

    @app.command("replay")
    def _cmd() -> None:
        raise UserError(None, "'replay' is not available yet")
