"""A corpus of bad inputs and faults run against every command (issue 15's bar): no traceback
without --debug, exit 2 for a user error, ONE line on stderr naming the file or the key, and
earlier good outputs never lost.

Each case is a subprocess of the real CLI. The selected cases run two at a time (the machine is
shared) in one fixture; each test then checks its own. ``python tests/test_bad_input_corpus.py``
prints the whole table (exit code, stderr) for a look by eye.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import ROOT, T0_NS, good_messages, good_route, write_raw_log  # noqa: E402

LOG = ROOT / "sample_logs" / "urban_udds.mcap"
SHORT = ("--end", "5")


@dataclass(frozen=True)
class Case:
    """``args`` ({tmp} is the corpus folder); ``needles``: all must be in the one error line;
    ``code``: the expected exit code; ``privileged_ok``: the case needs file permissions that
    root ignores (run without CAP_DAC_OVERRIDE)."""

    id: str
    args: tuple[str, ...]
    needles: tuple[str, ...]
    code: int = 2
    unprivileged: bool = False


def C(id: str, *args: str, needles: tuple[str, ...] | str = (), code: int = 2, unprivileged: bool = False) -> Case:
    return Case(id, tuple(args), (needles,) if isinstance(needles, str) else tuple(needles), code, unprivileged)


BAD_NUMBERS = ("nan", "-1", "inf", "0", "-inf", "abc")

# --------------------------------------------------------------------------------------------
# the corpus

CASES: list[Case] = []


def add(*cases: Case) -> None:
    CASES.extend(cases)


# bad logs, for every command that reads one
BAD_LOGS = {"missing": "{tmp}/missing.mcap", "folder": "{tmp}/folder.mcap", "empty": "{tmp}/empty.mcap",
            "notmcap": "{tmp}/notmcap.mcap", "truncated": "{tmp}/truncated.mcap",
            "flipped": "{tmp}/flipped.mcap", "noego": "{tmp}/noego.mcap"}
for kind, path in BAD_LOGS.items():
    name = Path(path).name
    add(C(f"replay-log-{kind}", "replay", path, "--out", "{tmp}/out", *SHORT, needles=name),
        C(f"sweep-log-{kind}", "sweep", path, "--out", "{tmp}/out", "--cruise", "40", *SHORT, needles=name),
        C(f"oracle-log-{kind}", "oracle", path, *SHORT, needles=name),
        C(f"info-log-{kind}", "info", path, needles=name))
    if kind not in ("truncated", "flipped", "noego"):  # validate lists a readable MCAP's problems (exit 1)
        add(C(f"validate-log-{kind}", "validate", path, needles=name))
add(C("validate-log-truncated", "validate", "{tmp}/truncated.mcap", needles=(), code=1),
    C("validate-log-flipped", "validate", "{tmp}/flipped.mcap", needles=(), code=1),
    C("make-logs-from-missing", "make-logs", "{tmp}/ml", "--from", "{tmp}/missing.mcap", "--variants", "1",
      needles="missing.mcap"),
    C("make-logs-from-notmcap", "make-logs", "{tmp}/ml", "--from", "{tmp}/notmcap.mcap", "--variants", "1",
      needles="notmcap.mcap"),
    C("make-logs-from-truncated", "make-logs", "{tmp}/ml", "--from", "{tmp}/truncated.mcap", "--variants", "1",
      needles="truncated.mcap"),
    C("replay-log-unreadable", "replay", "{tmp}/unreadable.mcap", "--out", "{tmp}/out", *SHORT,
      needles="unreadable.mcap", unprivileged=True),
    C("info-log-unreadable", "info", "{tmp}/unreadable.mcap", needles="unreadable.mcap", unprivileged=True),
    C("replay-second-log-bad", "replay", str(LOG), "{tmp}/notmcap.mcap", "--out", "{tmp}/out", *SHORT,
      needles="notmcap.mcap"))

# bad numbers
for opt in ("--end", "--start", "--hz"):
    for v in BAD_NUMBERS:
        if opt == "--start" and v in ("0",):
            continue  # a start at 0 is the log start
        if opt == "--end" and v == "inf":
            continue  # no end: the whole log (checked separately below)
        add(C(f"replay{opt}={v}", "replay", str(LOG), "--out", "{tmp}/out", opt, v,
              *(() if opt == "--end" else SHORT), needles=opt))
for v in ("0", "-1", "nan", "1.5", "abc"):
    add(C(f"replay--jobs={v}", "replay", str(LOG), "--out", "{tmp}/out", "--jobs", v, *SHORT, needles="--jobs"),
        C(f"sweep--jobs={v}", "sweep", str(LOG), "--out", "{tmp}/out", "--jobs", v, "--cruise", "40", *SHORT,
          needles="--jobs"))
add(C("replay-start-after-end", "replay", str(LOG), "--out", "{tmp}/out", "--start", "50", "--end", "10",
      needles="--start"),
    C("replay-window-past-log", "replay", str(LOG), "--out", "{tmp}/out", "--start", "1e9", "--end", "2e9",
      needles="time window"))
for opt in ("--end", "--start", "--hz"):
    for v in ("nan", "-1", "abc"):
        add(C(f"sweep{opt}={v}", "sweep", str(LOG), "--out", "{tmp}/out", "--cruise", "40", opt, v,
              *(() if opt == "--end" else SHORT), needles=opt))
for opt in ("--time", "--distance", "--dt", "--dv", "--bucket", "--corridor", "--end", "--start"):
    for v in ("nan", "-1", "inf", "0", "abc"):
        if opt in ("--bucket", "--corridor") and v == "0":
            continue  # 0 = exact lattice / one fine pass: valid
        if opt == "--start" and v == "0":
            continue
        add(C(f"oracle{opt}={v}", "oracle", str(LOG), opt, v, *(() if opt in ("--end", "--start") else SHORT),
              needles=opt))
add(C("oracle-distance-past-route", "oracle", str(LOG), "--distance", "1e7", *SHORT, needles="--distance"),
    C("oracle-time-too-short", "oracle", str(LOG), "--time", "0.5", "--distance", "500", *SHORT, needles="500.0 m"))
for v in ("0", "-1", "nan", "abc"):
    add(C(f"make-logs--variants={v}", "make-logs", "{tmp}/ml", "--from", str(LOG), "--variants", v,
          needles="--variants"))
for v in ("-1", "nan", "abc", "1.5"):
    add(C(f"make-logs--seed={v}", "make-logs", "{tmp}/ml", "--from", str(LOG), "--variants", "1", "--seed", v,
          needles="--seed"))
for v in ("nan", "-1", "0", "inf", "abc"):
    add(C(f"replay--speed-limit={v}", "replay", "{tmp}/noroute.mcap", "--out", "{tmp}/out", "--speed-limit", v,
          *SHORT, needles="--speed-limit"),
        C(f"convert--speed-limit={v}", "convert", "{tmp}/good.csv", "{tmp}/c.mcap", "--speed-limit", v,
          needles="--speed-limit"),
        C(f"convert--lane-width={v}", "convert", "{tmp}/good.csv", "{tmp}/c.mcap", "--lane-width", v,
          needles="--lane-width"),
        C(f"info--speed-limit={v}", "info", "{tmp}/noroute.mcap", "--speed-limit", v, needles="--speed-limit"))

# unknown names
add(*[C(f"replay--vehicle-{v}", "replay", str(LOG), "--out", "{tmp}/out", "--vehicle", v, *SHORT, needles=n)
      for v, n in (("nosuch", "nosuch"), ("{tmp}/missing.toml", "missing.toml"), ("{tmp}/bad_syntax.toml", "bad_syntax.toml"),
                   ("{tmp}/veh_negative.toml", "mass_kg"), ("{tmp}/veh_nan.toml", "'cd'"),
                   ("{tmp}/veh_unknown.toml", "wheelz"), ("{tmp}/folder.mcap", "folder.mcap"))])
for v in ("nosuch", "-10", "nan", "0", "inf", "1.5 limit", "999"):
    add(C(f"replay--cruise={v}", "replay", str(LOG), "--out", "{tmp}/out", "--cruise", v, *SHORT, needles="--cruise"),
        C(f"sweep--cruise={v}", "sweep", str(LOG), "--out", "{tmp}/out", "--cruise", v, *SHORT, needles="--cruise"))
add(C("sweep--cruise-empty", "sweep", str(LOG), "--out", "{tmp}/out", "--cruise", ",", *SHORT, needles="--cruise"),
    C("replay--backend-nosuch", "replay", str(LOG), "--out", "{tmp}/out", "--backend", "nosuch", *SHORT,
      needles="--backend"),
    C("replay--ray-address-local", "replay", str(LOG), "--out", "{tmp}/out", "--ray-address", "auto", *SHORT,
      needles="--ray-address"),
    C("replay--oracle-match-nosuch", "replay", str(LOG), "--out", "{tmp}/out", "--oracle", "--oracle-match", "nosuch",
      *SHORT, needles="--oracle-match"),
    C("replay--mode-nosuch", "replay", str(LOG), "--out", "{tmp}/out", "--mode", "nosuch", *SHORT, needles="--mode"),
    C("replay--planners-nosuch", "replay", str(LOG), "--out", "{tmp}/out", "--planners", "nosuch", *SHORT,
      needles="--planners"),
    C("replay--planners-none", "replay", str(LOG), "--out", "{tmp}/out", "--planners", "", *SHORT, needles="--planners"),
    C("replay--planners-twice", "replay", str(LOG), "--out", "{tmp}/out", "--planners", "ehmpp,ehmpp", *SHORT,
      needles="--planners"),
    C("sweep--planners-nosuch", "sweep", str(LOG), "--out", "{tmp}/out", "--planners", "nosuch", "--cruise", "40",
      *SHORT, needles="--planners"),
    C("replay--planner-badspec", "replay", str(LOG), "--out", "{tmp}/out", "--planner", "nocolon", *SHORT,
      needles="--planner"),
    C("replay--planner-missing-module", "replay", str(LOG), "--out", "{tmp}/out", "--planner",
      "x=no_such_module_zz:make", *SHORT, needles="--planner"),
    C("replay--ego-topic-nosuch", "replay", str(LOG), "--out", "{tmp}/out", "--ego-topic", "/nosuch", *SHORT,
      needles="/nosuch"),
    C("replay--mapping-missing", "replay", str(LOG), "--out", "{tmp}/out", "--mapping", "{tmp}/missing.toml", *SHORT,
      needles="missing.toml"),
    C("replay--mapping-bad", "replay", str(LOG), "--out", "{tmp}/out", "--mapping", "{tmp}/bad_syntax.toml", *SHORT,
      needles="bad_syntax.toml"),
    C("replay--flag-value", "replay", str(LOG), "--out", "{tmp}/out", "--force", "true", *SHORT, needles="true"),
    C("report--format-nosuch", "report", "{tmp}/out/good", "--format", "pdf", needles="--format"),
    C("convert--units-nosuch", "convert", "{tmp}/good.csv", "{tmp}/c.mcap", "--units", "furlongs", needles="--units"),
    C("convert--grade-units-nosuch", "convert", "{tmp}/good.csv", "{tmp}/c.mcap", "--grade-col", "grade",
      "--grade-units", "degrees", needles="--grade-units"),
    C("convert--time-col-missing", "convert", "{tmp}/good.csv", "{tmp}/c.mcap", "--time-col", "zz", needles="zz"),
    C("convert--route-missing", "convert", "{tmp}/good.csv", "{tmp}/c.mcap", "--route", "{tmp}/missing.json",
      needles="missing.json"),
    C("convert--route-bad", "convert", "{tmp}/good.csv", "{tmp}/c.mcap", "--route", "{tmp}/bad.json",
      needles="bad.json"),
    C("vehicle-nosuch", "vehicle", "nosuch", needles="nosuch"),
    C("vehicle-missing-file", "vehicle", "{tmp}/missing.toml", needles="missing.toml"),
    C("vehicle-folder", "vehicle", "{tmp}/folder.mcap", needles="folder.mcap"))
for f, key in (("bad_syntax", "bad_syntax.toml"), ("veh_negative", "mass_kg"), ("veh_nan", "'cd'"),
               ("veh_unknown", "wheelz"), ("veh_string", "mass_kg"), ("veh_binary", "veh_binary.toml")):
    add(C(f"vehicle-{f}", "vehicle", f"{{tmp}}/{f}.toml", needles=key),
        C(f"oracle--vehicle-{f}", "oracle", str(LOG), "--vehicle", f"{{tmp}}/{f}.toml", *SHORT, needles=key))
    if f != "bad_syntax":
        add(C(f"sweep--vehicle-{f}", "sweep", str(LOG), "--out", "{tmp}/out", "--cruise", "40", "--vehicle",
              f"{{tmp}}/{f}.toml", *SHORT, needles=key))

# bad planner configs
for f, key in (("bad_syntax", "bad_syntax.toml"), ("cfg_unknown", "horizon"), ("cfg_negative", "w_jerk"),
               ("cfg_nan", "w_jerk"), ("cfg_solver", "qp_solver"), ("cfg_name", "bogus"), ("cfg_type", "w_jerk"),
               ("missing", "missing.toml"), ("cfg_binary", "cfg_binary.toml")):
    add(C(f"replay--config-{f}", "replay", str(LOG), "--out", "{tmp}/out", "--config", f"{{tmp}}/{f}.toml", *SHORT,
          needles=key),
        C(f"sweep--config-{f}", "sweep", str(LOG), "--out", "{tmp}/out", "--cruise", "40", "--config",
          f"{{tmp}}/{f}.toml", *SHORT, needles=key))
add(C("replay--config-folder", "replay", str(LOG), "--out", "{tmp}/out", "--config", "{tmp}/folder.mcap", *SHORT,
      needles="folder.mcap"))

# unusable outputs
add(C("replay--out-file", "replay", str(LOG), "--out", "{tmp}/afile", *SHORT, needles="afile"),
    C("replay--out-under-file", "replay", str(LOG), "--out", "{tmp}/afile/sub", *SHORT, needles="afile"),
    C("replay--out-readonly", "replay", str(LOG), "--out", "{tmp}/ro", *SHORT, needles="ro", unprivileged=True),
    C("replay--rrd-folder", "replay", str(LOG), "--out", "{tmp}/out", "--rrd", "{tmp}/folder.mcap", *SHORT[:2],
      needles="--rrd"),
    C("replay--rrd-readonly", "replay", str(LOG), "--out", "{tmp}/out", "--rrd", "{tmp}/ro/x.rrd", *SHORT[:2],
      needles="--rrd", unprivileged=True),
    C("replay-into-existing-stale", "replay", str(LOG), "--out", "{tmp}/stale", "--end", "6", needles="urban_udds"),
    C("sweep--out-file", "sweep", str(LOG), "--out", "{tmp}/afile", "--cruise", "40", *SHORT, needles="afile"),
    C("sweep--out-readonly", "sweep", str(LOG), "--out", "{tmp}/ro", "--cruise", "40", *SHORT, needles="ro",
      unprivileged=True),
    C("report-missing", "report", "{tmp}/nosuchdir", needles="nosuchdir"),
    C("report-file", "report", "{tmp}/afile", needles="afile"),
    C("report-empty-folder", "report", "{tmp}/emptydir", needles="emptydir"),
    C("report-corrupt-runjson", "report", "{tmp}/corrupt_run", needles="run.json"),
    C("report-corrupt-parquet", "report", "{tmp}/corrupt_parquet", needles="results.parquet"),
    C("report-readonly", "report", "{tmp}/ro_run", needles="ro_run", unprivileged=True),
    C("view-missing", "view", "{tmp}/nosuchdir", needles="nosuchdir"),
    C("view-no-rrd", "view", "{tmp}/emptydir", needles="emptydir"),
    C("view--rrd-missing", "view", "{tmp}/out/good", "--rrd", "{tmp}/missing.rrd", needles="missing.rrd"),
    C("view--rrd-not-rrd", "view", "{tmp}/out/good", "--rrd", "{tmp}/notmcap.mcap", needles="notmcap.mcap"),
    C("convert-out-exists", "convert", "{tmp}/good.csv", "{tmp}/notmcap.mcap", needles="notmcap.mcap"),
    C("convert-out-folder", "convert", "{tmp}/good.csv", "{tmp}/folder.mcap", "--force", needles="folder.mcap"),
    C("convert-out-missing-parent", "convert", "{tmp}/good.csv", "{tmp}/newdir/c.mcap", code=0),  # created
    C("convert-out-readonly", "convert", "{tmp}/good.csv", "{tmp}/ro/c.mcap", needles="c.mcap", unprivileged=True),
    C("make-logs-out-file", "make-logs", "{tmp}/afile", "--from", str(LOG), "--variants", "1", needles="afile"),
    C("make-logs-out-readonly", "make-logs", "{tmp}/ro", "--from", str(LOG), "--variants", "1", needles="ro",
      unprivileged=True),
    C("make-logs-no-from", "make-logs", "{tmp}/ml", "--variants", "1", needles="--from"))

# CSVs for convert
for f, key in (("nan_time", "time_s"), ("neg_speed", "row 51"), ("unsorted", "row 51"), ("empty_csv", "empty_csv.csv"),
               ("header_only", "header_only.csv"), ("text_speed", "speed_mps"), ("one_row", "one_row.csv"),
               ("inf_speed", "speed_mps"), ("nan_speed", "speed_mps"), ("dup_time", "row 51"),
               ("binary", "binary.csv"), ("missing", "missing.csv")):
    add(C(f"convert-csv-{f}", "convert", f"{{tmp}}/{f}.csv", "{tmp}/c.mcap", needles=key))
add(C("convert-csv-nan-grade", "convert", "{tmp}/nan_grade.csv", "{tmp}/c.mcap", "--grade-col", "grade", needles="grade"),
    C("convert-csv-folder", "convert", "{tmp}/folder.mcap", "{tmp}/c.mcap", needles="folder.mcap"))


# --------------------------------------------------------------------------------------------
# the files


def _write(p: Path, text: str | bytes) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
    return p


def build_corpus(tmp: Path) -> Path:
    """Every bad file of the corpus in ``tmp``, and one good replay in ``tmp/out/good``."""
    good = LOG.read_bytes()
    _write(tmp / "empty.mcap", b"")
    _write(tmp / "notmcap.mcap", "this is not an MCAP file\n" * 20)
    _write(tmp / "truncated.mcap", good[: len(good) // 2])
    flipped = bytearray(good)
    for k in range(3000, 9000, 97):  # inside the first chunks: a --end 5 window reads them
        flipped[k] ^= 0xFF
    _write(tmp / "flipped.mcap", bytes(flipped))
    (tmp / "folder.mcap").mkdir()  # a folder named like a log, holding none
    _write(tmp / "unreadable.mcap", good[:2000])
    os.chmod(tmp / "unreadable.mcap", 0)
    write_raw_log(tmp / "noego.mcap", [("/route", T0_NS, good_route())])
    write_raw_log(tmp / "noroute.mcap", [m for m in good_messages(60) if m[0] != "/route"])
    _write(tmp / "bad_syntax.toml", "mass_kg = = 3\n[[[\n")
    _write(tmp / "veh_negative.toml", 'base = "bolt_2020"\nmass_kg = -1500\n')
    _write(tmp / "veh_nan.toml", 'base = "bolt_2020"\ncd = nan\n')
    _write(tmp / "veh_unknown.toml", 'base = "bolt_2020"\nwheelz = 4\n')
    _write(tmp / "veh_string.toml", 'base = "bolt_2020"\nmass_kg = "heavy"\n')
    _write(tmp / "veh_binary.toml", bytes(range(256)) * 4)
    _write(tmp / "cfg_unknown.toml", "horizon = 8\n")
    _write(tmp / "cfg_negative.toml", "w_jerk = -1.0\n")
    _write(tmp / "cfg_nan.toml", "w_jerk = nan\n")
    _write(tmp / "cfg_solver.toml", 'qp_solver = "nosuchsolver"\n')
    _write(tmp / "cfg_name.toml", 'name = "bogus"\n')
    _write(tmp / "cfg_type.toml", 'w_jerk = "big"\n')
    _write(tmp / "cfg_binary.toml", bytes(range(256)) * 4)
    _write(tmp / "afile", "a file, not a folder\n")
    (tmp / "emptydir").mkdir()
    (tmp / "ro").mkdir()
    os.chmod(tmp / "ro", 0o555)
    rows = [(0.1 * i, 5.0 + 0.01 * i, 0.01) for i in range(200)]
    csv = lambda rs, head="time_s,speed_mps,grade": head + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rs)  # noqa: E731
    _write(tmp / "good.csv", csv(rows))
    _write(tmp / "nan_time.csv", csv(rows[:50] + [("nan", 5.0, 0.0)] + rows[51:]))
    _write(tmp / "neg_speed.csv", csv(rows[:50] + [(5.0, -3.0, 0.0)] + rows[51:]))
    _write(tmp / "unsorted.csv", csv(rows[:50] + [(1.0, 5.0, 0.0)] + rows[51:]))
    _write(tmp / "dup_time.csv", csv(rows[:50] + [rows[49]] + rows[51:]))
    _write(tmp / "empty_csv.csv", "")
    _write(tmp / "header_only.csv", "time_s,speed_mps\n")
    _write(tmp / "text_speed.csv", csv(rows[:50] + [(5.0, "fast", 0.0)] + rows[51:]))
    _write(tmp / "one_row.csv", csv(rows[:1]))
    _write(tmp / "inf_speed.csv", csv(rows[:50] + [(5.0, "inf", 0.0)] + rows[51:]))
    _write(tmp / "nan_speed.csv", csv(rows[:50] + [(5.0, "nan", 0.0)] + rows[51:]))
    _write(tmp / "nan_grade.csv", csv(rows[:50] + [(5.0, 5.0, "nan")] + rows[51:]))
    _write(tmp / "binary.csv", bytes(range(256)) * 4)
    _write(tmp / "bad.json", "{not json")
    r = run(("replay", str(LOG), "--out", "{tmp}/out", *SHORT), tmp)
    assert r.returncode == 0, r.stderr
    shutil.move(tmp / "out" / "urban_udds", tmp / "out" / "good")
    r = run(("replay", str(LOG), "--out", "{tmp}/stale", *SHORT), tmp)  # a folder for other options
    assert r.returncode == 0, r.stderr
    for name in ("corrupt_run", "corrupt_parquet", "ro_run"):
        shutil.copytree(tmp / "out" / "good", tmp / name)
    _write(tmp / "corrupt_run" / "run.json", "{truncated")
    _write(tmp / "corrupt_parquet" / "results.parquet", b"PAR1 but not really")
    os.chmod(tmp / "ro_run", 0o555)
    return tmp


def unprivileged() -> list[str] | None:
    """A prefix that makes file permissions bite for root (None when impossible)."""
    if os.geteuid() != 0:
        return []
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search", "--"] if shutil.which("setpriv") else None


def run(args: tuple[str, ...], tmp: Path, prefix: list[str] | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLCONFIGDIR=os.environ.get("MPLCONFIGDIR", "/tmp/mpl-ehmpp"))
    argv = [a.replace("{tmp}", str(tmp)) for a in args]
    return subprocess.run([*(prefix or []), sys.executable, "-m", "ehmpp_cli", *argv], capture_output=True,
                          text=True, timeout=600, env=env, cwd=tmp)


def snapshot(tmp: Path) -> dict[str, str]:
    """sha256 of every file of the earlier good outputs."""
    out = {}
    for root in (tmp / "out" / "good", tmp / "stale" / "urban_udds"):
        for p in sorted(root.rglob("*")):
            if p.is_file():
                out[str(p.relative_to(tmp))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# --------------------------------------------------------------------------------------------
# the tests

@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> dict[str, Any]:
    """Build the files, run the selected cases two at a time, and check the good outputs after."""
    tmp = build_corpus(tmp_path_factory.mktemp("corpus"))
    before = snapshot(tmp)
    wanted = {item.callspec.params["case"].id for item in request.session.items
              if getattr(item, "callspec", None) is not None and "case" in item.callspec.params
              and item.module is request.module}
    pre = unprivileged()

    def one(case: Case) -> tuple[str, Any]:
        if case.unprivileged and pre is None:
            return case.id, None
        return case.id, run(case.args, tmp, pre if case.unprivileged else None)

    with ThreadPoolExecutor(2) as ex:
        results = dict(ex.map(one, [c for c in CASES if c.id in wanted]))
    return {"tmp": tmp, "results": results, "before": before, "after": snapshot(tmp)}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, corpus: dict[str, Any]) -> None:
    proc = corpus["results"][case.id]
    if proc is None:
        pytest.skip("running as root without setpriv: file permissions cannot be made to bite")
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == case.code, (proc.returncode, proc.stderr, proc.stdout[-500:])
    if case.code == 2:
        assert len(lines) == 1, proc.stderr
        for n in case.needles:
            assert n in lines[0], (n, lines[0])
        assert len(lines[0]) < 400, lines[0]


def test_earlier_good_outputs_are_never_lost(corpus: dict[str, Any]) -> None:
    assert corpus["before"] and corpus["after"] == corpus["before"]
    leftovers = [p for p in (corpus["tmp"] / "out").rglob(".*") if ".ehmpp" not in p.name]
    assert leftovers == [], leftovers


def test_debug_gives_the_traceback(tmp_path: Path) -> None:
    r = run(("--debug", "replay", str(LOG), "--end", "nan"), tmp_path)
    assert r.returncode == 2 and "Traceback" in r.stderr


if __name__ == "__main__":  # the table, for a look by eye
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        tmp = build_corpus(Path(d))
        pre = unprivileged()
        sel = [c for c in CASES if not sys.argv[1:] or any(a in c.id for a in sys.argv[1:])]

        def show(case: Case) -> str:
            if case.unprivileged and pre is None:
                return f"{case.id:40s} skipped"
            p = run(case.args, tmp, pre if case.unprivileged else None)
            err = [ln for ln in p.stderr.splitlines() if ln.strip()]
            ok = (p.returncode == case.code and "Traceback" not in p.stderr
                  and (case.code != 2 or (len(err) == 1 and all(n in err[0] for n in case.needles))))
            return f"{'ok  ' if ok else 'BAD '}{case.id:40s} rc={p.returncode} lines={len(err)} {(err or [''])[-1][:160]}"

        with ThreadPoolExecutor(2) as ex:
            for line in ex.map(show, sel):
                print(line, flush=True)
        print("unchanged" if snapshot(tmp) else "", json.dumps(len(sel)), "cases")
