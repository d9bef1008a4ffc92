"""Cruise-speed policy (`strategy.cruise`): parsing, TOML, the reference speed by hand, and a
closed-loop scenario per planner showing the policy caps the speed it cruises at."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import baseline_config, ehmpp_config, load_config, with_cruise
from planner.cruise import check_top_speed, parse_cruise
from planner.errors import UserError
from planner.speed_targets import v_opt_fast, v_target
from planner.vehicle import load_vehicle
from tests.test_planner_scenarios import PLANNERS, simulate, straight

VEH = load_vehicle()
KMH = 1 / 3.6


@pytest.mark.parametrize("text, kind, value, label", [
    ("limit", "limit", 0.0, "limit"), (" V_OPT ", "v_opt", 0.0, "v_opt"),
    ("60", "speed", 60 * KMH, "60"), (72.5, "speed", 72.5 * KMH, "72.5"),
    ("0.9 limit", "fraction", 0.9, "0.9 limit"), ("0.75limit", "fraction", 0.75, "0.75 limit"),
    ("1 limit", "fraction", 1.0, "1 limit")])
def test_parse(text, kind, value, label):
    p = parse_cruise(text)
    assert (p.kind, p.label) == (kind, label) and p.value == pytest.approx(value)
    assert parse_cruise(p.label) == p  # the label reads back


@pytest.mark.parametrize("bad", ["fast", "", "-10", "0", "1.2 limit", "0 limit", "nan", True, None])
def test_parse_rejects(bad):
    with pytest.raises(UserError) as e:
        parse_cruise(bad, "--cruise")
    assert e.value.one_line().startswith("--cruise: ")


def test_top_speed():
    check_top_speed(parse_cruise("140"), VEH.v_max_mps)
    with pytest.raises(UserError, match="above the vehicle's top speed"):
        check_top_speed(parse_cruise("200"), VEH.v_max_mps)


def test_reference_speed_by_hand():
    lim = np.array([10.0, 20.0, 30.0])
    g = np.zeros(3)
    vo = float(v_opt_fast(VEH, 0.0))
    assert 15.0 < vo < 25.0  # the Bolt's flat-road V_OPT sits between the limits used here
    cases = {"limit": lim, "v_opt": np.minimum(vo, lim), "50": np.minimum(50 * KMH, lim),
             "0.5 limit": 0.5 * lim}
    for spec, want in cases.items():
        for base in (ehmpp_config(), baseline_config()):
            got = v_target(lim, g, VEH, with_cruise(base, spec))
            assert np.allclose(got, want) and (got <= lim + 1e-12).all()
    # defaults are the paper's: EHMPP V_OPT, baseline the limit
    assert np.allclose(v_target(lim, g, VEH, ehmpp_config()), np.minimum(vo, lim))
    assert np.allclose(v_target(lim, g, VEH, baseline_config()), lim)


def test_toml(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('name = "baseline"\n[strategy]\ncruise = 60\n')
    cfg = load_config(f)
    assert cfg.name == "baseline" and cfg.strategy.cruise == "60"
    f.write_text('[strategy]\ncruise = "0.8 limit"\n')
    assert load_config(f).strategy.cruise == "0.8 limit"
    f.write_text('[strategy]\ncruise = "sometimes"\n')
    with pytest.raises(UserError) as e:
        load_config(f)
    assert str(f) in e.value.one_line() and "strategy.cruise" in e.value.one_line()
    assert "\n" not in e.value.one_line()


@pytest.mark.parametrize("name", PLANNERS)
@pytest.mark.parametrize("spec, want", [("50", 50 * KMH), ("0.6 limit", 0.6 * 22.0), ("limit", 22.0)])
def test_policy_caps_the_cruise_speed(name, spec, want):
    # 22 m/s limit, start at 8 m/s on a free straight road: the planner accelerates to its
    # cruise speed and holds it, never above it (and never above the limit)
    base = ehmpp_config() if name == "ehmpp" else baseline_config()
    log = simulate(name, straight(limit=22.0), 8.0, 40.0, config=with_cruise(base, spec))
    assert log["v"].max() <= want + 0.3
    assert abs(log["v"][-50:].mean() - want) < 0.5  # it does cruise there, not below
