"""`ehmpp oracle LOG --time T --distance D`: the least net battery energy any driver could have
used on the log (the clairvoyant energy-optimal oracle, `replay.sim.oracle`), alone."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from ehmpp_cli.log_options import (EgoTopic, MappingFile, NoInferStops, ObstaclesTopic, Recover, RouteTopic,
                                   SignalsTopic, SpeedLimit, log_setup)


def oracle_text(summary: dict, log: str) -> str:
    """The human-readable lines of an oracle summary."""
    g = summary["grid"]
    return "\n".join([
        f"oracle on {log} (clairvoyant: it knows the whole signal schedule and every lead "
        "vehicle's motion in advance)",
        f"  {summary['distance_m']:.1f} m in {summary['time_s']:.1f} s: net {summary['net_kwh'] * 1e3:.1f} Wh "
        f"({summary['wh_per_km']:.1f} Wh/km), end-state normalised {summary['normalised_net_kwh'] * 1e3:.1f} Wh "
        f"({summary['normalised_wh_per_km']:.1f} Wh/km), final speed {summary['v_end_mps']:.2f} m/s",
        f"  traction {summary['traction_kwh'] * 1e3:.1f} Wh, regen {summary['regen_kwh'] * 1e3:.1f} Wh, "
        f"friction {summary['friction_kwh'] * 1e3:.1f} Wh, aux {summary['aux_kwh'] * 1e3:.1f} Wh",
        f"  grid dt {g['dt_s']:.3f} s, dv {g['dv_mps']} m/s, buckets {g['bucket_m']:.3g} m; "
        f"solved in {summary['stats'].get('solve_s', float('nan')):.1f} s",
    ])


class OracleProgress:
    """Progress of the oracle's DP: off a terminal plain lines (on stdout, on stderr with
    ``--json``): one per stage and per pass, the pass's time stages done / total at least every
    15 s; on a terminal a redrawn bar on stderr (`jobs.progress.TaskDisplay`)."""

    def __init__(self, stdout_is_data: bool = False) -> None:
        import time

        from jobs.progress import TaskDisplay

        plain = not sys.stdout.isatty()
        stream = sys.stdout if plain and not stdout_is_data else sys.stderr
        self.silent = not plain and not sys.stderr.isatty()
        self.display = TaskDisplay(stream, tty=not plain)
        self.clock = time.monotonic
        self.last = -1.0

    def stage(self, text: str) -> None:
        if not self.silent:
            self.display.line(f"oracle: {text}")

    def update(self, name: str, k: int, n: int) -> None:
        """Time stage ``k`` of ``n`` of pass ``name`` (called every stage: shown at most 5 times a second)."""
        now = self.clock()
        if self.silent or (now - self.last < 0.2 and k < n - 2):
            return
        self.last = now
        self.display.show({"oracle": {name: {"done": k + 1, "total": n, "fraction": (k + 1) / n}}})

    def close(self) -> None:
        self.display.close()


def register(app: typer.Typer) -> None:
    """Add the `oracle` command to `app`."""

    @app.command("oracle")
    def oracle(
        log: Path = typer.Argument(..., help="MCAP drive log."),
        time_s: Optional[float] = typer.Option(None, "--time", help="Trip time T, s (default: the logged driver's)."),
        distance_m: Optional[float] = typer.Option(None, "--distance", help="Distance D, m (default: the logged driver's)."),
        start: Optional[float] = typer.Option(None, "--start", help="Window start, s from the log start."),
        end: Optional[float] = typer.Option(None, "--end", help="Window end, s from the log start."),
        vehicle: Optional[str] = typer.Option(None, "--vehicle", help="Vehicle preset or TOML file (default bolt_2020)."),
        dt: float = typer.Option(1.0, "--dt", help="Longest DP time step, s (<= 1)."),
        dv: float = typer.Option(0.25, "--dv", help="DP speed quantum, m/s (<= 0.25)."),
        bucket: float = typer.Option(1.0, "--bucket", help="Positions merged per DP cell, m (0 = exact lattice)."),
        corridor: float = typer.Option(50.0, "--corridor", help="Fine pass within this many m of the coarse optimum (0 = one fine pass over everything)."),
        no_jerk: bool = typer.Option(False, "--no-jerk", help="Do not bound the jerk."),
        as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
        recover: Recover = False,
        mapping: MappingFile = None,
        ego_topic: EgoTopic = None,
        obstacles_topic: ObstaclesTopic = None,
        route_topic: RouteTopic = None,
        signals_topic: SignalsTopic = None,
        speed_limit: SpeedLimit = None,
        no_infer_stops: NoInferStops = False,
    ) -> None:
        """The energy-optimal (clairvoyant) profile's energy for distance D in time T.

        Example: ehmpp oracle sample_logs/urban_udds.mcap --end 600 --time 600 --distance 4000
        """
        from planner.energy import trace_energy
        from planner.errors import UserError
        from planner.vehicle import load_vehicle
        from replay.logs.adapters.mapping import use_settings
        from replay.logs.reader import read_drive
        from replay.sim.results import logged_trace
        from replay.sim.oracle import OracleConfig, solve_oracle
        from metrics.summary import clean_json

        from jobs.replay_job import check_window

        check_window(start, end)
        veh = load_vehicle(vehicle)
        if not (0 < dt <= 1.0):
            raise UserError("--dt", f"must be in (0, 1] s, got {dt!r}")
        if not (0 < dv <= 0.25):
            raise UserError("--dv", f"must be in (0, 0.25] m/s, got {dv!r}")
        for name, val in (("--bucket", bucket), ("--corridor", corridor)):
            if not (0 <= val < float("inf")):
                raise UserError(name, f"must be a finite number >= 0, got {val!r}")
        for name, val in (("--time", time_s), ("--distance", distance_m)):
            if val is not None and not val > 0:
                raise UserError(name, f"must be > 0, got {val!r}")
        setup = log_setup(mapping, ego_topic, obstacles_topic, route_topic, signals_topic,
                          speed_limit, no_infer_stops)
        shown = OracleProgress(stdout_is_data=as_json)
        shown.stage(f"reading {Path(log).name}")
        with use_settings(setup.settings):
            drive = read_drive(log, start_s=start, end_s=end, mapping=setup.mapping, recover=recover)
        if drive.ego.height < 2:
            raise UserError(log, "the ego track has fewer than 2 samples in the chosen window")
        if time_s is None or distance_m is None:
            tr = logged_trace(drive)
            e = trace_energy(tr.t, tr.v, None, drive.route.grade_at(tr.s), veh)
            if distance_m is None and not e.distance_m > 0:
                raise UserError(log, f"the logged driver does not move in the window ({e.duration_s:.1f} s): "
                                     "give --distance (and --time) or a longer --end")
            time_s = e.duration_s if time_s is None else time_s
            distance_m = e.distance_m if distance_m is None else distance_m
        cfg = OracleConfig(dt_max_s=dt, dv_mps=dv, bucket_m=bucket, corridor_m=corridor,
                           coarse_dv_mps=4 * dv, jerk=not no_jerk)
        shown.stage(f"solving: {time_s:.0f} s over {distance_m:.0f} m")
        try:
            summary = clean_json(solve_oracle(drive, veh, float(time_s), float(distance_m), cfg,
                                              progress=shown.update).summary())
        finally:
            shown.close()
        if as_json:
            sys.stdout.write(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        else:
            typer.echo(oracle_text(summary, str(log)))
