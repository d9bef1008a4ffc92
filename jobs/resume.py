"""Resumable batches: what a log's results depend on, hashed, and whether a folder holds them.

``run.json`` of every replay records ``hashes``: ``log_sha256`` (the log file's bytes) and
``options_sha256`` (every option that changes the results: mode, planners, the vehicle's
parameters, the planner config file's content, window, rate, topic mapping, adapter settings,
recover, the planner factory and ehmpp's version). A folder is *up to date* when it is complete
(written by `replay.atomic.atomic_directory`, so it exists only whole, and holds every output
the request needs) and its run.json carries the same two hashes.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, is_dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from planner.errors import UserError
from jobs.output_check import holds_only_kept

REQUIRED = ("run.json", "metrics.json", "results.parquet", "report.md")
RECORDING = "replay.rrd"
_CHUNK = 1 << 20


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex); `UserError` when it cannot be read."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
    except FileNotFoundError:
        raise UserError(path, "log not found") from None
    except IsADirectoryError:
        raise UserError(path, "is a folder, not a log") from None
    except OSError as err:
        raise UserError(path, f"cannot read: {err.strerror or err}") from None
    return h.hexdigest()


def _plain(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return _plain(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _version() -> str:
    try:
        return metadata.version("ehmpp")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def options_sha256(options: Any, vehicle: Any, settings: Any = None) -> str:
    """SHA-256 of what the results depend on besides the log (see the module docstring).
    ``options``: a `ReplayOptions`; ``vehicle``: the resolved `Vehicle`; ``settings``: the
    adapters' settings in force (`replay.adapters.mapping.AdapterSettings`)."""
    opts = _plain(options)
    for k in ("workers", "keep_plans"):  # how, not what: no effect on the results
        opts.pop(k, None)
    if opts.get("config"):
        opts["config"] = {"name": Path(opts["config"]).name, "sha256": file_sha256(opts["config"])}
    users = opts.pop("user_planners", None)
    if users:  # a user's planner: its spec and its source file's content (None if not found)
        from planner.registry import source_file

        opts["user_planners"] = {name: {"spec": spec, "sha256": file_sha256(src) if (src := source_file(spec)) else None}
                                 for name, spec in users}
    key = {"options": opts, "vehicle": _plain(vehicle.to_dict()), "settings": _plain(settings),
           "ehmpp": _version()}
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()


@dataclass(frozen=True)
class Hashes:
    """The two hashes recorded in run.json."""

    log_sha256: str
    options_sha256: str

    def to_dict(self) -> dict[str, str]:
        """As written in run.json."""
        return {"log_sha256": self.log_sha256, "options_sha256": self.options_sha256}


def folder_state(folder: str | Path, hashes: Hashes, *, rrd: bool) -> tuple[str, str]:
    """(state, why) of output folder ``folder`` for a run with ``hashes``: ``missing`` (no
    folder), ``up_to_date``, ``stale`` (an earlier replay of another log content or other
    options, or one missing an output this run asks for) or ``foreign`` (not a replay's folder)."""
    folder = Path(folder)
    if not folder.exists():
        return "missing", "no output folder"
    if holds_only_kept(folder):  # e.g. only an `ehmpp sweep` result: no replay outputs yet
        return "missing", "no replay outputs in the folder"
    info_path = folder / "run.json"
    if not folder.is_dir() or not info_path.is_file():
        return "foreign", "not the output folder of 'ehmpp replay'"
    try:
        info = json.loads(info_path.read_text())
    except (OSError, ValueError):
        return "foreign", "run.json is unreadable"
    old = info.get("hashes") if isinstance(info, dict) else None
    if not isinstance(old, dict):
        return "stale", "written without content hashes (an older ehmpp)"
    if old.get("log_sha256") != hashes.log_sha256:
        return "stale", "the log's content changed"
    if old.get("options_sha256") != hashes.options_sha256:
        return "stale", "the options changed"
    missing = [f for f in REQUIRED + ((RECORDING,) if rrd else ()) if not (folder / f).is_file()]
    if missing:
        return "stale", f"missing {', '.join(missing)}"
    return "up_to_date", "up to date"
