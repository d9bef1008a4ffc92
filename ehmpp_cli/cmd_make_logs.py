"""`ehmpp make-logs OUT_DIR`: write drive logs for fleet replays. Two generators, each one option
group and one library call: scenario variants of a recorded log (``--from LOG --variants N
--seed S``, `replay.logs.variants`) and synthetic stress scenarios (``--scenario KIND [--seed S]
[--count N]``, `replay.logs.scenarios`)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from planner.errors import UserError


def _variants(out_dir: Path, source: Path, n: int | None, seed: int, force: bool) -> None:
    from replay.logs.variants import make_variants, variant_paths

    if n is None:
        raise UserError("--variants", "give how many variants to write (--variants N)")
    if n < 1:
        raise UserError("--variants", f"must be >= 1, got {n}")
    if seed < 0:
        raise UserError("--seed", f"must be a whole number >= 0, got {seed}")
    if not source.is_file():
        raise UserError(source, "log not found")
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(out_dir, "is a file, not a folder")
    taken = [p for p in variant_paths(source, out_dir, n) if p.exists()]
    if taken and not force:
        raise UserError(taken[0], f"already exists ({len(taken)} of the {n} variants do); use --force to overwrite")
    for v in make_variants(source, out_dir, n, seed):
        typer.echo(f"wrote {v.path}: {v.varied}")


def _overrides(params: list[str]) -> dict[str, float] | None:
    """``--param NAME=VALUE`` options as {name: value}."""
    out: dict[str, float] = {}
    for p in params:
        name, eq, val = p.partition("=")
        try:
            out[name.strip()] = float(val)
        except ValueError:
            raise UserError("--param", f"expected NAME=NUMBER, got {p!r}") from None
        if not eq or not name.strip():
            raise UserError("--param", f"expected NAME=NUMBER, got {p!r}")
    return out or None


def _scenarios(out_dir: Path, kind: str, seed: int, count: int, force: bool,
               overrides: dict[str, float] | None = None) -> None:
    from replay.logs.scenarios import KINDS, draw, make_scenario, scenario_path

    kinds = KINDS if kind == "all" else tuple(k.strip() for k in kind.split(","))
    for k in kinds:
        if k not in KINDS:
            raise UserError("--scenario", f"unknown scenario {k!r}; choose from {', '.join(KINDS)} or 'all'")
    if count < 1:
        raise UserError("--count", f"must be >= 1, got {count}")
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(out_dir, "is a file, not a folder")
    for k in kinds:  # unknown --param names fail before anything is written
        draw(k, seed, overrides)
    paths = [(k, sd, scenario_path(out_dir, k, sd)) for k in kinds for sd in range(seed, seed + count)]
    taken = [p for _, _, p in paths if p.exists()]
    if taken and not force:
        raise UserError(taken[0], f"already exists ({len(taken)} of the {len(paths)} logs do); use --force to overwrite")
    for k, sd, p in paths:
        log = make_scenario(k, p, sd, overrides)
        typer.echo(f"wrote {log.path}: " + ", ".join(f"{n} {v:g}" for n, v in log.params.items()))


def register(app: typer.Typer) -> None:
    """Add the `make-logs` command to `app`."""

    @app.command("make-logs")
    def _cmd(
        out_dir: Path = typer.Argument(..., help="Folder to write the logs into (created if needed)."),
        source: Optional[Path] = typer.Option(None, "--from", help="Recorded log to derive scenario variants from."),
        variants: Optional[int] = typer.Option(None, "--variants", help="Number of variants to write."),
        seed: int = typer.Option(0, "--seed", help="Random seed: the same seed gives byte-identical logs."),
        scenario: Optional[str] = typer.Option(
            None, "--scenario", help="Stress scenario(s) to write instead of variants: hard-brake, cut-in, "
                                     "pedestrian, stalled, parked, cyclist, lead-brake, cut-in-close, "
                                     "cut-in-alongside, pedestrian-wide, stalled-blocked, cyclist-overtaken "
                                     "(comma-separated) or all."),
        count: int = typer.Option(1, "--count", help="With --scenario: logs per kind, seeds S, S+1, ..."),
        param: Optional[list[str]] = typer.Option(
            None, "--param", help="With --scenario: set a parameter NAME=VALUE (any value, also outside "
                                  "the documented ranges; the road's free_lane 1/-1/0, rate_hz, limit_mps "
                                  "for any kind). Repeatable."),
        force: bool = typer.Option(False, "--force", help="Overwrite logs that exist."),
    ) -> None:
        """Write format-v1 drive logs for a fleet replay.

        Scenario variants (--from LOG --variants N): the recorded drive in N worlds that differ
        in signal offsets and cycle lengths, lead-vehicle presence and parked cars; the logged
        driver still never crosses a red light nor touches the new cars. `ehmpp info` on a
        variant says what was varied.

        Stress scenarios (--scenario KIND [--seed S] [--count N] [--param NAME=VALUE]): a
        straight road with one stress situation whose parameters are drawn from the seed within
        the ranges of docs/stress_scenarios.md; written as OUT_DIR/KIND_sSSS.mcap.

        Example: ehmpp make-logs fleet/ --from sample_logs/urban_udds.mcap --variants 16 --seed 1

        Example: ehmpp make-logs stress/ --scenario hard-brake --seed 3

        Example: ehmpp make-logs stress/ --scenario hard-brake --param gap_m=30 --param decel_mps2=8
        """
        if scenario is not None:
            if source is not None or variants is not None:
                raise UserError("--scenario", "give either --scenario or --from LOG --variants N, not both")
            _scenarios(out_dir, scenario, seed, count, force, _overrides(param or []))
            return
        if param:
            raise UserError("--param", "only with --scenario")
        if source is None:
            raise UserError("--from", "give the log to derive variants from (--from LOG --variants N)")
        _variants(out_dir, source, variants, seed, force)
