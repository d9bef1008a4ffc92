"""`ehmpp validate LOG`: list every problem of a drive log. Exit 0 valid, 1 invalid, 2 unreadable."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the `validate` command to `app`."""

    @app.command("validate")
    def _cmd(
        log: Path = typer.Argument(..., help="Drive log (.mcap) to check against format v1."),
        as_json: bool = typer.Option(False, "--json", help="Print {file, valid, problems: [...]} as JSON."),
    ) -> None:
        """Check a drive log against format v1 (docs/log_format.md) and list EVERY problem:
        schema violations, NaN/infinite values, timestamps going backwards, damaged chunks,
        truncation, missing topics or metadata, route and signal consistency.

        Exit code 0 = valid, 1 = invalid (each problem printed), 2 = unreadable.

        Example: ehmpp validate sample_logs/urban_udds.mcap
        """
        from replay.validate import validate_log

        problems = validate_log(log)
        if as_json:
            typer.echo(json.dumps({"file": str(log), "valid": not problems,
                                   "problems": [{"topic": p.topic, "index": p.index, "message": p.message}
                                                for p in problems]}, indent=2))
        elif problems:
            for p in problems:
                typer.echo(f"{log}: {p}")
            typer.echo(f"{log}: invalid ({len(problems)} problem{'s' if len(problems) != 1 else ''})", err=True)
        else:
            typer.echo(f"{log}: valid drive log (format v1)")
        if problems:
            raise typer.Exit(code=1)
