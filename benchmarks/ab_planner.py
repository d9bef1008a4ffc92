"""A/B benchmark of two checkouts of this repository: `bench_planner.py` run alternately in each
(A B, B A, A B, ...), so both see the same drift of a shared machine; prints every run's whole
cycle and, per planner and stage, the median over the rounds of each run's median and p99.

    git worktree add ../ehmpp-old <revision>
    python benchmarks/ab_planner.py ../ehmpp-old . [--rounds 6] [--solver pj_ipm|piqp|default]

Each checkout runs with its own code on PYTHONPATH (the installed package is not used), with the
QP backend ``--solver`` (default ``default``: each checkout's own default backend). Compare
the ratios; on a machine shared with other work the absolute times move by 20 % or more from
minute to minute (the README's benchmark section says how its numbers were taken).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

STAGES = ("reference_line", "obstacles", "path_dp", "path_qp", "st_graph", "speed_dp", "speed_qp", "qp_solver",
          "total")


def run_once(code: Path, solver: str, repeat: int) -> dict[tuple[str, str], tuple[float, float]]:
    """One `bench_planner.py --cpu` run in checkout ``code`` with QP backend ``solver`` ("default":
    the checkout's own): {(planner, stage): (median, p99)}."""
    flags = [] if solver == "default" else ["--solver", solver]
    out = subprocess.run([sys.executable, "benchmarks/bench_planner.py", "--repeat", str(repeat), "--cpu", *flags], cwd=code, env=dict(os.environ, PYTHONPATH=str(code)), capture_output=True,
                         text=True, check=True).stdout
    row: dict[tuple[str, str], tuple[float, float]] = {}
    for block in re.split(r"\n(?=ehmpp  |baseline  )", out):
        name = block.split()[0] if block.split() else ""
        if name not in ("ehmpp", "baseline"):
            continue
        for line in block.splitlines():
            parts = line.split()
            if parts and parts[0] in STAGES:
                row[(name, parts[0])] = (float(parts[1]), float(parts[2]))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path, help="checkout A (e.g. the old revision)")
    ap.add_argument("b", type=Path, help="checkout B (e.g. this one)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--solver", default="default", help="QP backend of both checkouts, or \"default\" (each its own)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    runs: dict[str, list] = {"A": [], "B": []}
    for r in range(args.rounds):
        order = (("A", args.a), ("B", args.b)) if r % 2 == 0 else (("B", args.b), ("A", args.a))
        for tag, code in order:
            row = run_once(code.resolve(), args.solver, args.repeat)
            runs[tag].append(row)
            print(f"round {r} {tag} {time.strftime('%H:%M:%S')} load {os.getloadavg()[0]:.2f} "
                  f"EHMPP {row[('ehmpp', 'total')]} baseline {row[('baseline', 'total')]} (median, p99 ms)", flush=True)
    print(f"median over {args.rounds} rounds of each run's (median / p99) ms, QP backend {args.solver}:")
    for name in ("ehmpp", "baseline"):
        for st in STAGES:
            a = [x[(name, st)] for x in runs["A"]]
            b = [x[(name, st)] for x in runs["B"]]
            am, ap99 = statistics.median(v[0] for v in a), statistics.median(v[1] for v in a)
            bm, bp99 = statistics.median(v[0] for v in b), statistics.median(v[1] for v in b)
            ratio = f"{am / bm:5.2f}" if bm > 0 else "    -"
            print(f"  {name:8s} {st:14s} A {am:6.3f} / {ap99:6.3f}   B {bm:6.3f} / {bp99:6.3f}   "
                  f"A/B {ratio} / {ap99 / bp99:5.2f}")


if __name__ == "__main__":
    main()
