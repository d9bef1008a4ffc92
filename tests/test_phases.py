"""EHMPP's reference speed on grades (planner.speed_targets.v_target)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.config import baseline_config, ehmpp_config
from planner.speed_targets import v_target
from planner.targets import v_opt
from planner.vehicle import load_vehicle

VEH = load_vehicle("bolt_2020")
LIMIT = np.full(3, 30.0)  # above every V_OPT below, so the limit never binds
GRADES = np.array([0.05, 0.0, -0.03])


def test_climbs_keep_the_flat_v_opt_descents_the_paper_one():
    vt = v_target(LIMIT, GRADES, VEH, ehmpp_config())
    flat = v_opt(VEH, 0.0)
    assert v_opt(VEH, 0.05) < 0.5 * flat  # the paper's V_OPT collapses on a 5 % climb ...
    assert vt[0] == pytest.approx(flat, rel=2e-3)  # ... EHMPP keeps cruising at the flat value
    assert vt[1] == pytest.approx(flat, rel=2e-3)
    assert vt[2] == pytest.approx(min(v_opt(VEH, -0.03), 30.0), rel=2e-3)
    assert vt[2] > flat


def test_paper_v_opt_everywhere_when_switched_off():
    cfg = ehmpp_config()
    cfg = dataclasses.replace(cfg, strategy=dataclasses.replace(cfg.strategy, climb_at_flat_v_opt=False))
    vt = v_target(LIMIT, GRADES, VEH, cfg)
    assert vt == pytest.approx([min(v_opt(VEH, g), 30.0) for g in GRADES], rel=2e-3)


def test_limit_caps_and_baseline_drives_the_limit():
    limit = np.array([10.0, 10.0, 10.0])
    assert v_target(limit, GRADES, VEH, ehmpp_config()) == pytest.approx(limit)
    assert v_target(LIMIT, GRADES, VEH, baseline_config()) == pytest.approx(LIMIT)
