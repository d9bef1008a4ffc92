"""The fleet summary files of a batch: ``summary.json``, ``summary.md``, ``summary.parquet``
(one row per log, failed logs included with their error) and ``fig_fleet_savings.png``, each
written atomically into the output root. A log whose folder holds a cruise-speed sweep of the
same log, window, vehicle and config (``OUT/<log>/sweep/sweep.json``) brings its time-matched
saving into the summary and, with ``--oracle``, its gap closed at equal trip time where the
replay's is not time-matched (`metrics.fleet.spat_fields`). `refresh_fleet_summary` rewrites an
existing summary from the folders (after ``ehmpp sweep`` into a replayed fleet's ``--out``)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import polars as pl

from jobs.tasks import LogOutcome
from metrics.fleet import fleet_summary, log_row
from metrics.fleet_report import fleet_markdown
from metrics.sweep_summary import matches_run, read_sweep
from replay.atomic import atomic_path, shared_mode, write_text_atomic


def summary_table(summary: dict[str, Any], outcomes: Sequence[LogOutcome]) -> pl.DataFrame:
    """summary.parquet: the per-log rows plus ``status`` and ``error``, in input order."""
    rows = {r["log"]: r for r in summary["logs"]}
    keys = list(summary["logs"][0]) if summary["logs"] else ["log", "log_path"]
    out = []
    for o in outcomes:
        row = dict(rows.get(o.name) or {k: None for k in keys})
        row.update(log=o.name, log_path=row.get("log_path") or o.log, status=o.status, error=o.error)
        out.append(row)
    return pl.DataFrame(out, infer_schema_length=None)


def matching_sweep(folder: str | Path | None) -> dict[str, Any] | None:
    """sweep.json of ``folder/sweep/`` when it was run on the same log, window, vehicle and
    config as the replay in ``folder`` (its run.json), else None."""
    if folder is None:
        return None
    folder = Path(folder)
    sweep = read_sweep(folder)
    try:
        run_info = json.loads((folder / "run.json").read_text())
    except (OSError, ValueError):
        return None
    return sweep if sweep is not None and matches_run(sweep, run_info) else None


def write_fleet_summary(out_root: str | Path, outcomes: Sequence[LogOutcome], *,
                        wall_s: float | None = None) -> tuple[Path, dict[str, Any]]:
    """Write the summary files into ``out_root``; returns (path of summary.md, summary.json)."""
    from metrics.fleet_figure import FIGURE, shown, write_fleet_figure  # matplotlib: only now

    out_root = Path(out_root)
    rows = [log_row(o.name, o.metrics, matching_sweep(o.out_dir)) for o in outcomes if o.metrics is not None]
    failed = [{"log": o.name, "path": o.log, "error": o.error or "failed"}
              for o in outcomes if o.status == "failed"]
    summ = fleet_summary(rows, failed)
    summ["status"] = {o.name: o.status for o in outcomes}
    if wall_s is not None:
        summ["wall_s"] = round(wall_s, 3)
    figure = None
    if shown(summ):
        with atomic_path(out_root / FIGURE) as tmp:
            write_fleet_figure(summ, tmp)
        figure = FIGURE
    else:
        (out_root / FIGURE).unlink(missing_ok=True)
    with atomic_path(out_root / "summary.parquet") as tmp:
        summary_table(summ, outcomes).write_parquet(tmp)
    write_text_atomic(out_root / "summary.json", json.dumps(summ, indent=2, allow_nan=False) + "\n")
    md = out_root / "summary.md"
    write_text_atomic(md, fleet_markdown(summ, figure))
    for name in ("summary.json", "summary.md", "summary.parquet") + ((FIGURE,) if figure else ()):
        os.chmod(out_root / name, shared_mode(0o666))
    return md, summ


def refresh_fleet_summary(out_root: str | Path) -> Path | None:
    """Rewrite the fleet summary of ``out_root`` from its logs' folders as they are now (e.g.
    after `ehmpp sweep` added sweeps to a replayed fleet): the logs of the existing
    summary.json, in its order, each from its metrics.json (and matching sweep). None, and
    nothing written, when ``out_root`` has no fleet summary."""
    out_root = Path(out_root)
    try:
        old = json.loads((out_root / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    paths = {r["log"]: r.get("log_path") for r in old.get("logs", [])}
    errors = {f["log"]: f for f in old.get("failed", [])}
    outcomes = []
    for name, status in (old.get("status") or {}).items():
        folder = out_root / name
        try:
            metrics = json.loads((folder / "metrics.json").read_text()) if status != "failed" else None
        except (OSError, ValueError):
            metrics = None
        if metrics is None:
            f = errors.get(name) or {}
            outcomes.append(LogOutcome(f.get("path") or paths.get(name) or name, name, "failed",
                                       error=f.get("error") or "no metrics.json in its folder"))
        else:
            outcomes.append(LogOutcome(paths.get(name) or metrics.get("log") or name, name, status,
                                       metrics=metrics, out_dir=str(folder)))
    if not outcomes:
        return None
    md, _ = write_fleet_summary(out_root, outcomes, wall_s=old.get("wall_s"))
    return md
