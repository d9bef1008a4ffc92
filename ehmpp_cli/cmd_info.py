"""`ehmpp info LOG`: what a drive log holds (format, duration, distance, topics, ego statistics,
obstacles, signals, route, metadata, what was inferred), as text or one JSON object."""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from ehmpp_cli.short_text import clip, summarise, summarise_mapping
from ehmpp_cli.log_options import (EgoTopic, MappingFile, NoInferStops, ObstaclesTopic, Recover, RouteTopic,
                                   SignalsTopic, SpeedLimit, log_setup)

if TYPE_CHECKING:  # numpy, polars and the reader are imported when `info` runs, not with the CLI
    import numpy as np
    import polars as pl

    from replay.logs.reader import DriveRead


def _stats(x: np.ndarray) -> dict[str, float | None]:
    import numpy as np

    x = x[np.isfinite(x)]
    if not len(x):
        return {"mean": None, "min": None, "max": None}
    return {"mean": float(x.mean()), "min": float(x.min()), "max": float(x.max())}


def _red_phases(signals: pl.DataFrame) -> int:
    """Number of times a signal turns red (entering red from another state or from absence)."""
    n = 0
    for _, grp in signals.sort("t", maintain_order=True).group_by("id", maintain_order=True):
        states = grp["state"].to_list()
        n += sum(1 for i, st in enumerate(states) if st == "red" and (i == 0 or states[i - 1] != "red"))
    return n


def drive_info(read: DriveRead, path: Path) -> dict[str, Any]:
    """The facts ``ehmpp info`` reports, as a JSON-ready dict."""
    import numpy as np

    from replay.logs import format as lf

    d = read.drive
    ego = d.ego
    t = ego["t"].to_numpy()
    v = ego["v"].to_numpy()
    a = ego["a"].to_numpy()
    a_source = "logged"
    if len(a) and np.isnan(a).all():
        a = np.gradient(v, t) if len(t) >= 2 else np.full_like(v, np.nan)
        a_source = "derived from speed"
    ok = np.isfinite(v)
    v_int = float(np.trapezoid(v[ok], t[ok])) if ok.sum() >= 2 else 0.0
    path_len = float(np.hypot(np.diff(ego["x"].to_numpy()), np.diff(ego["y"].to_numpy())).sum())
    log_span = (read.end_ns - read.start_ns) / 1e9
    roles = {topic: role for role, topic in read.topics.items()}
    topics = []
    for st in read.topic_stats.values():
        if st.first_ns is not None and st.last_ns is not None and st.last_ns > st.first_ns:
            rate = (st.count - 1) / ((st.last_ns - st.first_ns) / 1e9)
        elif st.count > 1 and log_span > 0:
            rate = (st.count - 1) / log_span
        else:
            rate = None
        topics.append({"topic": st.topic, "schema": st.schema_name, "encoding": st.message_encoding,
                       "messages": st.count, "rate_hz": rate, "role": roles.get(st.topic)})
    r = d.route
    meta = dict(d.metadata)
    version = meta.get("version") if meta.get("format") == lf.FORMAT_NAME else None
    return {
        "file": str(path),
        "size_bytes": path.stat().st_size,
        "format": lf.FORMAT_NAME if version else None,
        "format_version": version,
        "start_time": datetime.fromtimestamp(d.start_time_ns / 1e9, tz=timezone.utc).isoformat().replace("+00:00", "Z"),
        "start_time_ns": d.start_time_ns,
        "duration_s": d.duration_s,
        "distance_m": {"speed_integral": v_int, "path_length": path_len},
        "topics": topics,
        "ego": {"samples": ego.height, "rate_hz": (ego.height - 1) / d.duration_s if d.duration_s > 0 else None,
                "speed_mps": _stats(v), "accel_mps2": {**_stats(a), "source": a_source}},
        "obstacles": {"snapshots": int(len(d.obstacle_times)), "distinct_ids": d.obstacles["id"].n_unique(),
                      "by_kind": {k: int(n) for k, n in d.obstacles.unique("id").group_by("kind")
                                  .len().sort("kind").iter_rows()}},
        "signals": {"snapshots": int(len(d.signal_times)), "distinct_ids": d.signals["id"].n_unique(),
                    "red_phases": _red_phases(d.signals)},
        "route": {"length_m": r.length_m, "points": int(len(r.centerline)), "lane_width_m": r.lane_width_m,
                  "lanes_left": r.lanes_left, "lanes_right": r.lanes_right,
                  "speed_limit_kmh": {"min": float(r.speed_limit_mps.min() * 3.6),
                                      "max": float(r.speed_limit_mps.max() * 3.6),
                                      "segments": int(len(r.speed_limit_mps))},
                  "grade": {"min": float(r.grade.min()), "max": float(r.grade.max())}},
        "metadata": meta,
        "variant": variant_info(meta),
        "inferred": list(d.inferred),
        "recovered": read.recovered,
    }


def variant_info(meta: dict[str, Any]) -> dict[str, Any] | None:
    """What a scenario variant (`ehmpp make-logs --variants`) varied, from its metadata."""
    if "variant_of" not in meta:
        return None
    try:
        details = json.loads(meta.get("variant_details") or "{}")
    except ValueError:
        details = None
    return {"of": meta["variant_of"], "seed": meta.get("variant_seed"), "index": meta.get("variant_index"),
            "varied": meta.get("varied"), "details": details}


def _fmt(x: float | None, spec: str = ".2f") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        width = "".join(ch for ch in spec.split(".")[0] if ch.isdigit())
        return "-".rjust(int(width) if width else 1)
    return format(x, spec)


def _text(info: dict[str, Any]) -> str:
    sp, ac = info["ego"]["speed_mps"], info["ego"]["accel_mps2"]
    rt = info["route"]
    fmt = f"{info['format']} version {info['format_version']}" if info["format"] else "not format v1 (read through adapters)"
    lines = [
        f"{info['file']}  ({info['size_bytes'] / 1e6:.2f} MB)",
        f"  format      {fmt}",
        f"  start       {info['start_time']}",
        f"  duration    {info['duration_s']:.1f} s",
        f"  distance    {info['distance_m']['speed_integral'] / 1000:.3f} km (integral of speed), "
        f"{info['distance_m']['path_length'] / 1000:.3f} km (ego path)",
        f"  ego         {info['ego']['samples']} samples at {_fmt(info['ego']['rate_hz'], '.1f')} Hz",
        f"    speed     mean {_fmt(sp['mean'])}  min {_fmt(sp['min'])}  max {_fmt(sp['max'])} m/s",
        f"    accel     mean {_fmt(ac['mean'])}  min {_fmt(ac['min'])}  max {_fmt(ac['max'])} m/s^2 ({ac['source']})",
        f"  obstacles   {info['obstacles']['distinct_ids']} distinct ids in {info['obstacles']['snapshots']} snapshots"
        + (" (" + ", ".join(f"{k}: {n}" for k, n in info["obstacles"]["by_kind"].items()) + ")"
           if info["obstacles"]["by_kind"] else ""),
        f"  signals     {info['signals']['distinct_ids']} distinct ids, {info['signals']['red_phases']} red phases, "
        f"{info['signals']['snapshots']} snapshots",
        f"  route       {rt['length_m'] / 1000:.3f} km, {rt['points']} points, lane {rt['lane_width_m']:g} m "
        f"+{rt['lanes_left']} left +{rt['lanes_right']} right, limits {rt['speed_limit_kmh']['min']:.0f}-"
        f"{rt['speed_limit_kmh']['max']:.0f} km/h ({rt['speed_limit_kmh']['segments']} segments), "
        f"grade {rt['grade']['min'] * 100:+.1f}..{rt['grade']['max'] * 100:+.1f} %",
        "  topics",
    ]
    width = max([len(t["topic"]) for t in info["topics"]] + [5])
    swidth = max([len(t["schema"]) for t in info["topics"]] + [6])
    for tp in info["topics"]:
        role = f"  [{tp['role']}]" if tp["role"] else ""
        lines.append(f"    {tp['topic']:<{width}}  {tp['schema']:<{swidth}}  {tp['messages']:>7} msgs  "
                     f"{_fmt(tp['rate_hz'], '7.2f')} Hz{role}")
    meta = {k: v for k, v in info["metadata"].items()
            if k not in ("format", "version", "recovered", "varied", "variant_details") and not k.startswith("variant_")}
    more = "; --json lists them all"
    lines.append("  metadata    " + (summarise_mapping(meta, more=more) if meta else "(none)"))
    var = info.get("variant")
    if var:
        lines.append(f"  variant     #{var['index']} of {var['of']} (seed {var['seed']}): {var['varied']}")
    lines.append("  inferred    " + (summarise(info["inferred"], more=more) if info["inferred"] else "nothing"))
    if info["recovered"]:
        lines.append(f"  recovered   {clip(str(info['recovered']), 200)}")
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    """Add the `info` command to `app`."""

    @app.command("info")
    def _cmd(
        log: Path = typer.Argument(..., metavar="LOG", help="Drive log (.mcap)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of text."),
        recover: Recover = False,
        mapping: MappingFile = None,
        ego_topic: EgoTopic = None,
        obstacles_topic: ObstaclesTopic = None,
        route_topic: RouteTopic = None,
        signals_topic: SignalsTopic = None,
        speed_limit: SpeedLimit = None,
        no_infer_stops: NoInferStops = False,
    ) -> None:
        """Summarise a drive log: format version, duration, distance, topics with counts and
        rates, ego speed and acceleration, obstacles, signals, route, metadata, inferred items.

        Example: ehmpp info sample_logs/urban_udds.mcap --json
        """
        from replay.logs.adapters.mapping import read_with

        setup = log_setup(mapping, ego_topic, obstacles_topic, route_topic, signals_topic,
                          speed_limit, no_infer_stops)
        read = read_with(log, setup, details=True, recover=recover)
        info = drive_info(read, log)
        typer.echo(json.dumps(info, indent=2) if as_json else _text(info))
