"""Replay orchestration: read a log, replay the drivers, build the table, compute the metrics,
write the outputs. Importable (the CLI is a thin layer over it).

Entry points:

* `ReplayOptions`: everything a replay depends on (mode, planners, users' planners, vehicle,
  config, window, hz).
* `replay_drive(drive, vehicle, options)` -> `ReplayResult` (engines + table, in memory).
* `run_replay(log, options)` -> `RunOutput` (read + replay + metrics, nothing written).
* `write_outputs(run, out_dir, force=, rrd=)`: results.parquet, run.json, metrics.json,
  report.md, figures, replay.rrd, all in one atomic directory.
* `run_planner` / `assemble_result` / `finish_run`: the steps of `run_replay`, which a batch
  (`jobs.fleet`) runs as separate tasks.
* `load_saved(dir)` / `rebuild_report(dir, fmt)`: the report from saved results, no replay.

The planners are independent, so with ``workers >= 2`` each runs in its own spawned process
(polars is not fork-safe); the drive is pickled to them once. Planners are built through
`planner.registry` (built-ins by name; a user's ``module:function`` factory with the
`planner.interface` signature), each replayed as its own driver through the same engines.
"""

from __future__ import annotations

import importlib
import json
import multiprocessing as mp
import os
import pickle
import signal
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import polars as pl

from planner import registry
from jobs.memory import release_memory
from jobs.progress import Progress, as_progress
from planner.errors import UserError
from planner.interface import Planner
from planner.types import PlanningRequest, Trajectory
from planner.vehicle import Vehicle, load_vehicle
from replay.atomic import atomic_directory, shared_mode, signals_deferred, write_text_atomic
from replay.sim.closed_loop import run_closed_loop, tick_times
from replay.logs.coverage import coverage
from replay.logs.drive import Drive
from replay.sim.open_loop import OPEN_LOOP_SCHEMA, run_open_loop
from replay.sim.plan_spool import PlanSpool
from replay.sim.results import DriverTrace, ReplayResult, build_table, logged_trace

PLANNER_NAMES = registry.builtin_names()
MODES = ("closed-loop", "open-loop")
ORACLE_MATCHES = ("baseline", "ehmpp", "ehmpp_spat", "logged")  # drivers the oracle's T and D can be matched to
DEFAULT_FACTORY = "planner.registry:make"



def check_window(start_s: float | None, end_s: float | None) -> None:
    """`UserError` naming ``--start``/``--end`` for a window that cannot select anything."""
    for name, val in (("--start", start_s), ("--end", end_s)):
        if val is not None and not (val >= 0 and val < float("inf")):
            raise UserError(name, f"must be a finite number of seconds >= 0, got {val!r}")
    if end_s is not None and end_s <= 0:
        raise UserError("--end", f"must be > 0 s (the window's end, s after the log start), got {end_s!r}")
    if start_s is not None and end_s is not None and start_s >= end_s:
        raise UserError("--start", f"start ({start_s:g} s) must be before end ({end_s:g} s)")


@dataclass
class ReplayOptions:
    """Options of one replay. ``config``: a planner TOML file; it applies to the planner it names
    (``name = "baseline"``), otherwise to EHMPP; the other planner keeps its defaults.
    ``workers``: processes for the planners (None = one per planner when the machine has the
    cores). ``planner_factory``: ``"module:function"`` building the built-in planners from
    ``(name, vehicle, config)`` (tests substitute doubles). ``user_planners``: (driver name,
    ``"module:function"``) of users' planners replayed beside the built-ins (``--planner``); a
    config file whose ``name`` is one of them goes to that planner (as the TOML table)."""

    mode: str = "closed-loop"
    planners: tuple[str, ...] = registry.DEFAULT_PLANNERS
    vehicle: str | None = None
    config: str | None = None
    start_s: float | None = None
    end_s: float | None = None
    hz: float = 10.0
    workers: int | None = None
    keep_plans: str = "compact"
    planner_factory: str = DEFAULT_FACTORY
    mapping: dict[str, str] | None = None  # role -> topic, for logs with several candidates
    recover: bool = False  # salvage a truncated/damaged log by a linear read
    oracle: bool = False  # add the clairvoyant energy-optimal oracle as the driver "oracle"
    oracle_match: str = "baseline"  # whose trip time and distance the oracle is matched to
    cruise: str | None = None  # cruise policy for every planner (planner.cruise); None = each one's own
    user_planners: tuple[tuple[str, str], ...] = ()

    @property
    def drivers(self) -> tuple[str, ...]:
        """The planner drivers to replay: the built-ins, then the users' planners."""
        return tuple(self.planners) + tuple(name for name, _ in self.user_planners)

    def validate(self) -> None:
        """Raise `UserError` on options that cannot work (before any log is read)."""
        if self.mode not in MODES:
            raise UserError("--mode", f"unknown mode {self.mode!r}; choose one of {', '.join(MODES)}")
        if not self.planners and not self.user_planners:
            raise UserError("--planners", "give at least one planner (ehmpp, baseline or --planner)")
        users = [name for name, _ in self.user_planners]
        if len(set(users)) != len(users):
            raise UserError("--planner", "two --planner options have the same name")
        for name, spec in self.user_planners:
            registry.check_name(name)
            registry.load_factory(spec, f"--planner {name}")
        for p in self.planners:
            if p not in PLANNER_NAMES:
                raise UserError("--planners", f"unknown planner {p!r}; known planners: {', '.join(PLANNER_NAMES)}")
        if len(set(self.planners)) != len(self.planners):
            raise UserError("--planners", "a planner is listed twice")
        if not (self.hz > 0 and self.hz <= 100):
            raise UserError("--hz", f"replay rate must be in (0, 100] Hz, got {self.hz!r}")
        check_window(self.start_s, self.end_s)
        if self.config is not None:
            users = tuple(name for name, _ in self.user_planners)
            for name in self.planners:  # the whole config, in this process, before any work
                planner_config(name, self.config, users, planners=self.planners)
        if self.oracle_match not in ORACLE_MATCHES:
            raise UserError("--oracle-match", f"unknown driver {self.oracle_match!r}; choose one of "
                                              f"{', '.join(ORACLE_MATCHES)}")
        if self.oracle and self.oracle_match != "logged" and self.oracle_match not in self.planners:
            raise UserError("--oracle-match", f"{self.oracle_match!r} is not among the replayed planners "
                                              f"({', '.join(self.planners)})")
        if self.cruise is not None:
            from planner.cruise import parse_cruise
            parse_cruise(self.cruise, "--cruise")
        if self.keep_plans not in ("compact", "full", "none"):
            raise UserError("keep_plans", f"must be compact, full or none, got {self.keep_plans!r}")


@dataclass
class RunOutput:
    """A replayed log: the drive, the vehicle, the in-memory result, run.json and metrics.json."""

    drive: Drive
    vehicle: Vehicle
    result: ReplayResult
    run_info: dict[str, Any]
    metrics: dict[str, Any]
    out_dir: Path | None = None
    timing_s: dict[str, float] = field(default_factory=dict)
    sweep_sentence: str | None = None  # time-matched headline of a matching sweep in the folder


# ---------------------------------------------------------------------------------------------
# Planners

def _factory(spec: str) -> Callable[..., Any]:
    mod, _, fn = spec.partition(":")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as err:
        raise UserError(None, f"planner factory {spec!r} is not available: {err}") from None


def planner_config(name: str, config_path: str | None, user_names: tuple[str, ...] = (), *,
                   planners: tuple[str, ...] = PLANNER_NAMES) -> Any:
    """The config for planner ``name`` (None = the planner's default): a `PlannerConfig` for a
    built-in, the TOML table for a user's planner the file names (``name = "..."``). A file for a
    built-in applies to the planner its ``name`` key gives (default ehmpp), which must be among
    ``planners``."""
    if config_path is None:
        return None
    from planner.config import config_planner, default_config, load_config
    from planner.toml_file import read_toml

    data = read_toml(config_path, "config file")
    named = data.get("name")
    if named in user_names:
        return data if name == named else None
    if name in user_names:
        return None
    if name != config_planner(config_path, planners, PLANNER_NAMES):
        return None
    return load_config(config_path, base=default_config(name))


class _UserPlanner:
    """A user's planner, with its failures and malformed plans reported as one-line UserErrors
    naming it (a bug in a user's planner is the user's to fix, not a traceback of ours)."""

    def __init__(self, name: str, spec: str, planner: Any) -> None:
        self.source = f"--planner {name}={spec}"
        self.planner = planner

    def plan(self, request: PlanningRequest) -> Trajectory:
        try:
            plan = self.planner.plan(request)
        except UserError:
            raise
        except Exception as err:  # noqa: BLE001 - any failure in the user's code
            raise UserError(self.source, f"plan() failed at t={request.t:.2f} s: "
                                         f"{type(err).__name__}: {err}") from None
        problem = _plan_problem(plan)
        if problem:
            raise UserError(self.source, f"plan() at t={request.t:.2f} s returned {problem}")
        return plan


def _plan_problem(plan: Any) -> str | None:
    """What is wrong with a plan the engines cannot use (None = usable)."""
    if not isinstance(plan, Trajectory):
        return f"a {type(plan).__name__}, not a planner.types.Trajectory"
    arrays = {k: np.asarray(getattr(plan, k), float)
              for k in ("t", "s", "l", "x", "y", "yaw", "kappa", "v", "a", "jerk")}
    n = arrays["t"].shape
    bad = [k for k, arr in arrays.items() if arr.ndim != 1 or arr.shape != n]
    if bad or n[0] < 2:
        return f"arrays of different lengths or fewer than 2 points ({', '.join(bad) or 't'})"
    bad = [k for k in ("t", "s", "x", "y", "yaw", "v") if not np.all(np.isfinite(arrays[k]))]
    if bad:
        return f"non-finite values in {', '.join(bad)}"
    if np.any(np.diff(arrays["t"]) <= 0):
        return "times t that do not increase"
    return None


def make_planner(name: str, vehicle: Vehicle, options: ReplayOptions) -> Planner:
    """Build planner ``name``: a user's through its factory, a built-in through
    ``options.planner_factory`` (with ``options.cruise`` as its cruise policy when set)."""
    users = dict(options.user_planners)
    config = planner_config(name, options.config, tuple(users), planners=options.planners)
    if name in users:
        source = f"--planner {name}={users[name]}"
        try:
            planner = registry.load_factory(users[name], source)(name, vehicle, config)
        except UserError:
            raise
        except Exception as err:  # noqa: BLE001 - the user's factory failed
            raise UserError(source, f"building the planner failed: {type(err).__name__}: {err}") from None
        if not callable(getattr(planner, "plan", None)):
            raise UserError(source, f"the factory returned {type(planner).__name__!r}, which has no "
                                    f"plan(request) method")
        return _UserPlanner(name, users[name], planner)
    if options.cruise is not None:
        from planner.config import default_config, with_cruise
        base = config if config is not None else default_config(name)
        config = with_cruise(base, options.cruise)
    return _factory(options.planner_factory)(name, vehicle, config)


# ---------------------------------------------------------------------------------------------
# Engines

def run_planner(drive: Drive, vehicle: Vehicle, name: str, options: ReplayOptions, logged: DriverTrace,
                progress: Callable[[int, int, float], None] | None = None, plans: Any = None
                ) -> tuple[DriverTrace, Any, pl.DataFrame | None, float]:
    """Replay planner ``name``: (trace, plans, open-loop errors or None, engine wall seconds).
    ``plans``: where the engine keeps the plans (a list by default; `replay.sim.plan_spool.PlanSpool`
    keeps them on disk)."""
    from planner.piecewise_jerk import clear_solver_cache

    clear_solver_cache()  # same numbers whatever this process replayed before
    planner = make_planner(name, vehicle, options)
    t0 = time.perf_counter()
    if options.mode == "closed-loop":
        trace, plans = run_closed_loop(drive, planner, vehicle, name, hz=options.hz,
                                       logged_s_end=float(logged.s[-1]),
                                       keep_plans=options.keep_plans, progress=progress, plans=plans)
        errors = None
    else:
        trace, errors, plans = run_open_loop(drive, planner, vehicle, name, logged, hz=options.hz,
                                             keep_plans=options.keep_plans, progress=progress,
                                             plans=plans)
    # which QP backend made these numbers (run.json): the default changed in 0.2.0
    solver = getattr(getattr(planner, "config", None), "qp_solver", None)
    trace.qp_solver = solver if isinstance(solver, str) else None
    return trace, plans, errors, time.perf_counter() - t0


def _worker(signals: Any, conn: Any, counter: Any, payload: str, name: str, plans: Any = None) -> None:
    """Process entry: replay one planner, send the result (or the error) back. ``payload``: the
    file holding the pickled (drive, vehicle, options, logged trace) (`_write_payload`);
    ``plans``: the parent's `PlanSpool` (its file; sent back as a reference) or None for a list."""
    try:
        with open(payload, "rb") as f:
            drive, vehicle, options, logged = pickle.load(f)
        ticks, route = counter

        def prog(done: int, total: int, route_frac: float) -> None:
            ticks.value, route.value = done, route_frac
        out = run_planner(drive, vehicle, name, options, logged, prog, plans=plans)
        if isinstance(out[1], PlanSpool):
            out[1].close()
        conn.send(("ok", out))
    except BaseException as err:  # noqa: BLE001 - reported to the parent, which re-raises
        for payload in (err, RuntimeError(repr(err))):  # an unpicklable error as its repr
            try:
                conn.send(("error", payload))
                break
            except (OSError, EOFError):  # the parent is gone (interrupted): nothing to report to
                break
            except Exception:  # noqa: BLE001 - pickling failed: try the repr
                continue
    finally:
        conn.close()


class _WorkerSignals:
    """Passed first to each worker so that unpickling it, before the (large) drive, sets the
    worker's signals: Ctrl-C on a terminal reaches the whole process group, but only the parent
    acts on it (it terminates the workers); SIGTERM ends a worker quietly."""

    def __reduce__(self) -> tuple:
        return (_worker_signals, ())


def _worker_signals() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _write_payload(folder: str, drive: Drive, vehicle: Vehicle, options: ReplayOptions, logged: DriverTrace) -> str:
    """Pickle what every planner process needs into one file in ``folder``; returns its path.

    Through a file, not as process arguments: spawn writes a process's arguments into a pipe
    whose read end the parent itself still holds, so a child that dies before reading them
    (an import error, a script without the ``if __name__ == "__main__":`` guard) would block
    that write for ever once the drive outgrows the pipe buffer. A path is a few bytes; the
    drive is pickled once for all the planners instead of once per process."""
    path = os.path.join(folder, "replay-payload.pkl")
    with open(path, "wb") as f:
        pickle.dump((drive, vehicle, options, logged), f, protocol=pickle.HIGHEST_PROTOCOL)
    return path


def _parallel(drive: Drive, vehicle: Vehicle, options: ReplayOptions, logged: DriverTrace,
              progress: Progress, total: int, spools: dict[str, PlanSpool]) -> dict[str, tuple]:
    ctx = mp.get_context("spawn")
    procs, conns, counters = {}, {}, {}
    scratch = tempfile.TemporaryDirectory(prefix="ehmpp-replay-")
    try:
        payload = _write_payload(scratch.name, drive, vehicle, options, logged)
        for name in options.drivers:
            parent, child = ctx.Pipe(duplex=False)
            counter = (ctx.Value("i", 0, lock=False), ctx.Value("d", 0.0, lock=False))
            p = ctx.Process(target=_worker, args=(_WorkerSignals(), child, counter, payload, name, spools.get(name)),
                            daemon=True, name=f"ehmpp-{name}")
            procs[name], conns[name], counters[name] = p, parent, counter
            with signals_deferred():
                p.start()
            child.close()
        out: dict[str, tuple] = {}
        while len(out) < len(procs):
            for name, conn in conns.items():
                if name in out:
                    continue
                if conn.poll(0.1):
                    try:
                        status, result = conn.recv()
                    except EOFError:  # it died before it could report (e.g. while starting up)
                        procs[name].join(timeout=5)
                        raise RuntimeError(_died(name, procs[name].exitcode)) from None
                    if status == "error":
                        raise result
                    out[name] = result
                elif not procs[name].is_alive() and not conn.poll(0):
                    raise RuntimeError(_died(name, procs[name].exitcode))
            for name in procs:
                if name in out:
                    progress.update(name, total, total, 1.0)
                else:
                    progress.update(name, int(counters[name][0].value), total, float(counters[name][1].value))
        return out
    finally:
        for p in procs.values():
            if p.pid is None:  # a stop signal came before it started
                continue
            if p.is_alive():
                p.terminate()
            p.join(timeout=5)
        scratch.cleanup()


def _died(name: str, exitcode: int | None) -> str:
    """The error of a planner process that ended without a result."""
    return (f"planner worker {name!r} died (exit code {exitcode}); if this replay runs from a script, "
            "start it under `if __name__ == \"__main__\":` (planner processes are spawned and "
            "import the main module)")


def default_workers(n_planners: int) -> int:
    """One process per planner when the machine has at least that many cores, else 1."""
    return n_planners if n_planners > 1 and (os.cpu_count() or 1) >= n_planners else 1


def plan_spools(names: tuple[str, ...], options: ReplayOptions) -> dict[str, PlanSpool]:
    """One `PlanSpool` per planner in a new temporary folder (none with ``keep_plans="none"``):
    the plans of a replay stream to disk, so its memory does not grow with the log's length.
    The folder is removed when the last spool of it is garbage-collected (each spool keeps the
    `tempfile.TemporaryDirectory` alive as its ``owner``)."""
    if options.keep_plans == "none" or not names:
        return {}
    scratch = tempfile.TemporaryDirectory(prefix="ehmpp-plans-")
    return {n: PlanSpool(Path(scratch.name) / f"plans-{i}.pkl", owner=scratch) for i, n in enumerate(names)}


def replay_drive(drive: Drive, vehicle: Vehicle, options: ReplayOptions,
                 progress: Progress | Callable[[str, int, int], None] | None = None) -> ReplayResult:
    """Replay the planners of ``options`` and the logged ego through ``drive``. The plans
    (``result.plans``) are `PlanSpool` sequences on disk, read back one plan at a time (for the
    recording), so memory stays bounded however long the log (`plan_spools`)."""
    progress = as_progress(progress)
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    logged = logged_trace(drive)
    total = int(tick_times(drive, options.hz).size)
    names = options.drivers
    workers = options.workers if options.workers is not None else default_workers(len(names))
    spools = plan_spools(names, options)
    if workers > 1 and len(names) > 1:
        outs = _parallel(drive, vehicle, options, logged, progress, total, spools)
    else:
        outs = {}
        for name in names:
            cb = (lambda d, n, f, _name=name: progress.update(_name, d, n, f))
            outs[name] = run_planner(drive, vehicle, name, options, logged, cb, plans=spools.get(name))
    for name, spool in spools.items():
        spool.close()
        if isinstance(outs[name][1], PlanSpool):  # a worker's copy: keep the folder while it lives
            outs[name][1].owner = spool.owner
    timing["planners_s"] = time.perf_counter() - t0
    return assemble_result(drive, vehicle, options, logged, outs, timing)


def assemble_result(drive: Drive, vehicle: Vehicle, options: ReplayOptions, logged: DriverTrace,
                    outs: dict[str, tuple], timing: dict[str, float],
                    table_parts: dict[str, pl.DataFrame] | None = None) -> ReplayResult:
    """The `ReplayResult` of a replay from each planner's `run_planner` output (``outs``) and
    the logged trace: the results table, per driver completion, plans, open-loop errors.
    ``table_parts``: drivers' rows of the table made already (`build_table`'s ``parts``)."""
    names = options.drivers
    for n in names:
        # where a planner's wall time went: inside plan() vs the engine around it
        cyc = float(np.nansum(outs[n][0].timings.get("cycle_ms", np.zeros(0)))) / 1e3
        timing[f"{n}_loop_s"] = outs[n][3]
        timing[f"{n}_plan_calls_s"] = cyc
    traces = [outs[n][0] for n in names] + [logged]
    oracle_info = None
    if options.oracle:
        from replay.sim.oracle import oracle_driver
        t1 = time.perf_counter()
        matched = next(tr for tr in traces if tr.driver == options.oracle_match)
        oracle, oracle_info = oracle_driver(drive, vehicle, matched)
        if oracle is not None:
            traces.append(oracle)
        timing["oracle_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    table = build_table(traces, drive, vehicle, logged=logged, parts=table_parts)
    timing["table_s"] = time.perf_counter() - t1
    errors = [outs[n][2] for n in names if outs[n][2] is not None]
    drivers = {tr.driver: {"completed": tr.completed, "behind_m": tr.behind_m, "end_reason": tr.end_reason,
                           "ticks": len(tr), **({"qp_solver": tr.qp_solver} if tr.qp_solver else {})}
               for tr in traces}
    return ReplayResult(table=table, drivers=drivers, mode=options.mode, dt=1.0 / options.hz,
                        plans={n: outs[n][1] for n in names},
                        open_loop=pl.concat(errors) if errors else (
                            pl.DataFrame(schema=OPEN_LOOP_SCHEMA) if options.mode == "open-loop" else None),
                        timing_s=timing, oracle=oracle_info)


def run_info_for(drive: Drive, vehicle: Vehicle, options: ReplayOptions, result: ReplayResult) -> dict[str, Any]:
    """run.json: what was replayed and how, and per driver completed/behind_m."""
    t = drive.ego["t"]
    opts = asdict(options)
    opts.pop("planner_factory")
    opts.pop("workers")
    opts.pop("keep_plans")
    opts["planners"] = list(options.planners)
    users = opts.pop("user_planners")
    if users:  # only then: run.json (and the recording id) of a plain replay stay as they were
        opts["user_planners"] = {name: spec for name, spec in users}
    return {
        "log": str(drive.path), "log_name": drive.name,
        "vehicle": vehicle.to_dict(), "options": opts, "mode": options.mode,
        "route_length_m": drive.route.length_m, "dt": result.dt,
        "window_s": [float(t[0]), float(t[-1])] if len(t) else None,
        "drivers": result.drivers, "inferred": list(drive.inferred),
        "data": coverage(t.to_numpy(), (options.start_s, options.end_s), drive.metadata.get("recovered")),
        **({"oracle": result.oracle} if result.oracle is not None else {}),
    }


def read_log(log: str | Path, options: ReplayOptions) -> Drive:
    """Read ``log`` in the window of ``options`` (`UserError` when too little is left)."""
    from replay.logs.reader import read_drive

    drive = read_drive(log, start_s=options.start_s, end_s=options.end_s, mapping=options.mapping,
                       recover=options.recover)
    if drive.ego.height < 2:
        raise UserError(log, "the ego track has fewer than 2 samples in the chosen window")
    return drive


def finish_run(drive: Drive, vehicle: Vehicle, options: ReplayOptions, result: ReplayResult,
               timing: dict[str, float]) -> RunOutput:
    """run.json and the metrics of a replayed drive, as a `RunOutput` (nothing written)."""
    from metrics.summary import compute_metrics

    timing.update(result.timing_s)
    run_info = run_info_for(drive, vehicle, options, result)
    t1 = time.perf_counter()
    metrics = compute_metrics(result.table, run_info, vehicle, open_loop=result.open_loop)
    timing["metrics_s"] = time.perf_counter() - t1
    return RunOutput(drive=drive, vehicle=vehicle, result=result, run_info=run_info,
                     metrics=metrics, timing_s=timing)


def run_replay(log: str | Path, options: ReplayOptions,
               progress: Progress | Callable[[str, int, int], None] | None = None) -> RunOutput:
    """Read ``log``, replay it and compute the metrics (nothing written)."""
    progress = as_progress(progress)
    options.validate()
    vehicle = load_vehicle(options.vehicle)
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    progress.stage(f"reading {Path(log).name}")
    drive = read_log(log, options)
    timing["read_s"] = time.perf_counter() - t0
    result = replay_drive(drive, vehicle, options, progress)
    progress.stage("computing metrics")
    return finish_run(drive, vehicle, options, result, timing)


# ---------------------------------------------------------------------------------------------
# Outputs

def output_dir(out_root: str | Path, drive_or_log: Drive | str | Path) -> Path:
    """DIR/<log name>/."""
    name = drive_or_log.name if isinstance(drive_or_log, Drive) else Path(drive_or_log).stem
    return Path(out_root) / name


def sweep_sentence(folder: Path, run_info: dict[str, Any]) -> str | None:
    """The time-matched headline of ``folder/sweep/sweep.json`` when that sweep was run on the same
    log, window, vehicle and config as ``run_info`` (else None)."""
    from metrics.sweep_summary import matches_run, read_sweep, time_matched_sentence

    sweep = read_sweep(folder)
    return time_matched_sentence(sweep) if sweep is not None and matches_run(sweep, run_info) else None


def _write_rrd(path: Path, run: "RunOutput") -> None:
    """The Rerun recording of ``run`` at ``path`` (id stable for the same log and options)."""
    from replay.sim.recording import recording_id_for, write_recording

    write_recording(path, run.drive, run.result.table, run.result.plans, run.metrics,
                    recording_id=recording_id_for(run.drive.path, run.run_info["options"]),
                    ego_size=(run.vehicle.length_m, run.vehicle.width_m),
                    regen_band=(run.vehicle.regen_min_decel_mps2, run.vehicle.regen_max_decel_mps2))


def _figures_and_recording(run: RunOutput, tmp: Path, rrd: bool, progress: Progress,
                           figure_writer: Any = None) -> None:
    """The figures, report.md and (with ``rrd``) replay.rrd of ``run`` in the folder ``tmp``
    (results.parquet written already). With a ``figure_writer`` the figures are drawn there
    while the recording is written here; should that process fail or be gone, they are drawn
    here after all (a bug in them then fails here too)."""
    from jobs.figure_writer import FigureWriterError

    def draw_here() -> None:
        # imported here: with a figure writer this process never needs matplotlib (~0.8 s)
        from metrics.figures import write_figures
        from metrics.report import render

        t1 = time.perf_counter()
        figs = write_figures(run.result.table, run.metrics, run.vehicle, run.run_info, tmp)
        (tmp / "report.md").write_text(render(run.metrics, run.run_info, figs, "md",
                                              sweep_sentence=run.sweep_sentence))
        run.timing_s["report_figures_s"] = time.perf_counter() - t1

    progress.stage("writing figures and report.md")
    aside = figure_writer is not None
    if aside:  # drawn there from the same table (read back), metrics and run
        try:
            figure_writer.submit(tmp, tmp / "results.parquet", run.metrics, run.vehicle, run.run_info,
                                 run.sweep_sentence)
        except FigureWriterError:
            aside = False
    if not aside:
        draw_here()
    if rrd:
        release_memory()  # the figures' garbage, before the recording's peak
        t1 = time.perf_counter()
        progress.stage("writing replay.rrd")
        try:
            _write_rrd(tmp / "replay.rrd", run)
        except BaseException:
            if aside:
                figure_writer.close()  # stopped before the temp folder goes: nothing left in it
            raise
        run.timing_s["recording_s"] = time.perf_counter() - t1
    if aside:
        t1 = time.perf_counter()
        try:
            run.timing_s["report_figures_s"] = figure_writer.wait()
            run.timing_s["report_figures_wait_s"] = time.perf_counter() - t1  # beyond the recording
        except FigureWriterError:
            figure_writer.close()
            draw_here()


def write_outputs(run: RunOutput, target: Path, *, force: bool = False, rrd: bool = True,
                  rrd_path: Path | None = None,
                  progress: Progress | Callable[[str, int, int], None] | None = None,
                  figure_writer: Any = None) -> Path:
    """Write one run's folder atomically (temp dir, then rename); each stage is reported to
    ``progress``. ``figure_writer``: a started `jobs.figure_writer.FigureWriter`, which then
    draws the figures and report.md in its own process while this one writes the recording."""
    from jobs.output_check import KEPT_SUBFOLDERS, check_target

    progress = as_progress(progress)
    check_target(target, force)
    t0 = time.perf_counter()
    run.sweep_sentence = sweep_sentence(target, run.run_info)
    with atomic_directory(target, force=True) as tmp:
        os.chmod(tmp, shared_mode(0o777))  # mkdtemp makes it private; outputs are for sharing
        progress.stage("writing results.parquet and run.json")
        run.result.table.write_parquet(tmp / "results.parquet")
        if run.result.open_loop is not None:
            run.result.open_loop.write_parquet(tmp / "open_loop.parquet")
        info = dict(run.run_info)
        info["timing_s"] = {k: round(v, 4) for k, v in run.timing_s.items()}
        (tmp / "run.json").write_text(json.dumps(info, indent=2, allow_nan=False) + "\n")
        _figures_and_recording(run, tmp, rrd and rrd_path is None, progress, figure_writer)
        for f in tmp.iterdir():  # temp files are private (mkstemp); outputs are for sharing
            os.chmod(f, shared_mode(0o666))
        run.timing_s["write_s"] = time.perf_counter() - t0
        m = dict(run.metrics)
        m["health"] = {**m.get("health", {}), "wall_s": {k: round(v, 4) for k, v in run.timing_s.items()}}
        (tmp / "metrics.json").write_text(json.dumps(m, indent=2, allow_nan=False) + "\n")
        for keep in KEPT_SUBFOLDERS:  # another command's outputs in this folder survive the replay
            if (target / keep).is_dir():
                shutil.copytree(target / keep, tmp / keep)
    if rrd and rrd_path is not None:
        from replay.atomic import atomic_path
        progress.stage(f"writing {rrd_path}")
        with atomic_path(rrd_path) as p:
            _write_rrd(p, run)
        os.chmod(rrd_path, shared_mode(0o666))
    run.out_dir = target
    run.metrics = m
    return target


def load_saved(folder: str | Path) -> tuple[pl.DataFrame, dict[str, Any], pl.DataFrame | None]:
    """(results table, run.json, open-loop errors or None) of a saved run folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(folder, "not a folder (give the output folder of a replay)")
    res, info = folder / "results.parquet", folder / "run.json"
    for p in (res, info):
        if not p.is_file():
            raise UserError(folder, f"missing {p.name}: not the output folder of 'ehmpp replay'")
    try:
        table = pl.read_parquet(res)
    except Exception as err:  # corrupt file: one line, no traceback
        raise UserError(res, f"cannot read saved results: {str(err).splitlines()[0] if str(err) else type(err).__name__}") from None
    try:
        run_info = json.loads(info.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise UserError(info, f"cannot read the run's description: {err}") from None
    ol = folder / "open_loop.parquet"
    return table, run_info, pl.read_parquet(ol) if ol.is_file() else None


def vehicle_from_run(run_info: dict[str, Any]) -> Vehicle:
    """The `Vehicle` recorded in run.json."""
    v = run_info.get("vehicle")
    if isinstance(v, dict):
        return Vehicle(**v)
    return load_vehicle(v)


def rebuild_report(folder: str | Path, fmt: str = "md") -> Path:
    """Recompute the metrics from saved results and write report.<fmt> (and the figures)."""
    from metrics.summary import compute_metrics
    from metrics.figures import write_figures
    from metrics.report import render

    if fmt not in ("md", "json", "html"):
        raise UserError("--format", f"unknown report format {fmt!r}; choose md, json or html")
    from jobs.output_check import probe_writable

    folder = Path(folder)
    table, run_info, ol = load_saved(folder)
    probe_writable(folder, "replay output folder (the report is written into it)")
    vehicle = vehicle_from_run(run_info)
    metrics = compute_metrics(table, run_info, vehicle, open_loop=ol)
    figs = write_figures(table, metrics, vehicle, run_info, folder, atomic=True)
    target = folder / f"report.{fmt}"
    write_text_atomic(target, render(metrics, run_info, figs, fmt, base=folder,
                                     sweep_sentence=sweep_sentence(folder, run_info)))
    os.chmod(target, shared_mode(0o666))
    return target
