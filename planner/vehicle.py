"""EV parameters: the immutable `Vehicle`, built-in `PRESETS`, and `load_vehicle` (preset or TOML).

One `Vehicle` feeds both the planners (targets, limits, footprint) and the metrics (energy), so
the two can never disagree about the car.

Sources: mass, Cd, frontal area, Crr, motor power and battery size are the NREL FASTSim 3.1
vehicle-file values listed in /work/shared/reference/energy.md. Efficiencies are the FASTSim
battery-to-wheel (~0.875) and wheel-to-battery (~0.82) figures from the same page, held
constant (no efficiency map: see `planner.energy`). Dimensions, turning circles, top speeds
and peak regen powers are public spec-sheet / press figures, rounded; peak regen power in
particular is not published by the makers and is a "public-ish" estimate (see each preset).

The paper's three powers `p_opt_w`, `p2_w`, `p_m_w` (eq. 6-8) are free constants: the paper
gives no values. They are chosen here per preset so the derived targets are sensible (see `planner.targets`):
  * `p_opt_w`: wheel power whose power balance `F_resist(v) v = P_opt` on a flat road gives
    V_OPT ~ 20 m/s (72 km/h). About 4 % of rated motor power, where the FASTSim motor map has
    reached ~0.88 efficiency.
  * `p2_w`: wheel power of the constant-power "eco" acceleration, chosen so that
    a_acc_opt(10 m/s, flat) ~ 1.2 m/s^2 (~14 % of rated power, where the map is at ~0.93-0.94).
  * `p_m_w`: wheel power absorbed by regeneration at its best efficiency, chosen so that
    a_dec_opt(10 m/s, flat) ~ 1.3 m/s^2, inside the paper's regen band [0.5, 3] m/s^2 and well
    above the ~0.5 m/s^2 below which (VT-CPEM, energy.md) regen efficiency falls off.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from planner.errors import UserError
from planner.toml_file import read_toml

G = 9.81  # m/s^2, standard gravity (FASTSim uses 9.81)

DEFAULT_PRESET = "bolt_2020"


@dataclass(frozen=True)
class Vehicle:
    """Parameters of one battery-electric vehicle (SI units: kg, m, s, W, kWh).

    All powers named ``*_w`` are at the wheel unless stated otherwise; ``aux_power_w`` is drawn
    at the battery. Validation runs on construction: impossible values raise `UserError`
    naming the field (source = ``name``; `load_vehicle` re-labels it with the file).
    """

    name: str
    # Road load (paper eq. 1-3; FASTSim 3.1 values)
    mass_kg: float
    cd: float  # aerodynamic drag coefficient
    frontal_area_m2: float
    crr: float  # rolling resistance coefficient (the paper's mu)
    air_density: float = 1.2  # kg/m^3 at about 22 C
    # Powertrain
    motor_power_w: float = 150e3  # rated peak motor power (battery side)
    battery_kwh: float = 60.0
    drivetrain_efficiency: float = 0.875  # battery -> wheel, constant
    regen_efficiency: float = 0.82  # wheel -> battery, constant
    max_regen_power_w: float = 60e3  # peak regenerative power at the wheel
    # Regen band (paper section V: regen cannot engage below 0.5 m/s^2, provides up to 3 m/s^2)
    regen_min_decel_mps2: float = 0.5
    regen_max_decel_mps2: float = 3.0
    aux_power_w: float = 250.0  # FASTSim auxiliary load, no HVAC
    # Longitudinal limits
    max_accel_mps2: float = 3.0  # physical (traction/power) acceleration limit
    max_decel_mps2: float = 7.0  # tyre-limited braking, regen + friction brakes combined
    comfort_accel_mps2: float = 2.0
    comfort_decel_mps2: float = 3.0
    v_max_mps: float = 40.0  # top speed; also the cap of V_OPT (targets.v_opt)
    # Footprint and steering
    length_m: float = 4.5
    width_m: float = 1.8
    wheelbase_m: float = 2.7
    max_curvature: float = 0.19  # 1/m, 1 / minimum turning radius
    # The paper's free constants (eq. 6-8), see module docstring
    p_opt_w: float = 6000.0  # optimal cruise power (wheel)
    p2_w: float = 21000.0  # optimal acceleration power (wheel)
    p_m_w: float = 20000.0  # regen power of best efficiency (wheel)

    def __post_init__(self) -> None:
        _validate(self, self.name)

    # Short aliases used in docs/ARCHITECTURE.md's regen-model text.
    @property
    def regen_min_decel(self) -> float:
        """Alias of `regen_min_decel_mps2`."""
        return self.regen_min_decel_mps2

    @property
    def regen_max_decel(self) -> float:
        """Alias of `regen_max_decel_mps2`."""
        return self.regen_max_decel_mps2

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of all fields (JSON/TOML friendly)."""
        return asdict(self)


_FIELD_NAMES = tuple(f.name for f in fields(Vehicle))
_NUMERIC_FIELDS = tuple(n for n in _FIELD_NAMES if n != "name")


def _validate(v: Vehicle, source: str | Path | None) -> None:
    """Raise `UserError(source, ...)` naming the first impossible field of `v`."""

    def bad(key: str, why: str) -> UserError:
        return UserError(source, f"vehicle parameter '{key}' = {getattr(v, key)!r}: {why}")

    if not isinstance(v.name, str) or not v.name:
        raise UserError(source, "vehicle parameter 'name' must be a non-empty string")
    for key in _NUMERIC_FIELDS:
        val = getattr(v, key)
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise UserError(source, f"vehicle parameter '{key}' must be a number, got {val!r}")
        if not math.isfinite(val):
            raise bad(key, "must be finite")
    for key in ("mass_kg", "frontal_area_m2", "air_density", "motor_power_w", "battery_kwh",
                "max_accel_mps2", "max_decel_mps2", "comfort_accel_mps2", "comfort_decel_mps2",
                "v_max_mps", "length_m", "width_m", "wheelbase_m", "max_curvature",
                "p_opt_w", "p2_w", "p_m_w"):
        if getattr(v, key) <= 0:
            raise bad(key, "must be > 0")
    for key in ("cd", "crr", "max_regen_power_w", "aux_power_w", "regen_min_decel_mps2"):
        if getattr(v, key) < 0:
            raise bad(key, "must be >= 0")
    for key in ("drivetrain_efficiency", "regen_efficiency"):
        if not 0 < getattr(v, key) <= 1:
            raise bad(key, "an efficiency must be in (0, 1]")
    if v.regen_min_decel_mps2 >= v.regen_max_decel_mps2:
        raise bad("regen_min_decel_mps2",
                  f"must be < regen_max_decel_mps2 = {v.regen_max_decel_mps2!r} (regen band)")
    if v.regen_max_decel_mps2 > v.max_decel_mps2:
        raise bad("regen_max_decel_mps2", f"must be <= max_decel_mps2 = {v.max_decel_mps2!r}")
    if v.comfort_accel_mps2 > v.max_accel_mps2:
        raise bad("comfort_accel_mps2", f"must be <= max_accel_mps2 = {v.max_accel_mps2!r}")
    if v.comfort_decel_mps2 > v.max_decel_mps2:
        raise bad("comfort_decel_mps2", f"must be <= max_decel_mps2 = {v.max_decel_mps2!r}")
    if v.wheelbase_m >= v.length_m:
        raise bad("wheelbase_m", f"must be < length_m = {v.length_m!r}")
    for key in ("p_opt_w", "p2_w"):
        if getattr(v, key) > v.motor_power_w:
            raise bad(key, f"must be <= motor_power_w = {v.motor_power_w!r}")
    if v.p_m_w > v.max_regen_power_w:
        raise bad("p_m_w", f"must be <= max_regen_power_w = {v.max_regen_power_w!r}")


# Built-in presets. p_opt/p2/p_m computed from the targets described in the module docstring
# (V_OPT(flat) ~ 20 m/s, a_acc_opt(10) ~ 1.2, a_dec_opt(10) ~ 1.3 m/s^2) and rounded.
PRESETS: dict[str, Vehicle] = {
    "bolt_2020": Vehicle(
        name="bolt_2020", mass_kg=1626.1, cd=0.309, frontal_area_m2=2.397, crr=0.00777,
        motor_power_w=149.1e3, battery_kwh=66.0,
        # GM/press: Bolt EV regen up to ~70 kW (one-pedal + paddle); not an official spec.
        max_regen_power_w=70e3,
        max_accel_mps2=4.0,  # 0-60 mph in ~6.5 s (4.1 m/s^2 mean)
        v_max_mps=40.6,  # 146 km/h limited
        length_m=4.166, width_m=1.765, wheelbase_m=2.601,
        max_curvature=1 / 5.4,  # 10.8 m turning circle
        p_opt_w=6000.0,  # F_resist(20) * 20 = 6035 W
        p2_w=21000.0,  # (1626.1*1.2 + 168.4) * 10 = 21.2 kW
        p_m_w=20000.0,  # (1626.1*1.3 - 168.4) * 10 = 19.5 kW
    ),
    "tesla_model3_2022": Vehicle(
        name="tesla_model3_2022", mass_kg=1752.0, cd=0.23, frontal_area_m2=2.22, crr=0.007,
        motor_power_w=239e3, battery_kwh=54.0,
        max_regen_power_w=75e3,  # owner/press reports of ~75 kW peak regen (RWD); estimate
        max_accel_mps2=4.5,  # 0-60 mph in 5.8 s
        v_max_mps=62.5,  # 225 km/h
        length_m=4.694, width_m=1.849, wheelbase_m=2.875,
        max_curvature=1 / 5.8,  # 11.6 m turning circle
        p_opt_w=4900.0,  # F_resist(20) * 20 = 4858 W
        p2_w=22500.0,  # (1752*1.2 + 150.9) * 10 = 22.5 kW
        p_m_w=21000.0,  # (1752*1.3 - 150.9) * 10 = 21.3 kW
    ),
    "nissan_leaf_2016": Vehicle(
        name="nissan_leaf_2016", mass_kg=1636.0, cd=0.315, frontal_area_m2=2.755, crr=0.008,
        motor_power_w=80e3, battery_kwh=30.0,
        max_regen_power_w=40e3,  # estimate: regen ~half the 80 kW motor rating
        max_accel_mps2=3.0,  # 0-60 mph in ~10 s
        v_max_mps=40.0,  # 144 km/h
        length_m=4.445, width_m=1.770, wheelbase_m=2.700,
        max_curvature=1 / 5.2,  # 10.4 m turning circle
        p_opt_w=6700.0,  # F_resist(20) * 20 = 6734 W
        p2_w=21500.0,  # (1636*1.2 + 180.5) * 10 = 21.4 kW
        p_m_w=19500.0,  # (1636*1.3 - 180.5) * 10 = 19.5 kW
    ),
    "renault_zoe_2022": Vehicle(
        name="renault_zoe_2022", mass_kg=1600.0, cd=0.33, frontal_area_m2=2.512, crr=0.009,
        motor_power_w=100e3, battery_kwh=54.66,
        max_regen_power_w=45e3,  # estimate (press: ~45-50 kW with "B" mode)
        max_accel_mps2=3.0,  # 0-100 km/h in 9.5 s
        v_max_mps=38.9,  # 140 km/h
        length_m=4.087, width_m=1.787, wheelbase_m=2.588,
        max_curvature=1 / 5.28,  # 10.56 m turning circle
        p_opt_w=6800.0,  # F_resist(20) * 20 = 6805 W
        p2_w=21000.0,  # (1600*1.2 + 191.0) * 10 = 21.1 kW
        p_m_w=19000.0,  # (1600*1.3 - 191.0) * 10 = 18.9 kW
    ),
}


def preset_names() -> list[str]:
    """Names of the built-in presets, sorted."""
    return sorted(PRESETS)


def _looks_like_path(spec: str) -> bool:
    return spec.endswith(".toml") or "/" in spec or "\\" in spec or Path(spec).exists()


def load_vehicle(spec: str | Path | None = None) -> Vehicle:
    """Return a `Vehicle` from a preset name, a TOML file path, or `None` (preset bolt_2020).

    A TOML file holds top-level keys named like the `Vehicle` fields. With
    ``base = "<preset>"`` it overrides that preset's fields; without ``base`` every field except
    ``name`` (default: the file stem) must be given. Unknown keys, missing keys, wrong types,
    impossible values, unreadable or invalid TOML, unknown presets: `UserError`.
    """
    if spec is None:
        return PRESETS[DEFAULT_PRESET]
    if isinstance(spec, str) and spec in PRESETS:
        return PRESETS[spec]  # a preset name wins over a same-named file in the cwd
    if isinstance(spec, str) and not _looks_like_path(spec):
        raise UserError(spec, f"unknown vehicle preset; known presets: {', '.join(preset_names())}"
                              " (or give a path to a .toml file)")
    return _load_toml(Path(spec))


def _load_toml(path: Path) -> Vehicle:
    data = read_toml(path, "vehicle file")

    unknown = sorted(set(data) - set(_FIELD_NAMES) - {"base"})
    if unknown:
        raise UserError(path, f"unknown vehicle key(s) {', '.join(repr(k) for k in unknown)}; "
                              f"known keys: base, {', '.join(_FIELD_NAMES)}")
    base_name = data.pop("base", None)
    data.setdefault("name", path.stem)
    for key, val in data.items():  # TOML integers (mass_kg = 1800) become floats like the presets
        if key != "name" and isinstance(val, int) and not isinstance(val, bool):
            data[key] = float(val)
    try:
        if base_name is not None:
            if not isinstance(base_name, str) or base_name not in PRESETS:
                raise UserError(path, f"'base' = {base_name!r} is not a known preset; known "
                                      f"presets: {', '.join(preset_names())}")
            return replace(PRESETS[base_name], **data)
        missing = [n for n in _FIELD_NAMES if n not in data]
        if missing:
            raise UserError(path, f"missing vehicle key(s) {', '.join(missing)} "
                                  "(or set base = \"<preset>\" to override a preset)")
        return Vehicle(**data)
    except UserError as err:
        # Re-label errors raised by Vehicle validation (source = name) with the file.
        raise UserError(path, err.problem) from None
