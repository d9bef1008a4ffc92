"""Vehicle parameters: presets, immutability, TOML loading and every kind of bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from planner.errors import UserError
from planner.vehicle import PRESETS, Vehicle, load_vehicle


def _write(tmp_path: Path, text: str, name: str = "car.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_default_is_bolt_with_public_parameters() -> None:
    v = load_vehicle(None)
    assert v is PRESETS["bolt_2020"]
    assert (v.mass_kg, v.cd, v.frontal_area_m2, v.crr) == (1626.1, 0.309, 2.397, 0.00777)
    assert v.motor_power_w == 149.14e3 and v.battery_kwh == 66.0
    assert v.air_density == 1.196 and v.aux_power_w == 250.0
    assert v.regen_min_decel_mps2 == 0.5 and v.regen_max_decel_mps2 == 3.0
    assert v.regen_min_decel == 0.5 and v.regen_max_decel == 3.0  # aliases
    assert v.efficiency_model == "map" and v.transmission_efficiency == 0.98
    assert v.motor_map_power_frac == (0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)
    assert v.motor_map_efficiency == (0.8736, 0.8943, 0.9151, 0.9358, 0.9462, 0.9565, 0.9772,
                                      0.9876, 0.9876, 0.9772, 0.9669)
    assert (v.wheel_inertia_kg_m2, v.num_wheels, v.wheel_radius_m) == (0.815, 4.0, 0.3234)
    assert (v.battery_ocv_v, v.battery_resistance_ohm) == (350.0, 0.0388) and v.has_battery_model
    assert v.drivetrain_efficiency == 0.875 and v.regen_efficiency == 0.82  # "constant" model


def test_presets_include_the_four_reference_cars() -> None:
    assert {"bolt_2020", "tesla_model3_2022", "nissan_leaf_2016", "renault_zoe_2022"} <= set(PRESETS)
    assert PRESETS["tesla_model3_2022"].cd == 0.23
    assert PRESETS["nissan_leaf_2016"].frontal_area_m2 == 2.755
    assert PRESETS["renault_zoe_2022"].battery_kwh == 54.66
    for name, v in PRESETS.items():
        assert v.name == name
        assert load_vehicle(name) is v


def test_vehicle_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PRESETS["bolt_2020"].mass_kg = 1.0  # type: ignore[misc]


def test_toml_base_override(tmp_path: Path) -> None:
    p = _write(tmp_path, 'base = "bolt_2020"\nmass_kg = 1800\naux_power_w = 1000.0\n', "heavy.toml")
    v = load_vehicle(p)
    assert v.mass_kg == 1800 and isinstance(v.mass_kg, float) and v.aux_power_w == 1000.0
    assert v.name == "heavy"  # file stem
    assert v.cd == 0.309  # inherited
    assert load_vehicle(str(p)) == v  # str path works too


def test_toml_full_without_base(tmp_path: Path) -> None:
    fields = PRESETS["nissan_leaf_2016"].to_dict()
    fields["name"] = "my_leaf"
    text = "\n".join(f'{k} = "{v}"' if isinstance(v, str) else
                     f"{k} = {list(v)!r}" if isinstance(v, tuple) else f"{k} = {v!r}"
                     for k, v in fields.items())
    v = load_vehicle(_write(tmp_path, text))
    assert v == dataclasses.replace(PRESETS["nissan_leaf_2016"], name="my_leaf")


@pytest.mark.parametrize("body, key", [
    ("mass_kgg = 1700", "mass_kgg"),
    ("mass_kg = -5.0", "mass_kg"),
    ("drivetrain_efficiency = 1.2", "drivetrain_efficiency"),
    ("regen_efficiency = 0.0", "regen_efficiency"),
    ("regen_min_decel_mps2 = 3.0", "regen_min_decel_mps2"),
    ("frontal_area_m2 = 0", "frontal_area_m2"),
    ('mass_kg = "heavy"', "mass_kg"),
    ("cd = -0.1", "cd"),
    ("p_m_w = 1e6", "p_m_w"),
    ("wheelbase_m = 9.0", "wheelbase_m"),
    ("drivetrain_efficiency = 0.9", "drivetrain_efficiency"),  # the base uses the map
    ('efficiency_model = "constant"\nmotor_map_efficiency = [0.9, 0.9]', "motor_map_efficiency"),
    ('efficiency_model = "magic"', "efficiency_model"),
    ("motor_map_power_frac = [0, 0.5, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.97, 1]",
     "motor_map_power_frac"),
    ("motor_map_power_frac = [-0.1, 0.02, 0.04, 0.06, 0.08, 0.1, 0.2, 0.4, 0.6, 0.8, 1]",
     "motor_map_power_frac"),
    ("motor_map_efficiency = [0.9, 0.9]", "motor_map_efficiency"),  # 2 points for 11 fractions
    ("motor_map_efficiency = [0.8, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 1.2]",
     "motor_map_efficiency"),
    ("motor_map_efficiency = [0, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9]",
     "motor_map_efficiency"),
    ('motor_map_efficiency = "high"', "motor_map_efficiency"),
    ("transmission_efficiency = 1.01", "transmission_efficiency"),
    ("wheel_inertia_kg_m2 = -1", "wheel_inertia_kg_m2"),
    ("wheel_radius_m = 0", "wheel_radius_m"),
    ("battery_ocv_v = 0", "battery_ocv_v"),
    ("battery_resistance_ohm = 5.0", "battery_resistance_ohm"),
    ("max_regen_power_w = 25000.0\np_m_w = 20000.0", "max_regen_power_w"),
])
def test_toml_bad_values_name_the_key_and_the_file(tmp_path: Path, body: str, key: str) -> None:
    p = _write(tmp_path, f'base = "bolt_2020"\n{body}\n')
    with pytest.raises(UserError) as err:
        load_vehicle(p)
    assert err.value.source == str(p)
    assert key in err.value.problem
    assert str(p) in err.value.one_line() and "\n" not in err.value.one_line()


def test_toml_written_before_the_map_still_loads(tmp_path: Path) -> None:
    # a full file with only the pre-map keys: constant efficiencies, no inertia, no battery model
    old = {k: val for k, val in PRESETS["nissan_leaf_2016"].to_dict().items()
           if k not in ("efficiency_model", "motor_map_power_frac", "motor_map_efficiency",
                        "transmission_efficiency", "wheel_inertia_kg_m2", "num_wheels",
                        "wheel_radius_m", "battery_ocv_v", "battery_resistance_ohm", "name")}
    v = load_vehicle(_write(tmp_path, "\n".join(f"{k} = {val!r}" for k, val in old.items())))
    assert v.efficiency_model == "constant" and v.inertial_mass_kg == v.mass_kg
    assert not v.has_battery_model and v.drivetrain_efficiency == 0.875


def test_toml_constant_model_and_own_map(tmp_path: Path) -> None:
    v = load_vehicle(_write(tmp_path, 'base = "bolt_2020"\nefficiency_model = "constant"\n'
                                      "drivetrain_efficiency = 0.9\n"))
    assert v.efficiency_model == "constant" and v.drivetrain_efficiency == 0.9
    v = load_vehicle(_write(tmp_path, 'base = "bolt_2020"\nmotor_map_power_frac = [0, 0.5, 1]\n'
                                      "motor_map_efficiency = [0.8, 0.95, 0.9]\n"))
    assert v.motor_map_power_frac == (0.0, 0.5, 1.0) and v.motor_map_efficiency == (0.8, 0.95, 0.9)


def test_vehicle_from_json_lists() -> None:
    # run.json stores the map as lists; Vehicle(**dict) turns them back into tuples
    import json
    d = json.loads(json.dumps(PRESETS["bolt_2020"].to_dict()))
    assert Vehicle(**d) == PRESETS["bolt_2020"]


def test_toml_missing_keys_without_base(tmp_path: Path) -> None:
    with pytest.raises(UserError) as err:
        load_vehicle(_write(tmp_path, "mass_kg = 1500\n"))
    assert "missing" in err.value.problem and "cd" in err.value.problem


def test_toml_unknown_base(tmp_path: Path) -> None:
    with pytest.raises(UserError) as err:
        load_vehicle(_write(tmp_path, 'base = "delorean"\n'))
    assert "delorean" in err.value.problem and "bolt_2020" in err.value.problem


def test_invalid_toml_names_the_file(tmp_path: Path) -> None:
    p = _write(tmp_path, "mass_kg = = 3\n")
    with pytest.raises(UserError) as err:
        load_vehicle(p)
    assert err.value.source == str(p) and "invalid TOML" in err.value.problem


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(UserError) as err:
        load_vehicle(tmp_path / "absent.toml")
    assert "not found" in err.value.problem


def test_unknown_preset_lists_known_presets() -> None:
    with pytest.raises(UserError) as err:
        load_vehicle("nosuch")
    assert err.value.source == "nosuch"
    for name in PRESETS:
        assert name in err.value.problem


def test_direct_construction_validates() -> None:
    with pytest.raises(UserError) as err:
        Vehicle(name="x", mass_kg=1500, cd=0.3, frontal_area_m2=2.2, crr=0.01,
                regen_min_decel_mps2=2.0, regen_max_decel_mps2=1.0)
    assert "regen_min_decel_mps2" in err.value.problem


def test_preset_name_wins_over_same_named_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "bolt_2020").write_text("not toml = = =", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    assert load_vehicle("bolt_2020") is PRESETS["bolt_2020"]
