"""Benchmark: peak memory of replaying a 3-hour log (goal <= 600 MB), end to end.

    python benchmarks/bench_memory.py [--hours 3] [--jobs 1] [--no-rrd] [--keep DIR]

Builds the log with `ehmpp convert` from the bundled drive cycles laid end to end (UDDS, HWFET,
US06, WLTC, repeated until ``--hours``), then runs `ehmpp replay` on it as a subprocess and
samples the resident memory of its whole process tree (the CLI and its workers) every 0.2 s.
Prints the peak of the tree's summed PSS (its memory: pages shared by the fork server and the
workers forked from it are divided among them) and of its summed RSS (which counts them once per
process), the largest single process, the wall time, the
ticks replayed and the load average, and the peak per stage: planning (until the first
finishing stage), then each stage the CLI announces on stdout (assembling the table, metrics,
results.parquet, figures and report, the recording), timed by when its line arrived.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CYCLES = ("udds", "hwfet", "us06", "wltc_class3b")


def build_trace(path: Path, hours: float) -> float:
    """Drive cycles end to end (1 Hz, each starting where the last ended) until ``hours``; the
    CSV's duration in seconds."""
    t_all, v_all, t0 = [], [], 0.0
    while t0 < hours * 3600:
        for name in CYCLES:
            d = np.loadtxt(ROOT / "data" / "drive_cycles" / f"{name}.csv", delimiter=",", skiprows=1)
            t_all.append(d[1:, 0] + t0 if t_all else d[:, 0] + t0)
            v_all.append(d[1:, 1] if len(t_all) > 1 else d[:, 1])
            t0 = float(t_all[-1][-1])
            if t0 >= hours * 3600:
                break
    t, v = np.concatenate(t_all), np.concatenate(v_all)
    np.savetxt(path, np.column_stack([t, v]), delimiter=",", header="time_s,speed_mps", comments="", fmt="%.4f")
    return float(t[-1])


def tree_rss(pid: int) -> tuple[int, int, int]:
    """(summed RSS, largest RSS, summed PSS) in bytes of ``pid`` and all its descendants (Linux
    /proc). Summed RSS counts a page shared by several processes once per process: the planner
    workers forked from the local pool's fork server share its pages (the planners, numba,
    LLVM), so the tree's PSS (each shared page divided among its sharers) is its memory."""
    todo, seen, total, largest, pss_total = [pid], set(), 0, 0, 0
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        try:
            with open(f"/proc/{p}/status") as f:
                rss = next((int(ln.split()[1]) * 1024 for ln in f if ln.startswith("VmRSS:")), 0)
            with open(f"/proc/{p}/smaps_rollup") as f:
                pss = next((int(ln.split()[1]) * 1024 for ln in f if ln.startswith("Pss:")), 0)
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as f:
                    todo += [int(c) for c in f.read().split()]
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        total += rss
        largest = max(largest, rss)
        pss_total += pss
    return total, largest, pss_total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=3.0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--no-rrd", action="store_true")
    ap.add_argument("--keep", type=Path, default=None)
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="ehmpp-bench-mem-"))
    work.mkdir(parents=True, exist_ok=True)
    csv, log = work / "cycles.csv", work / "long_drive.mcap"
    dur = build_trace(csv, args.hours)
    if not log.exists():
        r = subprocess.run([sys.executable, "-m", "ehmpp_cli", "convert", str(csv), str(log)],
                           capture_output=True, text=True)
        if r.returncode:
            raise SystemExit(r.stderr)
        print(r.stdout.strip().splitlines()[0])
    print(f"log: {log} ({dur / 3600:.2f} h, {log.stat().st_size / 1e6:.1f} MB); load before {os.getloadavg()}",
          flush=True)
    out = work / "out"
    cmd = [sys.executable, "-m", "ehmpp_cli", "replay", str(log), "--out", str(out), "--force",
           "--jobs", str(args.jobs)] + (["--no-rrd"] if args.no_rrd else [])
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stage = ["planning"]  # the stage the samples are in: the last one the CLI announced
    errs: list[str] = []
    threading.Thread(target=lambda: errs.extend(proc.stderr), daemon=True).start()

    def follow() -> None:
        for line in proc.stdout:
            if line.startswith(f"{log.stem}: "):  # "NAME: <stage> (N s)", one per finishing stage
                stage[0] = line.split(": ", 1)[1].rsplit(" (", 1)[0].strip()
    reader = threading.Thread(target=follow, daemon=True)
    reader.start()
    peak_sum = peak_one = peak_pss = 0
    samples = []
    by_stage: dict[str, tuple[int, int, int]] = {}
    while proc.poll() is None:
        s, one, pss = tree_rss(proc.pid)
        peak_sum, peak_one, peak_pss = max(peak_sum, s), max(peak_one, one), max(peak_pss, pss)
        samples.append((time.perf_counter() - t0, s))
        old = by_stage.get(stage[0], (0, 0, 0))
        by_stage[stage[0]] = (max(old[0], s), max(old[1], one), max(old[2], pss))
        time.sleep(0.2)
    proc.wait()
    reader.join(timeout=5)
    err = "".join(errs)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(err[-3000:])
    info = json.loads((out / log.stem / "run.json").read_text())
    ticks = {d: v["ticks"] for d, v in info["drivers"].items()}
    mid = [s for t, s in samples if t > wall * 0.25]
    tm = json.loads((out / log.stem / "metrics.json").read_text()).get("health", {}).get("wall_s") or info.get("timing_s", {})
    print(f"replay ({' '.join(cmd[3:])}): wall {wall:.0f} s, ticks {ticks}")
    print(f"stages (s): " + ", ".join(f"{k} {float(v):.1f}" for k, v in tm.items()))
    print(f"peak PSS of the process tree: {peak_pss / 2**20:.0f} MiB; goal <= 600 MB ({600e6 / 2**20:.0f} MiB)")
    print(f"peak summed RSS of the process tree: {peak_sum / 2**20:.0f} MiB (largest process {peak_one / 2**20:.0f} "
          f"MiB; shared pages counted once per process); "
          f"median after the first quarter {np.median(mid) / 2**20 if mid else float('nan'):.0f} MiB")
    print("peak per stage (tree PSS / tree RSS / largest process RSS, MiB): " + "; ".join(
        f"{k} {c / 2**20:.0f} / {a / 2**20:.0f} / {b / 2**20:.0f}" for k, (a, b, c) in by_stage.items()))
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
