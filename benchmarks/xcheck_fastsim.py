"""Cross-check: ehmpp's energy model against NREL FASTSim 3.1 on the bundled drive cycles.

    pip install -e ".[fastsim]"         # or: pip install fastsim==3.1.0
    python benchmarks/xcheck_fastsim.py [--preset bolt_2020 ...] [--record tests/data/fastsim_3_1_0.json]

For every preset that has a FASTSim vehicle file (`FASTSIM_VEHICLES`), runs FASTSim on each
cycle in data/drive_cycles (flat, 250 W auxiliary load, 22 C ambient so the thermal files' HVAC
stays off; a trace the car cannot follow is allowed, as FASTSim's ``trace_miss_opts = Allow``)
and the project's `planner.energy.trace_energy` under both scoring models, and prints, per
cycle, wheel and battery energy side by side:

* wheel+: positive work at the wheels (Wh/km; FASTSim ``pwr_tractive`` > 0);
* net: battery terminal energy (Wh/km; FASTSim ``res.energy_out_electrical``), ours under the
  ``physical`` scoring model (regen at any deceleration, as FASTSim) and ``paper``;
* loss: battery I^2 R / efficiency loss (Wh/km; FASTSim ``res.energy_loss``);
* FS conv.: ours under FASTSim's two conventions, to show where the rest of the gap comes from:
  its effective air density (1.1728 kg/m^3) and its regen efficiency (the motor map's first
  point, 0.8736 for the Bolt, at any regen power, where ours reads the map at that power).

Nothing in the project is fitted to these numbers: the presets carry FASTSim's published
vehicle parameters and their own efficiency model. ``--record`` writes FASTSim's numbers to a
JSON file that `tests/test_fastsim_xcheck.py` pins the project against, without FASTSim.
FASTSim is an optional extra (``[fastsim]``), not a dependency of the tool or of CI.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dataclasses import replace  # noqa: E402

from planner.energy import power_split  # noqa: E402
from planner.scoring import physical, trace  # noqa: E402
from planner.vehicle import PRESETS  # noqa: E402

CYCLES_DIR = ROOT / "data" / "drive_cycles"
CYCLES = ("udds", "hwfet", "us06", "wltc_class3b")
FASTSIM_AIR_DENSITY = 1.1728  # kg/m^3, FASTSim 3.1's effective density at its 121.9 m elevation
# preset -> FASTSim 3.1.0 vehicle resource (fastsim.Vehicle.list_resources())
FASTSIM_VEHICLES = {
    "bolt_2020": "2020 Chevrolet Bolt EV thrml.yaml",
    "tesla_model3_2022": "2022 Tesla Model 3 RWD thrml.yaml",
    "nissan_leaf_2016": "2016 Nissan Leaf 30 kWh thrml.yaml",
    "renault_zoe_2022": "2022_Renault_Zoe_ZE50_R135.yaml",
}


def load_cycle(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, v) of a bundled cycle CSV."""
    d = np.loadtxt(CYCLES_DIR / f"{name}.csv", delimiter=",", skiprows=1)
    return d[:, 0], d[:, 1]


def run_fastsim(resource: str, t: np.ndarray, v: np.ndarray) -> dict[str, float]:
    """FASTSim 3.1 on one cycle: distance (m) and wheel+/net/loss energies (Wh/km)."""
    import fastsim as fsim

    cyc = fsim.Cycle.from_dict({"time_seconds": t.tolist(), "speed_meters_per_second": v.tolist()})
    params = fsim.SimParams.default().to_dict()
    params["trace_miss_opts"] = "Allow"
    sd = fsim.SimDrive(fsim.Vehicle.from_resource(resource), cyc, fsim.SimParams.from_dict(params))
    sd.walk()
    veh = sd.to_dict()["veh"]
    res = veh["pt_type"]["BEV"]["res"]["state"]
    hist = veh["history"]
    dist = float(veh["state"]["dist_meters"])
    dt = np.diff(np.asarray(hist["time_seconds"], dtype=float), prepend=0.0)
    wheel_pos = float(np.sum(np.maximum(np.asarray(hist["pwr_tractive_watts"]), 0.0) * dt))
    per_km = 1.0 / 3.6 / dist  # J -> Wh/km
    return {"distance_m": dist, "wheel_pos_wh_per_km": wheel_pos * per_km,
            "net_wh_per_km": float(res["energy_out_electrical_joules"]) * per_km,
            "battery_loss_wh_per_km": float(res["energy_loss_joules"]) * per_km}


def run_ours(preset: str, t: np.ndarray, v: np.ndarray) -> dict[str, float]:
    """The project's model on one cycle: physical and paper net, wheel+ and loss (Wh/km)."""
    phys = trace("physical", t, v, vehicle=PRESETS[preset])
    pap = trace("paper", t, v, vehicle=PRESETS[preset])
    per_km = 1e6 / phys.distance_m  # kWh -> Wh/km
    return {"distance_m": phys.distance_m, "wheel_pos_wh_per_km": phys.wheel_traction_kwh * per_km,
            "net_wh_per_km": phys.wh_per_km, "paper_net_wh_per_km": pap.wh_per_km,
            "battery_loss_wh_per_km": phys.battery_loss_kwh * per_km}


def fastsim_conventions_net(preset: str, t: np.ndarray, v: np.ndarray) -> float:
    """Our physical net Wh/km with FASTSim's air density and regen efficiency (diagnostic)."""
    veh = replace(physical.scoring_vehicle(PRESETS[preset]), air_density=FASTSIM_AIR_DENSITY)
    dt, vm = np.diff(t), 0.5 * (v[1:] + v[:-1])
    s = power_split(vm, np.diff(v) / dt, 0.0, veh)
    regen = s.regen_wheel_w * veh.transmission_efficiency * veh.motor_map_efficiency[0]
    return float(np.sum((s.traction_w + s.aux_w - regen) * dt) / 3.6 / np.sum(vm * dt))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", action="append", choices=sorted(FASTSIM_VEHICLES),
                    help="preset(s) to check (default: every preset with a FASTSim file)")
    ap.add_argument("--record", type=Path, help="write FASTSim's numbers to this JSON file")
    args = ap.parse_args(argv)
    try:
        import fastsim
    except ImportError:
        print("fastsim is not installed: pip install fastsim==3.1.0 (the [fastsim] extra)",
              file=sys.stderr)
        return 2
    warnings.filterwarnings("ignore")  # FASTSim's deprecation chatter
    presets = args.preset or list(FASTSIM_VEHICLES)
    record: dict[str, dict[str, dict[str, float]]] = {}
    print(f"FASTSim {fastsim.__version__} vs ehmpp, Wh/km (net = battery terminals; physical / "
          "paper scoring)")
    head = (f"{'preset':<18} {'cycle':<13} {'wheel+ FS':>9} {'ours':>7} {'net FS':>7} "
            f"{'physical':>8} {'ratio':>6} {'paper':>7} {'ratio':>6} {'loss FS':>7} {'ours':>6} "
            f"{'FS conv.':>8} {'ratio':>6}")
    print(head)
    print("-" * len(head))
    for preset in presets:
        record[preset] = {}
        for cyc in CYCLES:
            t, v = load_cycle(cyc)
            fs = run_fastsim(FASTSIM_VEHICLES[preset], t, v)
            ours = run_ours(preset, t, v)
            conv = fastsim_conventions_net(preset, t, v)
            record[preset][cyc] = fs
            print(f"{preset:<18} {cyc:<13} {fs['wheel_pos_wh_per_km']:9.1f} "
                  f"{ours['wheel_pos_wh_per_km']:7.1f} {fs['net_wh_per_km']:7.1f} "
                  f"{ours['net_wh_per_km']:8.1f} {ours['net_wh_per_km'] / fs['net_wh_per_km']:6.3f} "
                  f"{ours['paper_net_wh_per_km']:7.1f} "
                  f"{ours['paper_net_wh_per_km'] / fs['net_wh_per_km']:6.3f} "
                  f"{fs['battery_loss_wh_per_km']:7.2f} {ours['battery_loss_wh_per_km']:6.2f} "
                  f"{conv:8.1f} {conv / fs['net_wh_per_km']:6.3f}")
    if args.record:
        payload = {"fastsim_version": fastsim.__version__, "vehicles": FASTSIM_VEHICLES,
                   "settings": "flat, 250 W aux, 22 C, trace_miss_opts = Allow", "results": record}
        tmp = args.record.with_suffix(".tmp")
        tmp.write_text(json.dumps(payload, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        tmp.replace(args.record)
        print(f"recorded {args.record}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
