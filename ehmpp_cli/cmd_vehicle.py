"""`ehmpp vehicle`: show a vehicle's parameters and the energy targets derived from them."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any, Optional

import typer

if TYPE_CHECKING:  # the planner (numpy, scipy) is imported when the command runs, not with the CLI
    from planner.vehicle import Vehicle

_SPEEDS = (5.0, 10.0, 15.0, 20.0, 25.0)
_GRADES = {"flat": 0.0, "+5%": 0.05, "-5%": -0.05}
_STOP_FROM = 15.0


def derived_targets(veh: Vehicle) -> dict[str, Any]:
    """The derived targets shown by the command, as plain floats."""
    from planner.targets import a_acc_opt, a_dec_max, a_dec_opt, stop_distances, v_opt

    d1, d2 = stop_distances(_STOP_FROM, veh)
    return {
        "v_opt_mps": {k: v_opt(veh, g) for k, g in _GRADES.items()},
        "a_acc_opt_mps2": {f"{v:g}": a_acc_opt(v, veh) for v in _SPEEDS},
        "a_dec_opt_mps2": {f"{v:g}": a_dec_opt(v, veh) for v in _SPEEDS},
        "a_dec_max_mps2": {f"{v:g}": a_dec_max(v, veh) for v in _SPEEDS},
        "stop_from_mps": _STOP_FROM,
        "d1_m": d1,
        "d2_m": d2,
    }


def _text(veh: Vehicle, targets: dict[str, Any]) -> str:
    lines = [f"vehicle {veh.name}", "", "parameters:"]
    width = max(len(k) for k in veh.to_dict())
    for key, val in veh.to_dict().items():
        if key != "name":
            shown = (" ".join(f"{x:g}" for x in val) if isinstance(val, (tuple, list))
                     else val if isinstance(val, str) else f"{val:g}")
            lines.append(f"  {key:<{width}}  {shown}")
    lines += ["", "derived targets (flat road unless stated):"]
    lines.append("  V_OPT  " + "   ".join(
        f"{k}: {v:.2f} m/s ({v * 3.6:.1f} km/h)" for k, v in targets["v_opt_mps"].items()))
    lines.append("  speed m/s      " + "".join(f"{v:>8g}" for v in _SPEEDS))
    for label, key in (("a_acc_opt m/s^2", "a_acc_opt_mps2"), ("a_dec_opt m/s^2", "a_dec_opt_mps2"),
                       ("a_dec_max m/s^2", "a_dec_max_mps2")):
        lines.append(f"  {label:<15}" + "".join(f"{x:>8.3f}" for x in targets[key].values()))
    lines.append(f"  from {targets['stop_from_mps']:g} m/s to a stop: d1 (at a_dec_opt) = "
                 f"{targets['d1_m']:.1f} m, d2 (at a_dec_max) = {targets['d2_m']:.1f} m")
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    """Add the `vehicle` command to `app`."""

    @app.command(
        "vehicle",
        help=(
            "Show a vehicle's parameters and derived energy targets (V_OPT, optimal "
            "acceleration/deceleration, stop distances d1/d2).\n\n"
            "PRESET|FILE.toml is a preset name or a .toml file (keys named like the parameters; "
            "`base = \"bolt_2020\"` overrides a preset). Default: bolt_2020.\n\n"
            "Example: ehmpp vehicle tesla_model3_2022 --json"
        ),
    )
    def _cmd(
        spec: Optional[str] = typer.Argument(None, metavar="PRESET|FILE.toml",
                                             help="Preset name or TOML file (default bolt_2020)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
        list_presets: bool = typer.Option(False, "--list", help="List the built-in presets."),
    ) -> None:
        from planner.vehicle import PRESETS, load_vehicle, preset_names

        if list_presets:
            if as_json:
                typer.echo(json.dumps({"presets": preset_names()}))
            else:
                for name in preset_names():
                    p = PRESETS[name]
                    typer.echo(f"{name:<20} {p.mass_kg:g} kg, Cd {p.cd:g}, "
                               f"{p.motor_power_w / 1e3:g} kW, {p.battery_kwh:g} kWh")
            return
        veh = load_vehicle(spec)
        targets = derived_targets(veh)
        if as_json:
            typer.echo(json.dumps({"vehicle": veh.to_dict(), "targets": targets}))
        else:
            typer.echo(_text(veh, targets))
