"""The planner interface, the registry and `ehmpp replay --planner NAME=module:function`.

The example planner (docs/examples/acc_planner.py, constant time gap) is checked against the
IDM's known answers, then replayed through the CLI beside EHMPP and the baseline; bad
``--planner`` values and a failing user planner must each be one line and exit 2.
"""

from __future__ import annotations

import importlib.util
import json
import math
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from jobs.replay_job import ReplayOptions, planner_config
from planner import registry
from planner.errors import UserError
from planner.interface import Planner
from planner.pipeline import Planner as PipelinePlanner
from planner.route import Route
from planner.types import EgoState, Obstacle, PlanningRequest, Signal
from planner.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "docs" / "examples" / "acc_planner.py"
SAMPLE = ROOT / "sample_logs" / "urban_udds.mcap"


def _example():
    spec = importlib.util.spec_from_file_location("acc_planner_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while the class is built
    spec.loader.exec_module(mod)
    return mod


def _drive(planner, route, n, v0, *, obstacles=lambda t: [], signals=()):
    """Point-mass closed loop at 10 Hz executing each plan's first acceleration."""
    x, v, a = 0.0, v0, 0.0
    for k in range(n):
        t = 0.1 * k
        req = PlanningRequest(ego=EgoState(x, 0.0, 0.0, v, a), route=route, obstacles=obstacles(t),
                              signals=list(signals), t=t, s_hint=x)
        a = float(planner.plan(req).a[0])
        v_new = max(v + 0.1 * a, 0.0)
        x += 0.5 * (v + v_new) * 0.1
        a, v = (v_new - v) / 0.1, v_new
    return x, v


STRAIGHT = Route(centerline=np.array([[0.0, 0.0], [3000.0, 0.0]]), speed_limit_mps=np.array([20.0]))


def test_example_follows_a_lead_at_the_idm_equilibrium_gap() -> None:
    acc = _example()
    veh = load_vehicle(None)
    p = acc.make_planner("acc", veh, None)
    assert isinstance(p, Planner)
    lead_v, lead_x0 = 15.0, 80.0
    x, v = _drive(p, STRAIGHT, 900, 15.0, obstacles=lambda t: [
        Obstacle("lead", "vehicle", lead_x0 + lead_v * t, 0.0, 0.0, lead_v, 4.5, 1.8)])
    gap = lead_x0 + lead_v * 90.0 - x - (veh.length_m + 4.5) / 2  # state after the last step, t = 90 s
    cfg = acc.AccSettings()
    # IDM steady state at dv = 0: gap = (s0 + v T) / sqrt(1 - (v / v0)^4)
    expected = (cfg.min_gap_m + lead_v * cfg.time_gap_s) / math.sqrt(1 - (lead_v / 20.0) ** 4)
    assert v == pytest.approx(lead_v, abs=0.05)
    assert gap == pytest.approx(expected, abs=0.5)


def test_example_stops_before_a_red_line_and_reaches_the_limit_when_free() -> None:
    acc = _example()
    veh = load_vehicle(None)
    x, v = _drive(acc.make_planner("acc", veh, None), STRAIGHT, 400, 12.0,
                  signals=[Signal("tl", 120.0, "red")])
    front = x + veh.length_m / 2
    assert v == pytest.approx(0.0, abs=1e-6)
    assert 120.0 - acc.AccSettings().min_gap_m - 1.0 <= front <= 120.0
    _, v_free = _drive(acc.make_planner("acc", veh, None), STRAIGHT, 600, 0.0)
    assert v_free == pytest.approx(20.0, abs=0.05)


def test_example_plan_is_a_trajectory_along_the_route() -> None:
    acc = _example()
    route = Route(centerline=np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 200.0]]),
                  speed_limit_mps=np.array([10.0]))
    tr = acc.make_planner("acc", load_vehicle(None), None).plan(
        PlanningRequest(ego=EgoState(95.0, 0.0, 0.0, 8.0), route=route, t=12.0, s_hint=95.0))
    assert tr.t[0] == 12.0 and np.all(np.diff(tr.t) > 0)
    assert np.all(np.diff(tr.s) >= 0) and tr.s[0] == pytest.approx(95.0)
    # after the corner the path runs north along x = 100
    after = tr.s > 101.0
    assert np.allclose(tr.x[after], 100.0) and np.allclose(tr.y[after], tr.s[after] - 100.0)


def test_example_config_keys_are_checked() -> None:
    acc = _example()
    assert acc.settings_from({"name": "acc", "time_gap_s": 2.5}).time_gap_s == 2.5
    with pytest.raises(UserError, match="unknown key 'gap'"):
        acc.settings_from({"gap": 1})


def test_registry_builds_the_builtins_and_checks_user_names() -> None:
    veh = load_vehicle(None)
    assert registry.builtin_names() == ("ehmpp", "baseline", "ehmpp_spat")
    assert registry.DEFAULT_PLANNERS == ("ehmpp", "baseline")  # ehmpp_spat only when asked for
    for name in registry.builtin_names():
        p = registry.make(name, veh, None)
        assert isinstance(p, PipelinePlanner) and isinstance(p, Planner)
    assert registry.make("baseline", veh).config.name == "baseline"
    spat = registry.make("ehmpp_spat", veh).config
    assert spat.strategy.spat and spat.strategy.coast and not registry.make("ehmpp", veh).config.strategy.spat
    with pytest.raises(UserError, match="unknown planner 'nope'"):
        registry.make("nope", veh)
    assert registry.parse_spec("acc=docs.examples.acc:make") == ("acc", "docs.examples.acc:make")
    for bad, msg in (("ehmpp=m:f", "is taken"), ("logged=m:f", "is taken"), ("acc", "expected NAME="),
                     ("acc=module", "expected module:function"), ("1x=m:f", "must start with a letter")):
        with pytest.raises(UserError, match=msg):
            registry.parse_spec(bad)


def test_config_file_goes_to_the_planner_it_names(tmp_path: Path) -> None:
    cfg = tmp_path / "acc.toml"
    cfg.write_text('name = "acc"\ntime_gap_s = 2.0\n')
    assert planner_config("acc", str(cfg), ("acc",)) == {"name": "acc", "time_gap_s": 2.0}
    assert planner_config("ehmpp", str(cfg), ("acc",)) is None
    assert planner_config("baseline", str(cfg), ("acc",)) is None


def test_user_error_survives_pickling() -> None:
    """Replay workers send a user planner's UserError back to the parent process."""
    err = pickle.loads(pickle.dumps(UserError("--planner x", "plan() failed", topic="/t", index=3)))
    assert isinstance(err, UserError) and err.one_line() == "--planner x: topic /t message 3: plan() failed"


def test_options_refuse_duplicate_and_unloadable_user_planners() -> None:
    spec = f"{EXAMPLE}:make_planner"
    ReplayOptions(user_planners=(("acc", spec),)).validate()
    with pytest.raises(UserError, match="same name"):
        ReplayOptions(user_planners=(("acc", spec), ("acc", spec))).validate()
    with pytest.raises(UserError, match="has no attribute 'nope'"):
        ReplayOptions(user_planners=(("acc", f"{EXAMPLE}:nope"),)).validate()
    with pytest.raises(UserError, match="not callable"):
        ReplayOptions(user_planners=(("acc", f"{EXAMPLE}:HORIZON_S"),)).validate()
    ReplayOptions(planners=(), user_planners=(("acc", spec),)).validate()  # only the user's planner


def _cli(args: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def test_cli_replays_a_user_planner_beside_ehmpp_and_the_baseline(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _cli(["replay", str(SAMPLE), "--end", "20", "--out", str(out), "--no-rrd",
                 "--planner", f"acc={EXAMPLE}:make_planner"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    folder = out / SAMPLE.stem
    metrics = json.loads((folder / "metrics.json").read_text())
    assert set(metrics["drivers"]) == {"ehmpp", "baseline", "acc", "logged"}
    acc = metrics["drivers"]["acc"]
    assert acc["progress"]["duration_s"] > 15.0 and acc["progress"]["distance_m"] > 0.0
    assert acc["energy"]["net_kwh"] > 0.0  # a physical-model figure, beside its trip time
    table = pl.read_parquet(folder / "results.parquet")
    ticks = dict(table.group_by("driver").len().iter_rows())
    assert set(ticks) == {"acc", "baseline", "ehmpp", "logged"} and len(set(ticks.values())) == 1
    assert ticks["acc"] >= 190  # 20 s at 10 Hz: every driver completed the window
    assert table.filter(pl.col("driver") == "acc")["cycle_ms"].is_not_null().all()
    info = json.loads((folder / "run.json").read_text())
    assert info["options"]["user_planners"] == {"acc": f"{EXAMPLE}:make_planner"}
    assert "| metric | ehmpp | baseline | acc | logged |" in (folder / "report.md").read_text()
    # the terminal comparison table (after the trade-off headline) has its column
    assert any(" acc " in line and "baseline" in line for line in proc.stdout.splitlines())


BAD_PLANNER = '''
class Returns:
    def __init__(self, value):
        self.value = value

    def plan(self, request):
        return self.value


class Raises:
    def plan(self, request):
        raise ValueError("boom")


def make_str(name, vehicle, config):
    return Returns("not a trajectory")


def make_raising(name, vehicle, config):
    return Raises()


def no_plan(name, vehicle, config):
    return object()


def broken_factory(name, vehicle, config):
    raise KeyError("wheelbase")


not_callable = 3
'''


@pytest.mark.parametrize("option, message", [
    ("ehmpp=bad:make_str", "--planner: planner name 'ehmpp' is taken"),
    ("logged=bad:make_str", "--planner: planner name 'logged' is taken"),
    ("x=no_such_module_xyz:make", "--planner x: cannot import 'no_such_module_xyz': ModuleNotFoundError"),
    ("x=bad:missing", "--planner x: module 'bad' has no attribute 'missing'"),
    ("x=bad:not_callable", "--planner x: bad:not_callable is not callable"),
    ("x=bad", "--planner: x: expected module:function after '='"),
    ("x=bad:no_plan", "--planner x=bad:no_plan: the factory returned 'object', which has no plan(request) method"),
    ("x=bad:broken_factory", "--planner x=bad:broken_factory: building the planner failed: KeyError: 'wheelbase'"),
    ("x=bad:make_str", "--planner x=bad:make_str: plan() at t=0.00 s returned a str, not a planner.types.Trajectory"),
    ("x=bad:make_raising", "--planner x=bad:make_raising: plan() failed at t=0.00 s: ValueError: boom"),
])
def test_cli_bad_user_planner_is_one_line_exit_2(tmp_path: Path, option: str, message: str) -> None:
    (tmp_path / "bad.py").write_text(BAD_PLANNER)  # imported from the working directory
    proc = _cli(["replay", str(SAMPLE), "--end", "3", "--out", str(tmp_path / "out"), "--no-rrd",
                 "--planners", "", "--planner", option], tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and message in lines[0], proc.stderr
    out = tmp_path / "out"
    assert not (out / SAMPLE.stem).exists() and not list(out.rglob("results.parquet"))
