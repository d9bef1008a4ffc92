"""The energy model against NREL FASTSim 3.1.0, without FASTSim: the project's numbers on the
bundled drive cycles pinned to the values `benchmarks/xcheck_fastsim.py --record` recorded from
FASTSim (tests/data/fastsim_3_1_0.json). Re-record with FASTSim installed after changing a
preset; the tolerances below are the claim, not to be widened."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner.energy import power_split, trace_energy
from planner.scoring import physical, trace
from planner.vehicle import PRESETS, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
RECORD = json.loads((ROOT / "tests" / "data" / "fastsim_3_1_0.json").read_text())
FS = RECORD["results"]
CYCLES = ("udds", "hwfet", "us06", "wltc_class3b")


def _cycle(name: str) -> tuple[np.ndarray, np.ndarray]:
    d = np.loadtxt(ROOT / "data" / "drive_cycles" / f"{name}.csv", delimiter=",", skiprows=1)
    return d[:, 0], d[:, 1]


def test_record_is_fastsim_3_1_0_with_the_issue_numbers() -> None:
    assert RECORD["fastsim_version"] == "3.1.0"
    bolt = {c: round(FS["bolt_2020"][c]["net_wh_per_km"], 1) for c in CYCLES}
    assert bolt == {"udds": 88.2, "hwfet": 111.0, "us06": 148.9, "wltc_class3b": 117.8}


@pytest.mark.parametrize("cycle", CYCLES)
def test_bolt_physical_within_5_percent_of_fastsim(cycle: str, tmp_path: Path) -> None:
    # The issue's bar, through the user's path: a TOML on the Bolt preset with the band's lower
    # edge off and 250 W aux, trace_energy(t, v, vehicle=...), the preset's own efficiency model.
    toml = tmp_path / "bolt_physical.toml"
    toml.write_text('base = "bolt_2020"\nregen_min_decel_mps2 = 0\naux_power_w = 250\n')
    t, v = _cycle(cycle)
    ours = trace_energy(t, v, vehicle=load_vehicle(toml)).wh_per_km
    ref = FS["bolt_2020"][cycle]["net_wh_per_km"]
    assert abs(ours / ref - 1) <= 0.05, (cycle, ours, ref)
    # the scoring model is the same thing by name
    assert trace("physical", t, v, vehicle=PRESETS["bolt_2020"]).wh_per_km == pytest.approx(ours)


@pytest.mark.parametrize("preset", sorted(FS))
@pytest.mark.parametrize("cycle", CYCLES)
def test_every_preset_wheel_and_battery_energy(preset: str, cycle: str) -> None:
    t, v = _cycle(cycle)
    fs = FS[preset][cycle]
    e = trace("physical", t, v, vehicle=PRESETS[preset])
    per_km = 1e6 / e.distance_m
    # wheel side: road load + rotating inertia + the integration rule (air density 1.196 here,
    # FASTSim's 1.1728: up to +1.3 % on the highway cycles)
    assert e.wheel_traction_kwh * per_km == pytest.approx(fs["wheel_pos_wh_per_km"], rel=0.015)
    assert e.distance_m == pytest.approx(fs["distance_m"], rel=1e-3)
    # battery side: within 6 % for every preset (the Leaf and Model 3 files read the motor map
    # as steps, FASTSim "Step Lower"; ours is linear: UDDS 5.4 % below for the Leaf)
    assert abs(e.wh_per_km / fs["net_wh_per_km"] - 1) <= 0.06


@pytest.mark.parametrize("preset", ["bolt_2020", "renault_zoe_2022"])
@pytest.mark.parametrize("cycle", CYCLES)
def test_fastsim_conventions_reproduce_fastsim(preset: str, cycle: str) -> None:
    # With FASTSim's two conventions, its effective air density and its regen efficiency (the
    # map's first point at any power), the model gives FASTSim's net energy to 0.6 %: the whole
    # remaining gap is those two choices (vehicles whose FASTSim map is linear, as ours).
    t, v = _cycle(cycle)
    veh = replace(physical.scoring_vehicle(PRESETS[preset]), air_density=1.1728)
    dt, vm = np.diff(t), 0.5 * (v[1:] + v[:-1])
    s = power_split(vm, np.diff(v) / dt, 0.0, veh)
    regen = s.regen_wheel_w * veh.transmission_efficiency * veh.motor_map_efficiency[0]
    net = float(np.sum((s.traction_w + s.aux_w - regen) * dt) / 3.6 / np.sum(vm * dt))
    assert net == pytest.approx(FS[preset][cycle]["net_wh_per_km"], rel=0.006)


@pytest.mark.parametrize("cycle", CYCLES)
def test_bolt_battery_loss_matches_fastsim(cycle: str) -> None:
    # I^2 R with 350 V / 0.0388 ohm against FASTSim's C-rate efficiency table
    t, v = _cycle(cycle)
    e = trace("physical", t, v, vehicle=PRESETS["bolt_2020"])
    ours = e.battery_loss_kwh * 1e6 / e.distance_m
    assert ours == pytest.approx(FS["bolt_2020"][cycle]["battery_loss_wh_per_km"], rel=0.06)


def test_paper_scoring_costs_more_on_every_cycle() -> None:
    # the paper's regen edge books gentle braking as friction: more energy, never less
    for cycle in CYCLES:
        t, v = _cycle(cycle)
        paper = trace("paper", t, v, vehicle=PRESETS["bolt_2020"])
        phys = trace("physical", t, v, vehicle=PRESETS["bolt_2020"])
        assert paper.net_kwh > phys.net_kwh
        assert paper.friction_kwh > phys.friction_kwh
        assert paper.traction_kwh == pytest.approx(phys.traction_kwh)  # same traction
