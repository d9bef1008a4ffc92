"""`ehmpp convert TRACE.csv OUT.mcap`: a CSV speed trace to a format-v1 drive log."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from planner.errors import UserError


def register(app: typer.Typer) -> None:
    """Add the `convert` command to `app`."""

    @app.command("convert")
    def _cmd(
        trace: Path = typer.Argument(..., help="Speed trace CSV (header row; time and speed columns)."),
        out: Path = typer.Argument(..., help="Drive log to write (format v1 MCAP; written atomically)."),
        time_col: str = typer.Option("time_s", "--time-col", help="Time column, seconds."),
        speed_col: str = typer.Option("speed_mps", "--speed-col", help="Speed column."),
        units: str = typer.Option("m/s", "--units", help="Speed unit: m/s, km/h or mph."),
        grade_col: Optional[str] = typer.Option(None, "--grade-col", help="Road grade column."),
        grade_units: str = typer.Option("ratio", "--grade-units",
                                        help="Grade unit: ratio (rise over run) or percent."),
        elevation_col: Optional[str] = typer.Option(None, "--elevation-col",
                                                    help="Elevation column, m (grade from it)."),
        route: str = typer.Option("straight", "--route",
                                  help="'straight' or a route JSON file in the /route message shape."),
        lane_width: Optional[float] = typer.Option(None, "--lane-width", help="Lane width, m (default 3.5)."),
        speed_limit: Optional[float] = typer.Option(
            None, "--speed-limit", help="Speed limit everywhere, km/h (default: inferred from the trace)."),
        no_infer_stops: bool = typer.Option(False, "--no-infer-stops",
                                            help="Do not turn standstills of >= 3 s into red stop lines."),
        force: bool = typer.Option(False, "--force", help="Overwrite OUT if it exists."),
    ) -> None:
        """Turn a speed trace (fleet GPS logger, OBD, drive cycle) into a drive log.

        Example: ehmpp convert data/drive_cycles/udds.csv udds.mcap
        """
        from replay.logs.csv_import import convert_trace, read_speed_trace

        if out.exists() and not force:
            raise UserError(out, "already exists; use --force to overwrite")
        if out.suffix.lower() != ".mcap":
            raise UserError(out, "the output must be an .mcap file")
        tr = read_speed_trace(trace, time_col=time_col, speed_col=speed_col, units=units,
                              grade_col=grade_col, elevation_col=elevation_col, grade_units=grade_units)
        summary = convert_trace(tr, out, route=route, lane_width_m=lane_width,
                                speed_limit_kmh=speed_limit, infer_stops=not no_infer_stops)
        typer.echo(f"wrote {summary.out}: {summary.duration_s:.1f} s, {summary.distance_m / 1000:.2f} km, "
                   f"{summary.samples} ego samples at 10 Hz, {len(summary.stops)} stops inferred")
        for line in summary.inferred:
            typer.echo(f"  inferred: {line}")
