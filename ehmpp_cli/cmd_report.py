"""`ehmpp report`: rebuild the report of a replay from its saved results (no replay)."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""

    @app.command("report")
    def report(
        folder: Path = typer.Argument(..., help="Output folder of 'ehmpp replay' (holds results.parquet and run.json)."),
        fmt: str = typer.Option("md", "--format", "-f", help="md, json or html."),
    ) -> None:
        """Rebuild report.<format> and the figures from results.parquet + run.json.

        Example: ehmpp report ehmpp_out/urban_udds --format html
        """
        from jobs.replay_job import rebuild_report

        typer.echo(str(rebuild_report(folder, fmt)))
