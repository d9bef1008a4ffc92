"""`ehmpp validate LOG`: list every problem of a drive log. Exit 0 valid, 1 invalid, 2 unreadable."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ehmpp_cli.log_options import (EgoTopic, MappingFile, NoInferStops, ObstaclesTopic, RouteTopic,
                                   SignalsTopic, SpeedLimit, log_setup)


def register(app: typer.Typer) -> None:
    """Add the `validate` command to `app`."""

    @app.command("validate")
    def _cmd(
        log: Path = typer.Argument(..., help="Drive log (.mcap) to check against format v1."),
        as_json: bool = typer.Option(False, "--json", help="Print {file, valid, problems: [...]} as JSON."),
        mapping: MappingFile = None,
        ego_topic: EgoTopic = None,
        obstacles_topic: ObstaclesTopic = None,
        route_topic: RouteTopic = None,
        signals_topic: SignalsTopic = None,
        speed_limit: SpeedLimit = None,
        no_infer_stops: NoInferStops = False,
    ) -> None:
        """Check a drive log against format v1 (docs/log_format.md) and list EVERY problem:
        schema violations, NaN/infinite values, timestamps going backwards, damaged chunks,
        truncation, missing topics or metadata, route and signal consistency.

        Third-party logs (ROS 2, Foxglove; docs/third_party_logs.md) are checked for what
        applies to them. Exit code 0 = valid, 1 = invalid (each problem printed), 2 = unreadable.

        Example: ehmpp validate sample_logs/urban_udds.mcap
        """
        from replay.logs.adapters.mapping import validate_with

        setup = log_setup(mapping, ego_topic, obstacles_topic, route_topic, signals_topic,
                          speed_limit, no_infer_stops)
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
