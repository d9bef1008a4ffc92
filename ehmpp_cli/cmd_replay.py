"""`ehmpp replay`: replay logs through EHMPP, the baseline and the logged driver; write the
results, metrics, report and figures; print a short comparison."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional

import typer

from ehmpp_cli.log_options import (EgoTopic, MappingFile, NoInferStops, ObstaclesTopic, Recover, RouteTopic,
                                   SignalsTopic, SpeedLimit, log_setup)

from planner.errors import UserError


def default_log() -> Path:
    """The bundled sample log, relative to the installed package."""
    import planner

    return Path(planner.__file__).resolve().parent.parent / "sample_logs" / "urban_udds.mcap"


class _Bar:
    """A one-line progress display on stderr (only used when stderr is a terminal)."""

    def __init__(self) -> None:
        self.state: dict[str, tuple[int, int]] = {}
        self.last = 0.0
        self.t0 = time.monotonic()

    def __call__(self, driver: str, done: int, total: int) -> None:
        self.state[driver] = (done, total)
        now = time.monotonic()
        if now - self.last < 0.2 and done < total:
            return
        self.last = now
        parts = []
        for d, (k, n) in self.state.items():
            frac = k / n if n else 1.0
            bar = "#" * int(frac * 20)
            parts.append(f"{d} [{bar:<20}] {frac * 100:5.1f}%")
        sys.stderr.write("\r" + "  ".join(parts) + f"  {now - self.t0:5.0f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.state:
            sys.stderr.write("\n")
            sys.stderr.flush()
        self.state = {}


def register(app: typer.Typer) -> None:
    """Add the `replay` command to `app`."""

    @app.command("replay")
    def replay(
        logs: Optional[list[Path]] = typer.Argument(
            None, help="MCAP drive logs (default: the bundled sample_logs/urban_udds.mcap)."),
        out: Path = typer.Option(Path("ehmpp_out"), "--out", "-o", help="Output root; one folder per log."),
        mode: str = typer.Option("closed-loop", "--mode", help="closed-loop (planners drive) or open-loop."),
        planners: str = typer.Option("ehmpp,baseline", "--planners", help="Comma-separated: ehmpp, baseline."),
        vehicle: Optional[str] = typer.Option(None, "--vehicle", help="Vehicle preset or TOML file (default bolt_2020)."),
        config: Optional[Path] = typer.Option(None, "--config", help="Planner config TOML (applies to the planner it names; default EHMPP)."),
        start: Optional[float] = typer.Option(None, "--start", help="Window start, s from the log start."),
        end: Optional[float] = typer.Option(None, "--end", help="Window end, s from the log start."),
        no_rrd: bool = typer.Option(False, "--no-rrd", help="Do not write the Rerun recording."),
        rrd: Optional[Path] = typer.Option(None, "--rrd", help="Write the Rerun recording here instead of the output folder."),
        as_json: bool = typer.Option(False, "--json", help="Print metrics.json to stdout (nothing else)."),
        force: bool = typer.Option(False, "--force", help="Overwrite existing output folders."),
        hz: float = typer.Option(10.0, "--hz", help="Replay rate, Hz."),
        workers: Optional[int] = typer.Option(None, "--workers", help="Planner processes (default: one per planner on a multi-core machine)."),
        recover: Recover = False,
        mapping: MappingFile = None,
        ego_topic: EgoTopic = None,
        obstacles_topic: ObstaclesTopic = None,
        route_topic: RouteTopic = None,
        signals_topic: SignalsTopic = None,
        speed_limit: SpeedLimit = None,
        no_infer_stops: NoInferStops = False,
    ) -> None:
        """Replay drive logs and compare energy, time, comfort and safety.

        Example: ehmpp replay sample_logs/urban_udds.mcap --start 0 --end 120 --out ehmpp_out
        """
        from metrics.report import terminal_report
        from jobs.replay_job import ReplayOptions, replay_logs

        from replay.logs.adapters.mapping import use_settings

        setup = log_setup(mapping, ego_topic, obstacles_topic, route_topic, signals_topic,
                          speed_limit, no_infer_stops)
        names = tuple(p.strip() for p in planners.split(",") if p.strip())
        if workers is not None and workers < 1:
            raise UserError("--workers", "must be >= 1")
        opts = ReplayOptions(mode=mode, planners=names, vehicle=vehicle,
                             config=str(config) if config is not None else None,
                             start_s=start, end_s=end, hz=hz, workers=workers,
                             mapping=setup.mapping, recover=recover)
        opts.validate()
        if vehicle is not None:
            from planner.vehicle import load_vehicle
            load_vehicle(vehicle)  # fail fast on a bad vehicle, before any log is read
        paths = list(logs) if logs else [default_log()]
        if not logs and not paths[0].is_file():
            raise UserError(paths[0], "bundled sample log not found; give a LOG path")
        if rrd is not None and len(paths) > 1:
            raise UserError("--rrd", "give --rrd with a single log only (each folder gets replay.rrd)")
        bar = _Bar() if sys.stderr.isatty() else None

        def on_log(p: Path) -> None:
            if bar is not None:
                bar.close()
                sys.stderr.write(f"replaying {p.name}\n")

        try:
            with use_settings(setup.settings):
                runs = replay_logs(paths, out, opts, force=force, rrd=not no_rrd, rrd_path=rrd,
                                   progress=bar, on_log=on_log)
        finally:
            if bar is not None:
                bar.close()
        if as_json:
            payload = runs[0].metrics if len(runs) == 1 else {"runs": [r.metrics for r in runs]}
            sys.stdout.write(json.dumps(payload, indent=2, allow_nan=False) + "\n")
            return
        for r in runs:
            typer.echo(terminal_report(r.metrics))
            typer.echo(f"outputs: {r.out_dir}")
        if len(runs) > 1:
            typer.echo(f"summary: {out / 'summary.md'}")
