"""Options shared by every command that reads a log: topic choice and what to infer for
third-party (ROS 2, Foxglove) logs. Declared once here so `info`, `validate` and `replay` agree."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Optional

import typer

if TYPE_CHECKING:  # the reader (polars, mcap) is imported by the commands that read, when they run
    from replay.logs.adapters.mapping import ReadSetup

Recover = Annotated[bool, typer.Option(
    "--recover", help="Salvage a truncated or damaged log by reading it linearly.")]
MappingFile = Annotated[Optional[Path], typer.Option(
    "--mapping", help="Topic mapping file (TOML) for third-party logs.")]
EgoTopic = Annotated[Optional[str], typer.Option("--ego-topic", help="Topic to use as the ego state.")]
ObstaclesTopic = Annotated[Optional[str], typer.Option("--obstacles-topic", help="Topic to use as obstacles.")]
RouteTopic = Annotated[Optional[str], typer.Option("--route-topic", help="Topic to use as the route.")]
SignalsTopic = Annotated[Optional[str], typer.Option("--signals-topic", help="Topic to use as signals.")]
SpeedLimit = Annotated[Optional[float], typer.Option(
    "--speed-limit", help="Speed limit (km/h) for logs without a route.")]
NoInferStops = Annotated[bool, typer.Option(
    "--no-infer-stops", help="Do not infer stops from standstills (logs without signals).")]


def log_setup(mapping: Path | None, ego_topic: str | None, obstacles_topic: str | None,
              route_topic: str | None, signals_topic: str | None, speed_limit: float | None,
              no_infer_stops: bool) -> ReadSetup:
    """The reader mapping and adapter settings these options describe."""
    from replay.logs.adapters.mapping import read_setup

    return read_setup(mapping, ego_topic=ego_topic, obstacles_topic=obstacles_topic,
                      route_topic=route_topic, signals_topic=signals_topic,
                      speed_limit_kmh=speed_limit, infer_stops=False if no_infer_stops else None)
