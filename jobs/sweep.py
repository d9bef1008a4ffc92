"""Cruise-speed sweep: each planner at each cruise setting, closed loop, in parallel processes.

Why: a planner that cruises slower uses less energy per km and takes longer. Comparing EHMPP at
its optimal cruise speed with a baseline at the limit mixes the planner's skill with the speed
choice. The sweep runs both planners at the same settings and reads the saving at equal trip
time off EHMPP's energy/trip-time curve (`metrics.pareto`, `metrics.sweep_summary`).

Every run drives the same trip: from the window's start to where the recorded driver got to by
its end (`metrics.trip`). Its trip time is the time to reach that station; its energy is net
battery energy up to there, end-state normalised (`planner.end_state`). A run that does not get
there within the log has no comparable trip time: it is kept in the table (``completed`` false)
but not on the curve.

Entry points: `parse_cruise_option` (and `parse_settings`), `SweepOptions`, `sweep_tasks` (plain dicts), `run_setting` (one
run; a top-level function of plain data, so any process pool or cluster can run it),
`run_sweep` (all runs of one log through an execution backend, `jobs.backends`: ``local``
spawned processes, polars is not fork-safe, or ``ray`` tasks on a Ray cluster; each (planner,
setting) one task), `write_sweep` (DIR/<log>/sweep/ atomically) and `sweep_logs`.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import polars as pl

from jobs.backends import get_backend, run_tasks
from planner.cruise import check_top_speed, parse_cruise
from planner.errors import UserError
from planner.vehicle import load_vehicle
from replay.atomic import atomic_directory

DEFAULT_SETTINGS = "40,50,60,70,80,90,limit"
DEFAULT_CRUISE = {"ehmpp": "v_opt", "ehmpp_spat": "v_opt", "baseline": "limit"}  # each planner's own (PlannerConfig) setting
ROW_SCHEMA = {"planner": pl.String, "cruise": pl.String, "default": pl.Boolean, "trip_time_s": pl.Float64,
              "distance_m": pl.Float64, "mean_speed_mps": pl.Float64, "end_speed_mps": pl.Float64,
              "net_kwh": pl.Float64, "net_kwh_normalised": pl.Float64, "wh_per_km": pl.Float64,
              "wh_per_km_normalised": pl.Float64, "completed": pl.Boolean, "collisions": pl.Int64,
              "red_violations": pl.Int64}

Progress = Callable[[int, int, dict[str, Any] | None], None]  # (done, total, finished row)


def parse_settings(text: str, source: str = "--cruise") -> tuple[str, ...]:
    """Comma-separated cruise settings as canonical labels (`planner.cruise`); `UserError` on an
    empty list, an unknown value, a duplicate or a planner-only setting (`parse_cruise_option`)."""
    shared, only = parse_cruise_option(text, source)
    if only:
        raise UserError(source, f"a setting for one planner ({next(iter(only))}:...) is not allowed here")
    return shared


def parse_cruise_option(text: str, source: str = "--cruise") -> tuple[tuple[str, ...], dict[str, tuple[str, ...]]]:
    """``--cruise`` as (settings every planner runs, settings only one planner runs): items are
    cruise settings (`planner.cruise`) or ``PLANNER:SETTING`` for one planner only, e.g.
    ``limit,baseline:60`` (every planner at the limit, the baseline also at 60 km/h). Canonical
    labels; `UserError` on an empty list, an unknown value or a duplicate."""
    items = [t.strip() for t in str(text).split(",")]
    if not any(items):
        raise UserError(source, "give at least one cruise setting (e.g. 40,50,60,limit)")
    if any(not t for t in items):
        raise UserError(source, f"empty cruise setting in {text!r}")
    shared: list[str] = []
    only: dict[str, list[str]] = {}
    for t in items:
        planner, sep, value = t.rpartition(":")
        planner = planner.strip()
        if sep and not planner:
            raise UserError(source, f"no planner before ':' in {t!r} (e.g. baseline:60)")
        label = parse_cruise(value.strip() if sep else t, source).label
        (only.setdefault(planner, []) if sep else shared).append(label)
    for who, labels in [(None, shared), *only.items()]:
        dup = sorted({x for x in labels if labels.count(x) > 1 or (who and x in shared)})
        if dup:
            raise UserError(source, f"cruise setting {dup[0]!r} is listed twice" + (f" for {who}" if who else ""))
    return tuple(shared), {p: tuple(v) for p, v in only.items()}


@dataclass
class SweepOptions:
    """Options of a sweep. ``settings``: canonical cruise labels every planner runs
    (`parse_cruise_option`), ``planner_settings``: more labels for one planner only (e.g. the
    baseline also at 60 km/h); every planner also runs its default (EHMPP ``v_opt``, baseline
    ``limit``) so the replay's own numbers sit on the plot. ``adapter``: `replay.logs.adapters.mapping.AdapterSettings` as a dict
    (third-party log options). ``backend``: where the runs go (`jobs.backends`: ``local`` or
    ``ray``), ``ray_address`` the Ray cluster to join (None: start a local Ray of ``jobs`` CPUs)."""

    settings: tuple[str, ...]
    planners: tuple[str, ...] = ("ehmpp", "baseline")
    planner_settings: dict[str, tuple[str, ...]] = field(default_factory=dict)
    vehicle: str | None = None
    config: str | None = None
    start_s: float | None = None
    end_s: float | None = None
    hz: float = 10.0
    jobs: int = 1
    mapping: dict[str, str] | None = None
    recover: bool = False
    adapter: dict[str, Any] = field(default_factory=dict)
    oracle: bool = False  # add the oracle's frontier and each run's optimality gap (jobs.sweep_oracle)
    backend: str = "local"
    ray_address: str | None = None

    def replay_options(self, planner: str | None = None, cruise: str | None = None) -> Any:
        """The `ReplayOptions` of one run (closed loop, one planner, no plans kept)."""
        from jobs.replay_job import ReplayOptions

        return ReplayOptions(mode="closed-loop", planners=(planner,) if planner else self.planners,
                             vehicle=self.vehicle, config=self.config, start_s=self.start_s,
                             end_s=self.end_s, hz=self.hz, workers=1, keep_plans="none",
                             mapping=self.mapping, recover=self.recover, cruise=cruise)

    def validate(self) -> None:
        """`UserError` on options that cannot work, before any log is read or file written."""
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise UserError("--jobs", f"must be a whole number >= 1, got {self.jobs!r}")
        get_backend(self.backend)  # an unknown backend fails before any work
        if self.ray_address is not None and self.backend != "ray":
            raise UserError("--ray-address", "only applies with --backend ray")
        if not self.settings and not self.planner_settings:
            raise UserError("--cruise", "give at least one cruise setting (e.g. 40,50,60,limit)")
        for p in self.planner_settings:
            if p not in self.planners:
                raise UserError("--cruise", f"setting for planner {p!r}, which is not in --planners "
                                            f"({', '.join(self.planners)})")
        self.replay_options().validate()
        vehicle = load_vehicle(self.vehicle)
        for s in (*self.settings, *(x for v in self.planner_settings.values() for x in v)):
            check_top_speed(parse_cruise(s, "--cruise"), vehicle.v_max_mps, "--cruise")


def run_cruise(planner: str, settings: tuple[str, ...], only: dict[str, tuple[str, ...]] | None = None) -> list[str]:
    """The settings ``planner`` runs: ``settings``, then its own ones in ``only``, then its
    default when not listed."""
    mine = list(dict.fromkeys([*settings, *(only or {}).get(planner, ())]))
    d = DEFAULT_CRUISE.get(planner)
    return mine + ([d] if d is not None and d not in mine else [])


def sweep_tasks(log: str | Path, options: SweepOptions) -> list[dict[str, Any]]:
    """One plain-data task per (planner, cruise setting) of ``log``."""
    base = asdict(options)
    for key in ("jobs", "backend", "ray_address"):  # where the runs go, not what they compute
        base.pop(key)
    return [{"log": str(log), "planner": p, "cruise": c, "default": c == DEFAULT_CRUISE.get(p),
             "options": base} for p in options.planners
            for c in run_cruise(p, options.settings, options.planner_settings)]


def driver_row(metrics: dict[str, Any], driver: str) -> dict[str, Any]:
    """The sweep row fields of ``driver`` in a metrics.json dict."""
    m = metrics["drivers"][driver]
    e, p, s = m["energy"], m["progress"], m["safety"]
    return {"trip_time_s": p["duration_s"], "distance_m": p["distance_m"],
            "mean_speed_mps": p["mean_speed_mps"], "end_speed_mps": p.get("end_speed_mps"),
            "net_kwh": e["net_kwh"], "net_kwh_normalised": e["net_kwh_normalised"],
            "wh_per_km": e["wh_per_km"], "wh_per_km_normalised": e["wh_per_km_normalised"],
            "completed": bool(p["completed"]), "collisions": int(s["collisions"]),
            "red_violations": int(s["red_violations"])}


def run_setting(task: dict[str, Any]) -> dict[str, Any]:
    """Replay one planner at one cruise setting to the recorded driver's end station.

    ``task``: a dict from `sweep_tasks` (plain data only). Returns ``{"row": ..., "logged": ...,
    "info": {...}}`` with the rows in `ROW_SCHEMA`'s fields (``logged``: the recorded driver over
    the same trip) and, with ``oracle``, ``"trace": {"t", "s"}`` (the run's times and stations up
    to the destination)."""
    from metrics.summary import compute_metrics
    from metrics.trip import crop_to_station, destination_station
    from replay.logs.adapters.mapping import AdapterSettings, use_settings
    from jobs.replay_job import run_replay

    o = dict(task["options"])
    adapter = AdapterSettings(**o.pop("adapter", {}))
    opts = SweepOptions(**o)
    ticks = None
    if task.get("progress_file"):  # read by the parent (jobs.task_progress.watch)
        from jobs.task_progress import TaskProgress

        ticks = TaskProgress(task["progress_file"], label=f"{task['planner']}@{task['cruise']}")
    with use_settings(adapter):
        run = run_replay(task["log"], opts.replay_options(task["planner"], task["cruise"]), ticks)
    table = run.result.table
    s_dest = destination_station(table)
    trip, reached = crop_to_station(table, s_dest)
    info = dict(run.run_info)
    info["drivers"] = {d: {**info["drivers"].get(d, {}), **r} for d, r in reached.items()}
    m = compute_metrics(trip, info, run.vehicle)
    row = {"planner": task["planner"], "cruise": task["cruise"], "default": bool(task["default"]),
           **driver_row(m, task["planner"])}
    logged = {"planner": "logged", "cruise": "recorded", "default": False, **driver_row(m, "logged")}
    s0 = float(table.filter(pl.col("driver") == "logged")["s"][0])
    out = {"row": row, "logged": logged,
           "info": {"log": info["log"], "log_name": info["log_name"], "vehicle": run.vehicle.name,
                    "window_s": info["window_s"], "trip_distance_m": s_dest - s0,
                    "destination_s_m": s_dest}}
    if opts.oracle:  # where the run drove, so its oracle is bounded by the cars it had ahead (jobs.sweep_oracle)
        mine = trip.filter(pl.col("driver") == task["planner"])
        out["trace"] = {"t": mine["t"].to_list(), "s": mine["s"].to_list()}
    return out


def _pool_run(tasks: list[dict[str, Any]], jobs: int, progress: Progress | None, *,
              backend: str = "local", address: str | None = None) -> list[dict[str, Any]]:
    """`run_setting` of every task, in task order (`jobs.backends.run_tasks`)."""
    hear = None if progress is None else (lambda done, total, _i, res: progress(done, total, res["row"]))
    return run_tasks(run_setting, tasks, jobs, backend=backend, address=address, on_result=hear)


@dataclass
class SweepResult:
    """One log's sweep: the runs table, the recorded driver's row and sweep.json's dict."""

    rows: pl.DataFrame
    summary: dict[str, Any]
    out_dir: Path | None = None


def run_sweep(log: str | Path, options: SweepOptions, progress: Progress | None = None, *,
              progress_dir: Path | None = None) -> SweepResult:
    """Run every (planner, setting) of ``log`` (nothing written). ``progress_dir``: each run
    reports its ticks there (`jobs.task_progress`)."""
    from metrics.sweep_summary import summarise
    from jobs.task_progress import task_file

    options.validate()
    tasks = sweep_tasks(log, options)
    for i, t in enumerate(tasks):
        if progress_dir is not None:
            t["progress_file"] = str(task_file(progress_dir, f"{Path(log).stem}-{i:03d}"))
    outs = _pool_run(tasks, options.jobs, progress, backend=options.backend, address=options.ray_address)
    rows = [o["row"] for o in outs]
    logged = outs[0]["logged"]
    summary: dict[str, Any] = {**outs[0]["info"], "mode": "closed-loop", "hz": options.hz,
                               "config": options.config, "planners": list(options.planners),
                               "settings": list(options.settings),
                               "planner_settings": {p: list(v) for p, v in options.planner_settings.items()},
                               "defaults": dict(DEFAULT_CRUISE),
                               "energy": "wh_per_km_normalised", "runs": rows, "logged": logged}
    summary.update(summarise(rows, logged, DEFAULT_CRUISE))
    if options.oracle:
        from jobs.sweep_oracle import add_oracle_frontier

        traces = {(o["row"]["planner"], o["row"]["cruise"]): o.get("trace") for o in outs}
        add_oracle_frontier(summary, log, options, traces)
    return SweepResult(rows=pl.DataFrame(rows, schema=ROW_SCHEMA), summary=summary)


def sweep_dir(out_root: str | Path, log: str | Path) -> Path:
    """DIR/<log name>/sweep/."""
    return Path(out_root) / Path(log).stem / "sweep"


def write_sweep(result: SweepResult, target: Path, *, force: bool = False,
                extra_curves: list[dict[str, Any]] | None = None) -> Path:
    """pareto.parquet, pareto.png, sweep.md and sweep.json in ``target``, atomically; the
    oracle's frontier (when the sweep has one) is drawn on pareto.png with ``extra_curves``."""
    from jobs.sweep_oracle import frontier_curve
    from metrics.pareto_figure import write_pareto_figure
    from metrics.summary import clean_json
    from metrics.sweep_gap import gap_closed_markdown
    from metrics.sweep_summary import sweep_markdown

    if target.exists() and not force:
        raise UserError(target, "output folder already exists; use --force to overwrite it")
    summary = clean_json(result.summary)
    with atomic_directory(target, force=force) as tmp:
        result.rows.write_parquet(tmp / "pareto.parquet")
        write_pareto_figure(summary, tmp / "pareto.png", [*frontier_curve(summary), *(extra_curves or [])])
        (tmp / "sweep.md").write_text("\n".join([sweep_markdown(summary), *gap_closed_markdown(summary)]))
        (tmp / "sweep.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)
        for f in tmp.iterdir():
            os.chmod(f, 0o666 & ~mask)
    result.out_dir = target
    return target


def sweep_logs(logs: list[Path], out_root: Path, options: SweepOptions, *, force: bool = False,
               progress: Progress | None = None,
               on_log: Callable[[Path], None] | None = None,
               progress_dir: Path | None = None) -> list[SweepResult]:
    """Sweep several logs, DIR/<log>/sweep/ each; refuses before any work if a sweep folder
    exists and ``force`` is not set. When DIR/<log>/ holds a replay with the same log, window,
    vehicle and config, its report is rebuilt so that it leads with the time-matched saving."""
    from jobs.replay_job import rebuild_report

    options.validate()
    names = [Path(p).stem for p in logs]
    if len(set(names)) != len(names):
        raise UserError(None, "two logs have the same name; their output folders would collide")
    for p in logs:
        if not Path(p).is_file():
            raise UserError(p, "log file not found")
        if sweep_dir(out_root, p).exists() and not force:
            raise UserError(sweep_dir(out_root, p), "output folder already exists; use --force to overwrite it")
    out = []
    for p in logs:
        if on_log is not None:
            on_log(Path(p))
        res = run_sweep(p, options, progress, progress_dir=progress_dir)
        write_sweep(res, sweep_dir(out_root, p), force=force)
        replay_dir = sweep_dir(out_root, p).parent
        if (replay_dir / "results.parquet").is_file() and (replay_dir / "run.json").is_file():
            rebuild_report(replay_dir, "md")
        out.append(res)
    return out
