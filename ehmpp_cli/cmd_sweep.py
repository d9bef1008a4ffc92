"""`ehmpp sweep`: both planners at a list of cruise settings, closed loop, in parallel processes;
the energy/trip-time curves and the saving at equal trip time."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Optional

import typer

from ehmpp_cli.log_options import (EgoTopic, MappingFile, NoInferStops, ObstaclesTopic, Recover, RouteTopic,
                                   SignalsTopic, SpeedLimit, log_setup)


class SweepProgress:
    """Progress of a sweep. Off a terminal (a log file), plain lines on stdout: one per finished
    run, the running runs' ticks done / total at least every 15 s and a line when the outputs
    are written; on a terminal (stderr) one redrawn line: runs done / total and the running
    runs' bars (share of the drive)."""

    def __init__(self) -> None:
        from jobs.progress import TaskDisplay

        plain = not sys.stdout.isatty()
        self.stream = sys.stdout if plain else sys.stderr
        self.display = TaskDisplay(self.stream, tty=not plain and sys.stderr.isatty(), show_stages=False)
        self.log_name = ""
        self.silent = not plain and not sys.stderr.isatty()

    def on_log(self, p: Path) -> None:
        """Sweeping log ``p`` begins."""
        self.log_name = p.stem
        if not self.silent:
            self.display.line(f"sweeping {p.name}")

    def __call__(self, done: int, total: int, row: dict[str, Any] | None) -> None:
        if self.silent:
            return
        frac = done / total if total else 1.0
        if self.display.tty:
            self.display.prefix = f"runs [{'#' * int(frac * 20):<20}] {done}/{total}"
            self.display.show({})
        elif row is not None:
            wh, t = row.get("wh_per_km_normalised"), row.get("trip_time_s")
            res = f"{wh:.1f} Wh/km (end-state normalised) in {t:.0f} s" if wh is not None and t is not None else "done"
            self.display.line(f"[{done}/{total}] {row['planner']}@{row['cruise']}: {res}")
        if done == total:
            self.display.line(f"{self.log_name}: writing sweep/ (pareto.parquet, pareto.png, sweep.md, sweep.json)")

    def tasks(self, states: dict[str, dict[str, Any]]) -> None:
        """The running runs' own progress (`jobs.task_progress.watch`)."""
        if self.silent:
            return
        running = {k: st for k, st in states.items() if st.get("total") and st["done"] < st["total"]}
        if running or self.display.tty:
            self.display.show({self.log_name: running} if running else {})

    def close(self) -> None:
        self.display.close()


def console_summary(summary: dict[str, Any]) -> str:
    """What `ehmpp sweep` prints for one log: the headline first, then the speed-matched savings."""
    from metrics.sweep_gap import gap_closed_sentence
    from metrics.sweep_summary import time_matched_sentence

    out = [f"{summary.get('log')}"]
    head = time_matched_sentence(summary)
    if head:
        out.append(head)
    for m in summary.get("speed_matched", []):
        pct = "-" if m["saving_pct"] is None else f"{m['saving_pct']:+.1f}%"
        tt = lambda x: "-" if x is None else f"{x:.0f} s"  # noqa: E731
        out.append(f"  cruise {m['cruise']:>10}: EHMPP vs baseline {pct:>7} energy "
                   f"(trip time {tt(m['ehmpp_trip_time_s'])} vs {tt(m['baseline_trip_time_s'])}"
                   + ("" if m["both_completed"] else "; not both reached the destination") + ")")
    gaps = {(g["planner"], g["cruise"]): g for g in summary.get("oracle_gaps", [])}
    defaults = [(p, c) for p, c in (summary.get("defaults") or {}).items() if (p, c) in gaps]
    if gaps:
        parts = [f"{p}@{c} {gaps[(p, c)]['gap_pct']:.1f}% (trip time {gaps[(p, c)]['trip_time_s']:.0f} s)"
                 for p, c in defaults if gaps[(p, c)]["gap_pct"] is not None]
        if parts:
            out.append("  optimality gap (the clairvoyant oracle's saving at the same trip time and "
                       "distance): " + "; ".join(parts))
    elif (summary.get("oracle") or {}).get("reason"):
        out.append(f"  oracle: {summary['oracle']['reason']}")
    closed = gap_closed_sentence(summary)
    if closed:
        out.append("  " + closed)
    return "\n".join(out)


def register(app: typer.Typer) -> None:
    """Add the `sweep` command to `app`."""

    @app.command("sweep")
    def sweep(
        logs: Optional[list[Path]] = typer.Argument(
            None, help="MCAP drive logs (default: the bundled sample_logs/urban_udds.mcap)."),
        out: Path = typer.Option(Path("ehmpp_out"), "--out", "-o", help="Output root; writes DIR/<log>/sweep/."),
        cruise: str = typer.Option("40,50,60,70,80,90,limit", "--cruise",
                                   help="Comma-separated cruise settings: km/h, 'limit', 'v_opt' or "
                                        "'<fraction> limit'; PLANNER:SETTING for one planner only "
                                        "(e.g. limit,baseline:60). Each planner also runs its default."),
        planners: str = typer.Option("ehmpp,baseline", "--planners", help="Comma-separated: ehmpp, baseline, ehmpp_spat."),
        jobs: int = typer.Option(1, "--jobs", "-j", help="Runs in parallel (processes here, or the CPUs of a Ray started here)."),
        backend: str = typer.Option("local", "--backend", help="Where runs go: local (processes here) or ray (one Ray task per planner and setting)."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster to join with --backend ray (e.g. auto, ray://head:10001)."),
        vehicle: Optional[str] = typer.Option(None, "--vehicle", help="Vehicle preset or TOML file (default bolt_2020)."),
        config: Optional[Path] = typer.Option(None, "--config", help="Planner config TOML (applies to the planner it names; default EHMPP)."),
        start: Optional[float] = typer.Option(None, "--start", help="Window start, s from the log start."),
        end: Optional[float] = typer.Option(None, "--end", help="Window end, s from the log start."),
        hz: float = typer.Option(10.0, "--hz", help="Replay rate, Hz."),
        force: bool = typer.Option(False, "--force", help="Overwrite existing sweep folders."),
        oracle: bool = typer.Option(False, "--oracle", help="Add the clairvoyant oracle's frontier (one solve per run's trip time) and each run's optimality gap."),
        recover: Recover = False,
        mapping: MappingFile = None,
        ego_topic: EgoTopic = None,
        obstacles_topic: ObstaclesTopic = None,
        route_topic: RouteTopic = None,
        signals_topic: SignalsTopic = None,
        speed_limit: SpeedLimit = None,
        no_infer_stops: NoInferStops = False,
    ) -> None:
        """Sweep cruise settings for both planners: energy against trip time, saving at equal trip time.

        Example: ehmpp sweep sample_logs/urban_udds.mcap --end 600 --cruise 40,60,80,limit --jobs 2

        On a Ray cluster: --backend ray --ray-address auto (every node sees the log and --out).
        """
        if backend == "local" and jobs > 1:  # the runs' workers come loaded (jobs.backends.local)
            from jobs.backends.local import start_fork_server

            start_fork_server()
        from dataclasses import asdict

        from ehmpp_cli.cmd_replay import log_paths
        from jobs.sweep import SweepOptions, parse_cruise_option, sweep_logs
        from replay.logs.adapters.mapping import use_settings

        setup = log_setup(mapping, ego_topic, obstacles_topic, route_topic, signals_topic,
                          speed_limit, no_infer_stops)
        shared, only = parse_cruise_option(cruise)
        opts = SweepOptions(settings=shared, planner_settings=only,
                            planners=tuple(p.strip() for p in planners.split(",") if p.strip()),
                            vehicle=vehicle, config=str(config) if config is not None else None,
                            start_s=start, end_s=end, hz=hz, jobs=jobs, mapping=setup.mapping,
                            recover=recover, adapter=asdict(setup.settings), oracle=oracle,
                            backend=backend, ray_address=ray_address)
        opts.validate()
        paths = log_paths(logs)
        import tempfile

        from jobs.task_progress import watch

        bar = SweepProgress()
        with tempfile.TemporaryDirectory(prefix="ehmpp-sweep-progress-") as folder:
            try:
                with use_settings(setup.settings), watch(folder, bar.tasks):
                    results = sweep_logs(paths, out, opts, force=force, progress=bar, on_log=bar.on_log,
                                         progress_dir=Path(folder))
            finally:
                bar.close()
        for r in results:
            typer.echo(console_summary(r.summary))
            typer.echo(f"outputs: {r.out_dir}")
        from jobs.summary import refresh_fleet_summary

        fleet = refresh_fleet_summary(out)  # a replayed fleet in --out: its summary takes the sweeps
        if fleet is not None:
            typer.echo(f"fleet summary: {fleet}")
