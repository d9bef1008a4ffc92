"""`ehmpp validate LOG`: list every problem of a drive log. Exit 0 valid, 1 invalid, 2 unreadable."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    """Add the `validate` command to `app`."""

    @app.command("validate")
    def _cmd(
        log: Path = typer.Argument(..., help="Drive log (.mcap) to check against format v1."),
        as_json: bool = typer.Option(False, "--json", help="Print {file, valid, problems: [...]} as JSON."),
        mapping: Optional[Path] = typer.Option(None, "--mapping", help="Topic mapping file (TOML) for third-party logs."),
        ego_topic: Optional[str] = typer.Option(None, "--ego-topic", help="Topic to use as the ego state."),
        obstacles_topic: Optional[str] = typer.Option(None, "--obstacles-topic", help="Topic to use as obstacles."),
        route_topic: Optional[str] = typer.Option(None, "--route-topic", help="Topic to use as the route."),
        signals_topic: Optional[str] = typer.Option(None, "--signals-topic", help="Topic to use as signals."),
        speed_limit: Optional[float] = typer.Option(None, "--speed-limit",
                                                    help="Speed limit (km/h) for logs without a route."),
        no_infer_stops: bool = typer.Option(False, "--no-infer-stops",
                                            help="Do not infer stops from standstills (logs without signals)."),
    ) -> None:
        """Check a drive log against format v1 (docs/log_format.md) and list EVERY problem:
        schema violations, NaN/infinite values, timestamps going backwards, damaged chunks,
        truncation, missing topics or metadata, route and signal consistency.

        Third-party logs (ROS 2, Foxglove; docs/third_party_logs.md) are checked for what
        applies to them. Exit code 0 = valid, 1 = invalid (each problem printed), 2 = unreadable.

        Example: ehmpp validate sample_logs/urban_udds.mcap
        """
        from replay.adapters.mapping import read_setup, validate_with

        setup = read_setup(mapping, ego_topic=ego_topic, obstacles_topic=obstacles_topic,
                           route_topic=route_topic, signals_topic=signals_topic,
                           speed_limit_kmh=speed_limit, infer_stops=False if no_infer_stops else None)
        problems = validate_with(log, setup)
        if as_json:
            typer.echo(json.dumps({"file": str(log), "valid": not problems,
                                   "problems": [{"topic": p.topic, "index": p.index, "message": p.message}
                                                for p in problems]}, indent=2))
        elif problems:
            for p in problems:
                typer.echo(f"{log}: {p}")
            typer.echo(f"{log}: invalid ({len(problems)} problem{'s' if len(problems) != 1 else ''})", err=True)
        else:
            typer.echo(f"{log}: valid")
        if problems:
            raise typer.Exit(code=1)
