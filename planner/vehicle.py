"""EV parameters: the immutable `Vehicle`, built-in `PRESETS`, and `load_vehicle` (preset or TOML).

One `Vehicle` feeds both the planners (targets, limits, footprint) and the metrics (energy), so
the two can never disagree about the car.

Sources: mass, Cd, frontal area, Crr, motor power, battery size, the motor efficiency map, the
transmission efficiency and the wheel inertia are the values of the NREL FASTSim 3.1.0 vehicle
files (`fastsim.Vehicle.from_resource(...)`, named at each preset; FASTSim is Apache-2.0).
Dimensions, turning circles, top speeds and peak regen powers are public spec-sheet / press
figures, rounded; peak regen power in particular is not published by the makers and is a
"public-ish" estimate (see each preset).

Efficiency models (``efficiency_model``):
  * ``"map"`` (the presets): battery -> wheel = motor efficiency at the motor's output-power
    fraction (``motor_map_power_frac`` -> ``motor_map_efficiency``, linear in between, clamped
    at the ends) times ``transmission_efficiency``; wheel -> battery the same map read at the
    fraction of the power the motor absorbs (see `planner.energy`).
  * ``"constant"``: fixed ``drivetrain_efficiency`` (battery -> wheel) and
    ``regen_efficiency`` (wheel -> battery), the model before the map (~0.875 / ~0.82).
Rotating inertia: ``num_wheels`` wheels of ``wheel_inertia_kg_m2`` on ``wheel_radius_m`` add
``n J / r^2`` to the mass in the inertial term (`Vehicle.inertial_mass_kg`).
Battery model (optional): open-circuit voltage ``battery_ocv_v`` and internal resistance
``battery_resistance_ohm`` (0 = no battery model); the I^2 R loss is reported as
``battery_loss_kwh``.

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

# Standard gravity, exact by definition (3rd CGPM 1901; ISO 80000-3). FASTSim 3.1 uses 9.8.
G = 9.80665  # m/s^2
# Dry air at 22 C and 101.325 kPa (ideal gas, R_dry = 287.05 J/(kg K)): 101325 / (287.05 *
# 295.15) = 1.196 kg/m^3; 22 C is the FASTSim / EPA dynamometer test temperature (energy.md).
# FASTSim 3.1's effective density on its cycles is 1.1728 (its default 121.9 m elevation).
AIR_DENSITY_22C = 1.196  # kg/m^3

# FASTSim 3.1.0's generic EV motor map (Leaf, Model 3 and Zoe vehicle files; energy.md):
# efficiency against the fraction of peak output power.
FASTSIM_MOTOR_MAP_FRAC = (0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)
FASTSIM_MOTOR_MAP_EFF = (0.84, 0.86, 0.88, 0.90, 0.91, 0.92, 0.94, 0.95, 0.95, 0.94, 0.93)
EFFICIENCY_MODELS = ("map", "constant")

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
    air_density: float = AIR_DENSITY_22C  # kg/m^3
    # Powertrain
    motor_power_w: float = 150e3  # peak motor output power (mechanical; FASTSim pwr_out_max)
    battery_kwh: float = 60.0
    efficiency_model: str = "constant"  # "map" or "constant" (module docstring)
    drivetrain_efficiency: float = 0.875  # battery -> wheel, "constant" model only
    regen_efficiency: float = 0.82  # wheel -> battery, "constant" model only
    motor_map_power_frac: tuple[float, ...] = FASTSIM_MOTOR_MAP_FRAC  # "map" model: output / peak
    motor_map_efficiency: tuple[float, ...] = FASTSIM_MOTOR_MAP_EFF  # "map" model: efficiency
    transmission_efficiency: float = 0.98  # "map" model, both directions (FASTSim 3.1 files)
    max_regen_power_w: float = 60e3  # peak regenerative power at the wheel
    # Rotating inertia (0 = not modelled): n J / r^2 joins the mass in the inertial term
    wheel_inertia_kg_m2: float = 0.0  # per wheel
    num_wheels: float = 4.0
    wheel_radius_m: float = 0.32
    # Battery model (optional): I^2 R loss of a cell stack of open-circuit voltage V_oc
    battery_ocv_v: float = 0.0  # open-circuit (nominal) pack voltage; 0 = no battery model
    battery_resistance_ohm: float = 0.0  # pack internal resistance; 0 = no battery model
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
        for key in ("motor_map_power_frac", "motor_map_efficiency"):  # JSON/TOML lists -> tuples
            val = getattr(self, key)
            if isinstance(val, list):
                object.__setattr__(self, key, tuple(float(x) if isinstance(x, int)
                                                    and not isinstance(x, bool) else x for x in val))
        _validate(self, self.name)

    def __hash__(self) -> int:
        # The planner's caches (`functools.lru_cache` on distance tables, V_OPT, kernel constants)
        # key on the vehicle about 20 times a cycle; the dataclass hash of 35 fields costs 1.6 us
        # each time, so it is computed once per object (not pickled: string hashes are per process).
        h = self.__dict__.get("_hash")
        if h is None:
            h = hash(tuple(getattr(self, f.name) for f in fields(self)))
            object.__setattr__(self, "_hash", h)
        return h

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_hash", None)
        return state

    @property
    def inertial_mass_kg(self) -> float:
        """Mass in the inertial term: ``mass_kg`` plus the wheels' rotating inertia n J / r^2
        (FASTSim's Bolt: 4 x 0.815 / 0.3234^2 = 31.2 kg, 1.9 % of the mass)."""
        return self.mass_kg + self.num_wheels * self.wheel_inertia_kg_m2 / self.wheel_radius_m ** 2

    @property
    def has_battery_model(self) -> bool:
        """True when the pack has an internal resistance (I^2 R losses are computed)."""
        return self.battery_resistance_ohm > 0.0

    @property
    def peak_wheel_power_w(self) -> float:
        """Largest traction power at the wheel: peak motor output through the transmission
        ("map") or through the constant drivetrain efficiency ("constant")."""
        eta = (self.transmission_efficiency if self.efficiency_model == "map"
               else self.drivetrain_efficiency)
        return self.motor_power_w * eta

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
_MAP_FIELDS = ("motor_map_power_frac", "motor_map_efficiency")
_NUMERIC_FIELDS = tuple(n for n in _FIELD_NAMES if n not in ("name", "efficiency_model") + _MAP_FIELDS)
# Keys added with the efficiency map, rotating inertia and battery model: optional in a TOML
# without ``base`` (the Vehicle defaults: constant efficiencies, no inertia, no battery model),
# so vehicle files written before them keep working.
_OPTIONAL_KEYS = ("efficiency_model", "motor_map_power_frac", "motor_map_efficiency",
                  "transmission_efficiency", "wheel_inertia_kg_m2", "num_wheels", "wheel_radius_m",
                  "battery_ocv_v", "battery_resistance_ohm", "air_density")
# Keys only one efficiency model reads: setting one in a TOML whose model ignores it is an error.
_MODEL_KEYS = {"constant": ("drivetrain_efficiency", "regen_efficiency"),
               "map": ("motor_map_power_frac", "motor_map_efficiency", "transmission_efficiency")}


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
    for key in ("drivetrain_efficiency", "regen_efficiency", "transmission_efficiency"):
        if not 0 < getattr(v, key) <= 1:
            raise bad(key, "an efficiency must be in (0, 1]")
    if v.efficiency_model not in EFFICIENCY_MODELS:
        raise bad("efficiency_model", f"must be one of {', '.join(EFFICIENCY_MODELS)}")
    _validate_map(v, bad, source)
    for key in ("wheel_inertia_kg_m2", "num_wheels", "battery_ocv_v", "battery_resistance_ohm"):
        if getattr(v, key) < 0:
            raise bad(key, "must be >= 0")
    if v.wheel_radius_m <= 0:
        raise bad("wheel_radius_m", "must be > 0")
    if v.has_battery_model and v.battery_ocv_v <= 0:
        raise bad("battery_ocv_v", "must be > 0 when battery_resistance_ohm > 0")
    if v.has_battery_model and v.battery_ocv_v ** 2 / (4 * v.battery_resistance_ohm) < 2 * (
            v.motor_power_w + v.aux_power_w):
        raise bad("battery_resistance_ohm", "the pack could not deliver twice the peak motor power "
                  "(V_oc^2 / 4R too small): check the units (ohm, volt)")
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
    if v.max_regen_power_w < v.mass_kg * v.regen_min_decel_mps2 * v.v_max_mps:
        raise bad("max_regen_power_w", "the regen band is empty below v_max_mps: regen power must "
                  "reach m * regen_min_decel_mps2 * v_max_mps = "
                  f"{v.mass_kg * v.regen_min_decel_mps2 * v.v_max_mps:.0f} W")


def _validate_map(v: Vehicle, bad, source: str | Path | None) -> None:
    """The motor map: two equally long number sequences, fractions >= 0 strictly increasing,
    efficiencies in (0, 1]."""
    xs, ys = v.motor_map_power_frac, v.motor_map_efficiency
    for key, seq in (("motor_map_power_frac", xs), ("motor_map_efficiency", ys)):
        if not isinstance(seq, tuple) or len(seq) < 2 or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                for x in seq):
            raise UserError(source, f"vehicle parameter '{key}' must be a list of at least two "
                                    f"finite numbers, got {seq!r}")
    if len(xs) != len(ys):
        raise bad("motor_map_efficiency", f"has {len(ys)} points, motor_map_power_frac has {len(xs)}")
    if xs[0] < 0 or any(b <= a for a, b in zip(xs, xs[1:])):
        raise bad("motor_map_power_frac", "must start at >= 0 and be strictly increasing")
    if not all(0 < y <= 1 for y in ys):
        raise bad("motor_map_efficiency", "every efficiency must be in (0, 1]")


# Built-in presets. p_opt/p2/p_m computed from the targets described in the module docstring
# (V_OPT(flat) ~ 20 m/s, a_acc_opt(10) ~ 1.2, a_dec_opt(10) ~ 1.3 m/s^2) and rounded.
# Every preset: FASTSim 3.1.0 vehicle file for the road load, motor peak power and map,
# transmission and wheels (4 x 0.815 kg m^2 in every file), named in the comment.

# FASTSim 3.1.0 "2020 Chevrolet Bolt EV thrml.yaml", em.eff_interp_achieved (fraction of the
# 149.14 kW peak output -> efficiency).
BOLT_MOTOR_MAP_EFF = (0.8736, 0.8943, 0.9151, 0.9358, 0.9462, 0.9565, 0.9772, 0.9876, 0.9876,
                      0.9772, 0.9669)
# Bolt pack: 96 cell groups in series (3p96s, 288 LG Chem cells), 350 V nominal (GM Bolt EV
# specifications). Internal resistance fitted to the same FASTSim file's battery efficiency at
# 1C discharge and 23 C (0.9786 = V_t / V_oc at 66 kW): R = 0.0388 ohm; the I^2 R model then
# gives 0.998 / 0.979 / 0.933 / 0.881 one-way at 0.1 / 1 / 3 / 5 C against FASTSim's
# 0.998 / 0.978 / 0.927 / 0.864, and 0.980 charging at 1C against 0.979.
BOLT_OCV_V = 350.0
BOLT_RESISTANCE_OHM = 0.0388

PRESETS: dict[str, Vehicle] = {
    "bolt_2020": Vehicle(  # FASTSim: "2020 Chevrolet Bolt EV thrml.yaml"
        name="bolt_2020", mass_kg=1626.1, cd=0.309, frontal_area_m2=2.397, crr=0.00777,
        motor_power_w=149.14e3, battery_kwh=66.0,
        efficiency_model="map", motor_map_efficiency=BOLT_MOTOR_MAP_EFF,
        transmission_efficiency=0.98,
        wheel_inertia_kg_m2=0.815, num_wheels=4.0, wheel_radius_m=0.3234,
        battery_ocv_v=BOLT_OCV_V, battery_resistance_ohm=BOLT_RESISTANCE_OHM,
        # GM/press: Bolt EV regen up to ~70 kW (one-pedal + paddle); not an official spec.
        # (FASTSim lets the 149 kW motor regenerate at full power.)
        max_regen_power_w=70e3,
        max_accel_mps2=4.0,  # 0-60 mph in ~6.5 s (4.1 m/s^2 mean)
        v_max_mps=40.6,  # 146 km/h limited
        length_m=4.166, width_m=1.765, wheelbase_m=2.601,
        max_curvature=1 / 5.4,  # 10.8 m turning circle
        p_opt_w=6000.0,  # F_resist(20) * 20 = 5990 W
        p2_w=21000.0,  # (1657.3*1.2 + 167.7) * 10 = 21.6 kW
        p_m_w=20000.0,  # (1657.3*1.3 - 167.7) * 10 = 19.9 kW
    ),
    "tesla_model3_2022": Vehicle(  # FASTSim: "2022 Tesla Model 3 RWD thrml.yaml"
        name="tesla_model3_2022", mass_kg=1752.0, cd=0.23, frontal_area_m2=2.22, crr=0.007,
        motor_power_w=239e3, battery_kwh=54.0,
        efficiency_model="map", transmission_efficiency=0.98,  # FASTSim generic map
        wheel_inertia_kg_m2=0.815, num_wheels=4.0, wheel_radius_m=0.33435,
        max_regen_power_w=75e3,  # owner/press reports of ~75 kW peak regen (RWD); estimate
        max_accel_mps2=4.5,  # 0-60 mph in 5.8 s
        v_max_mps=62.5,  # 225 km/h
        length_m=4.694, width_m=1.849, wheelbase_m=2.875,
        max_curvature=1 / 5.8,  # 11.6 m turning circle
        p_opt_w=4900.0,  # F_resist(20) * 20 = 4858 W
        p2_w=22500.0,  # (1752*1.2 + 150.9) * 10 = 22.5 kW
        p_m_w=21000.0,  # (1752*1.3 - 150.9) * 10 = 21.3 kW
    ),
    "nissan_leaf_2016": Vehicle(  # FASTSim: "2016 Nissan Leaf 30 kWh thrml.yaml"
        name="nissan_leaf_2016", mass_kg=1636.0, cd=0.315, frontal_area_m2=2.755, crr=0.008,
        motor_power_w=80e3, battery_kwh=30.0,
        efficiency_model="map", transmission_efficiency=0.98,  # FASTSim generic map
        wheel_inertia_kg_m2=0.815, num_wheels=4.0, wheel_radius_m=0.336,
        max_regen_power_w=40e3,  # estimate: regen ~half the 80 kW motor rating
        max_accel_mps2=3.0,  # 0-60 mph in ~10 s
        v_max_mps=40.0,  # 144 km/h
        length_m=4.445, width_m=1.770, wheelbase_m=2.700,
        max_curvature=1 / 5.2,  # 10.4 m turning circle
        p_opt_w=6700.0,  # F_resist(20) * 20 = 6734 W
        p2_w=21500.0,  # (1636*1.2 + 180.5) * 10 = 21.4 kW
        p_m_w=19500.0,  # (1636*1.3 - 180.5) * 10 = 19.5 kW
    ),
    "renault_zoe_2022": Vehicle(  # FASTSim: "2022_Renault_Zoe_ZE50_R135.yaml"
        name="renault_zoe_2022", mass_kg=1600.0, cd=0.33, frontal_area_m2=2.512, crr=0.009,
        motor_power_w=100e3, battery_kwh=54.66,
        # FASTSim generic map; the FASTSim file's transmission efficiency is 0.92
        efficiency_model="map", transmission_efficiency=0.92,
        wheel_inertia_kg_m2=0.815, num_wheels=4.0, wheel_radius_m=0.31045,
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
    ``name`` (default: the file stem) and the optional powertrain keys (efficiency model, motor
    map, transmission, wheel inertia, battery model, air density: the `Vehicle` defaults) must
    be given. Without its own ``efficiency_model``, a file setting a key the inherited model
    does not read (``drivetrain_efficiency`` over a "map" preset, ``motor_map_*`` over
    "constant") is an error, so a file written for the constant-efficiency model is not
    silently ignored. Unknown keys, missing keys, wrong types,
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
        import difflib

        near = sorted({m for k in unknown for m in difflib.get_close_matches(k, ("base", *_FIELD_NAMES), n=2)})
        raise UserError(path, f"unknown vehicle key(s) {', '.join(repr(k) for k in unknown)}"
                              + (f"; did you mean {', '.join(near)}?" if near else "")
                              + " (every key: `ehmpp vehicle bolt_2020 --json`)")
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
            veh = replace(PRESETS[base_name], **data)
        else:
            missing = [n for n in _FIELD_NAMES if n not in data and n not in _OPTIONAL_KEYS]
            if missing:
                raise UserError(path, f"missing vehicle key(s) {', '.join(missing)} "
                                      "(or set base = \"<preset>\" to override a preset)")
            veh = Vehicle(**data)
    except UserError as err:
        # Re-label errors raised by Vehicle validation (source = name) with the file.
        raise UserError(path, err.problem) from None
    for model, keys in _MODEL_KEYS.items():  # the model came from the base or the default
        ignored = [k for k in keys if k in data and veh.efficiency_model != model
                   and "efficiency_model" not in data]
        if ignored:
            raise UserError(path, f"vehicle key '{ignored[0]}' is only read by efficiency_model = "
                                  f"\"{model}\", this vehicle uses \"{veh.efficiency_model}\" "
                                  f"(set efficiency_model = \"{model}\" to use it)")
    return veh
