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


_FLAG_VALUES = ("true", "false", "yes", "no", "on", "off", "1", "0")


def default_log() -> Path:
    """The bundled sample log, relative to the installed package."""
    import planner

    return Path(planner.__file__).resolve().parent.parent / "sample_logs" / "urban_udds.mcap"


def log_paths(logs: list[Path] | None) -> list[Path]:
    """The logs given, or the bundled default log (`UserError` if it is missing)."""
    paths = list(logs) if logs else [default_log()]
    if not logs and not paths[0].is_file():
        raise UserError(paths[0], "bundled sample log not found; give a LOG path")
    return paths


class BatchProgress:
    """Progress of a batch. On a terminal (stderr) one redrawn line: logs done / total and ETA,
    and the running planners' bars (share of the drive) and the writing stage. Otherwise (a log
    file: on stdout, or on stderr when stdout carries ``--json``) plain lines: one per finished
    log, a heartbeat every `HEARTBEAT_S` seconds, the planners' ticks done / total at least
    every 15 s (`jobs.task_progress.heartbeat_s`) and one line per output stage
    (`jobs.progress.TaskDisplay`)."""

    HEARTBEAT_S = 30.0

    def __init__(self, stream=None, tty: bool | None = None, stdout_is_data: bool = False) -> None:
        from jobs.progress import TaskDisplay

        if stream is None:
            plain = not sys.stdout.isatty()
            stream = sys.stdout if plain and not stdout_is_data else sys.stderr
            tty = (not plain) and sys.stderr.isatty() if tty is None else tty
        self.stream = stream
        self.tty = self.stream.isatty() if tty is None else tty
        self.t0 = self.last = time.monotonic()
        self.drawn = False
        self.quiet = False
        self.display = TaskDisplay(self.stream, self.tty)

    def _line(self, text: str) -> None:
        if self.drawn or self.display.drawn:
            self.stream.write("\r\033[K")
            self.drawn = self.display.drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()
        self.last = time.monotonic()

    def tasks(self, states: dict) -> None:
        """The running tasks' own progress (`jobs.fleet` polls it from their files)."""
        self.display.show(states)

    def start(self, total: int, to_run: int, skipped: list[str]) -> None:
        self.quiet = total == 1  # one log: the bar or heartbeat only; its result is printed at the end
        for name in skipped:
            self._line(f"{name}: up to date (same log content and options), skipped; --force redoes it")
        if to_run and not self.quiet:
            self._line(f"replaying {to_run} of {total} logs")

    def log_done(self, outcome, done: int, total: int) -> None:
        if self.quiet:
            return
        head = f"[{done}/{total}] {outcome.name}"
        if outcome.status == "failed":
            self._line(f"{head}: FAILED: {outcome.error}")
            return
        parts = []
        for d, m in (outcome.metrics or {}).get("drivers", {}).items():
            wh, t = m["energy"].get("wh_per_km"), m["progress"].get("duration_s")
            if wh is not None and t is not None:
                parts.append(f"{d} {wh:.1f} Wh/km in {t:.0f} s")
        self._line(f"{head}: done in {outcome.wall_s:.0f} s" + (f" ({'; '.join(parts)})" if parts else ""))

    def tick(self, done: int, total: int, fraction: float) -> None:
        now = time.monotonic()
        elapsed = now - self.t0
        eta = f"ETA {_clock(elapsed * (1 - fraction) / fraction)}" if fraction > 0.01 else "ETA -"
        if self.tty:
            if self.quiet:  # one log: the planners' bars say it all (`tasks`)
                return
            bar = "#" * int(fraction * 20)
            self.display.prefix = (f"logs {done}/{total} [{bar:<20}] {fraction * 100:5.1f}%  "
                                   f"{_clock(elapsed)} elapsed  {eta}")
            if now - self.last < 0.2:
                return
            self.last = now
            self.stream.write(f"\r\033[K{self.display.prefix}")
            self.stream.flush()
            self.drawn = True
        elif now - self.last >= self.HEARTBEAT_S:
            self._line(f"... {done}/{total} logs done, {fraction * 100:.0f}% of the work, "
                       f"{_clock(elapsed)} elapsed, {eta}")

    def close(self) -> None:
        if self.drawn or self.display.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = self.display.drawn = False


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def _sweep_sentence(folder: Path | None) -> str | None:
    """The time-matched headline of a matching sweep in a replay's folder (None if none)."""
    from jobs.replay_job import sweep_sentence

    info = Path(folder) / "run.json" if folder is not None else None
    if info is None or not info.is_file():
        return None
    return sweep_sentence(Path(folder), json.loads(info.read_text()))


def register(app: typer.Typer) -> None:
    """Add the `replay` command to `app`."""

    @app.command("replay")
    def replay(
        logs: Optional[list[str]] = typer.Argument(
            None, metavar="LOG", help="Logs, folders of logs (*.mcap) or quoted glob patterns "
                       "(default: the bundled sample_logs/urban_udds.mcap)."),
        out: Path = typer.Option(Path("ehmpp_out"), "--out", "-o", help="Output root; one folder per log."),
        mode: str = typer.Option("closed-loop", "--mode", help="closed-loop (planners drive) or open-loop."),
        planners: str = typer.Option("ehmpp,baseline", "--planners", help="Comma-separated: ehmpp, baseline, ehmpp_spat (EHMPP with SPaT and coasting, beyond the paper)."),
        user_planners: Optional[list[str]] = typer.Option(
            None, "--planner", metavar="NAME=module:function",
            help="Also replay your planner as driver NAME: a factory (name, vehicle, config) -> Planner "
                 "(docs/ARCHITECTURE.md); module may be a dotted name or a .py path. Repeatable."),
        vehicle: Optional[str] = typer.Option(None, "--vehicle", help="Vehicle preset or TOML file (default bolt_2020)."),
        config: Optional[Path] = typer.Option(None, "--config", help="Planner config TOML (applies to the planner it names; default EHMPP)."),
        start: Optional[float] = typer.Option(None, "--start", help="Window start, s from the log start."),
        end: Optional[float] = typer.Option(None, "--end", help="Window end, s from the log start."),
        no_rrd: bool = typer.Option(False, "--no-rrd", help="Do not write the Rerun recording."),
        rrd: Optional[Path] = typer.Option(None, "--rrd", help="Write the Rerun recording here instead of the output folder."),
        as_json: bool = typer.Option(False, "--json", help="Print metrics.json to stdout (nothing else)."),
        force: bool = typer.Option(False, "--force", help="Redo logs that are up to date and overwrite existing output folders."),
        hz: float = typer.Option(10.0, "--hz", help="Replay rate, Hz."),
        jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="Tasks at once (one per planner per log; default one per core)."),
        workers: Optional[int] = typer.Option(None, "--workers", hidden=True, help="Old name of --jobs."),
        backend: str = typer.Option("local", "--backend", help="Where tasks run: local (processes here) or ray."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster to join with --backend ray (e.g. auto, ray://head:10001)."),
        cruise: Optional[str] = typer.Option(None, "--cruise", help="Cruise policy for both planners: km/h, 'limit', 'v_opt' or '<fraction> limit' (default: EHMPP v_opt, baseline limit)."),
        recover: Recover = False,
        mapping: MappingFile = None,
        ego_topic: EgoTopic = None,
        obstacles_topic: ObstaclesTopic = None,
        route_topic: RouteTopic = None,
        signals_topic: SignalsTopic = None,
        speed_limit: SpeedLimit = None,
        no_infer_stops: NoInferStops = False,
        oracle: bool = typer.Option(False, "--oracle", help="Add the clairvoyant energy-optimal oracle as a fourth driver (optimality gaps)."),
        oracle_match: str = typer.Option("baseline", "--oracle-match", help="Match the oracle's trip time and distance to: baseline, ehmpp, ehmpp_spat or logged."),
    ) -> None:
        """Replay drive logs and compare energy, time, comfort and safety.

        Several logs run in parallel (--jobs); a log whose output folder already holds its
        results for the same log content and options is skipped as up to date (--force redoes
        it), so an interrupted batch resumes where it stopped. With more than one log,
        OUT/summary.{md,json,parquet} hold the fleet statistics. Exit code 0 when every log was
        replayed, 1 when some failed (listed in the summary and above), 2 on a user error.

        Example: ehmpp replay sample_logs/ --jobs 2 --out ehmpp_out
        """
        if backend == "local":  # first: the fork server loads the planners while this reads on
            from jobs.backends.local import start_fork_server

            start_fork_server()
        from jobs.fleet import expand_logs, run_batch
        from metrics.fleet_report import fleet_text
        from metrics.report import terminal_report
        from jobs.replay_job import ReplayOptions

        setup = log_setup(mapping, ego_topic, obstacles_topic, route_topic, signals_topic,
                          speed_limit, no_infer_stops)
        names = tuple(p.strip() for p in planners.split(",") if p.strip())
        from planner.registry import parse_spec
        users = tuple(parse_spec(text) for text in user_planners or ())
        if jobs is None and workers is not None:
            jobs = workers
        if jobs is not None and jobs < 1:
            raise UserError("--jobs", "must be >= 1")
        opts = ReplayOptions(mode=mode, planners=names, vehicle=vehicle,
                             config=str(config) if config is not None else None,
                             start_s=start, end_s=end, hz=hz, workers=1,
                             mapping=setup.mapping, recover=recover, cruise=cruise, oracle=oracle,
                             oracle_match=oracle_match, user_planners=users)
        opts.validate()
        from planner.cruise import check_top_speed, parse_cruise
        from planner.vehicle import load_vehicle
        veh = load_vehicle(vehicle)  # fail fast on a bad vehicle, before any log is read
        if cruise is not None:
            check_top_speed(parse_cruise(cruise, "--cruise"), veh.v_max_mps, "--cruise")
        for item in logs or []:
            if item.lower() in _FLAG_VALUES and not Path(item).exists():
                raise UserError(item, "no such log; on/off options take no value (write --force, not --force true)")
        from replay.logs.reader import check_file

        for item in logs or []:  # every log named by path: exists, readable, an MCAP, before any work
            if Path(item).exists() and not Path(item).is_dir():
                check_file(Path(item))
        paths = expand_logs(list(logs)) if logs else log_paths(None)
        if rrd is not None and len(paths) > 1:
            raise UserError("--rrd", "give --rrd with a single log only (each folder gets replay.rrd)")
        fleet = len(paths) > 1 or any(Path(p).is_dir() or not Path(p).exists() for p in logs or [])
        batch = run_batch(paths, out, opts, settings=setup.settings, force=force, rrd=not no_rrd,
                          rrd_path=rrd, backend=backend, jobs=jobs, address=ray_address,
                          summary=fleet, reporter=BatchProgress(stdout_is_data=as_json))
        done = [o for o in batch.outcomes if o.metrics is not None]
        if as_json:
            payload = done[0].metrics if not fleet and done else {
                "runs": [o.metrics for o in done],
                "failed": [{"log": o.log, "error": o.error} for o in batch.failed]}
            sys.stdout.write(json.dumps(payload, indent=2, allow_nan=False) + "\n")
        elif not fleet and done:
            typer.echo(terminal_report(done[0].metrics, _sweep_sentence(done[0].out_dir)))
            typer.echo(f"outputs: {done[0].out_dir}")
        else:
            for o in done:
                typer.echo(f"outputs: {o.out_dir}")
            if batch.summary is not None:
                typer.echo(fleet_text(batch.summary))
        if batch.summary_path is not None and not as_json:
            typer.echo(f"summary: {batch.summary_path}")
        if len(batch.outcomes) == 1 and batch.failed and batch.failed[0].user_error:
            raise UserError(None, batch.failed[0].error or "failed")  # one log: a plain user error
        if batch.failed:
            for o in batch.failed:
                sys.stderr.write(f"ehmpp: error: {o.error}\n")
            sys.stderr.write(f"ehmpp: {len(batch.failed)} of {len(batch.outcomes)} logs failed\n")
            raise typer.Exit(1)
