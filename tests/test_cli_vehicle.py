"""`ehmpp vehicle` end to end, as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from planner.energy import resist_force
from planner.vehicle import PRESETS


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", "vehicle", *args],
                          capture_output=True, text=True, timeout=900)  # hang guard only


def test_json_default_vehicle() -> None:
    r = _run("--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["vehicle"]["name"] == "bolt_2020" and out["vehicle"]["mass_kg"] == 1626.1
    tg = out["targets"]
    v = tg["v_opt_mps"]["flat"]
    assert 15 <= v <= 25
    assert float(resist_force(v, 0.0, PRESETS["bolt_2020"])) * v == pytest.approx(6000.0, rel=1e-6)
    assert tg["v_opt_mps"]["+5%"] < v < tg["v_opt_mps"]["-5%"]
    assert set(tg["a_acc_opt_mps2"]) == {"5", "10", "15", "20", "25"}
    assert all(0.5 <= x <= 3.0 for x in tg["a_dec_opt_mps2"].values())
    assert tg["d1_m"] > tg["d2_m"] > 0


def test_text_output_and_toml_file(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text('base = "renault_zoe_2022"\naux_power_w = 900\n', encoding="utf-8")
    r = _run(str(p))
    assert r.returncode == 0, r.stderr
    assert "vehicle mine" in r.stdout and "V_OPT" in r.stdout and "d1" in r.stdout
    assert "900" in r.stdout


def test_list_presets() -> None:
    r = _run("--list", "--json")
    assert r.returncode == 0
    assert set(json.loads(r.stdout)["presets"]) == set(PRESETS)


@pytest.mark.parametrize("args, needle", [(("nosuch",), "bolt_2020"),
                                          (("nope/absent.toml",), "not found")])
def test_user_errors_one_line_exit_2(args: tuple[str, ...], needle: str) -> None:
    r = _run(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert lines[0].startswith("ehmpp: error:") and needle in lines[0]
    assert r.stdout == ""


def test_bad_toml_key_exit_2(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('base = "bolt_2020"\nregen_efficiency = 1.5\n', encoding="utf-8")
    r = _run(str(p))
    assert r.returncode == 2
    assert str(p) in r.stderr and "regen_efficiency" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
