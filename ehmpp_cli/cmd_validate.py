"""`ehmpp validate` (being built)."""

from __future__ import annotations

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `validate` command to `app`."""

    @app.command("validate")
    def _cmd() -> None:
        raise UserError(None, "'validate' is not available yet")
