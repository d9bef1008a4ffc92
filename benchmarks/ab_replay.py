"""A/B benchmark of `ehmpp replay LOG` in two checkouts of this repository, run alternately (A B,
B A, A B, ...) so that both see the same drift of a shared machine; prints every run's wall
and its metrics.json stages, then per checkout the median, min and max wall.

    git worktree add ../ehmpp-old <revision>
    python benchmarks/ab_replay.py ../ehmpp-old . [LOG] [--rounds 3] [--end S] [--no-rrd]

Each run is the command as a user runs it: the ``ehmpp`` console script (a copy of what pip
writes, so that its spawned workers start as a user's do) with the checkout's code first on
PYTHONPATH, into a fresh temporary output folder. The first run after a checkout's kernels
changed compiles them (about a minute): run once before timing, or discard that round.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# What pip writes for ``ehmpp = "ehmpp_cli.main:run"`` (pyproject.toml's [project.scripts]).
CONSOLE_SCRIPT = """import re
import sys
from ehmpp_cli.main import run
if __name__ == '__main__':
    sys.argv[0] = re.sub(r'(-script\\.pyw|\\.exe)?$', '', sys.argv[0])
    sys.exit(run())
"""


def run_once(code: Path, script: Path, log: Path, end: float | None, rrd: bool) -> tuple[float, dict[str, float]]:
    """Wall seconds of one ``ehmpp replay`` in checkout ``code``, and its metrics.json stages."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(code), os.environ.get("PYTHONPATH", "")) if p)}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, str(script), "replay", str(log), "--out", tmp]
        cmd += ["--end", f"{end:g}"] if end is not None else []
        cmd += [] if rrd else ["--no-rrd"]
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            raise SystemExit(f"{code}: ehmpp replay failed: {done.stderr.strip().splitlines()[-1:]}")
        stages = json.loads((Path(tmp) / log.stem / "metrics.json").read_text())["health"]["wall_s"]
    return wall, stages


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="first checkout (e.g. the old revision's worktree)")
    ap.add_argument("b", type=Path, help="second checkout")
    ap.add_argument("log", nargs="?", type=Path, default=ROOT / "sample_logs" / "urban_udds.mcap")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--end", type=float, default=None)
    ap.add_argument("--no-rrd", action="store_true")
    args = ap.parse_args()
    walls: dict[Path, list[float]] = {args.a: [], args.b: []}
    with tempfile.TemporaryDirectory() as bindir:
        script = Path(bindir) / "ehmpp"
        script.write_text(CONSOLE_SCRIPT)
        for r in range(args.rounds):
            order = (args.a, args.b) if r % 2 == 0 else (args.b, args.a)
            for code in order:
                wall, stages = run_once(code.resolve(), script, args.log.resolve(), args.end, not args.no_rrd)
                walls[code].append(wall)
                load = os.getloadavg()[0]
                print(f"== {code} round {r + 1}: {wall:.2f} s wall (load average {load:.1f})")
                print("   " + ", ".join(f"{k} {v:.2f}" for k, v in stages.items()))
    for code, w in walls.items():
        print(f"== {code}: median {statistics.median(w):.2f} s wall over {len(w)} runs "
              f"(min {min(w):.2f}, max {max(w):.2f})")
    ma, mb = statistics.median(walls[args.a]), statistics.median(walls[args.b])
    print(f"== ratio of the medians {args.a} / {args.b}: {ma / mb:.2f}x")


if __name__ == "__main__":
    main()
