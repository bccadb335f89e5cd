"""The boat config: the shipped values against Table 1.1 and sec. 3.4, and errors naming field and file.

Most edits go to a copy of ``test_boat_thesis.toml``, the shipped boat in the thesis's model, which
holds every field the loader knows (the Isherwood fit, the panel air drag, the thrust scale)."""

import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from taichi_ocean.config import ConfigError
from vessel.config import BOATS_DIR, DEFAULT_BOAT_TOML, load_boat_config

THESIS_BOAT = BOATS_DIR / "test_boat_thesis.toml"


@pytest.fixture
def toml_copy(tmp_path: Path) -> Path:
    """A copy of the thesis-model TOML in a temporary directory, for editing (its mesh path is
    edited to stay valid)."""
    target = tmp_path / "boat.toml"
    shutil.copy(THESIS_BOAT, target)
    return target


def test_a_copy_of_the_shipped_boat_with_its_propulsion_file_loads(tmp_path: Path):
    """The shipped TOML names its propulsion file and mesh relative to itself."""
    target = tmp_path / "boat.toml"
    shutil.copy(DEFAULT_BOAT_TOML, target)
    with pytest.raises(ConfigError, match=r"propulsion.*ips_d6.toml.*not found"):
        load_boat_config(target)
    shutil.copy(BOATS_DIR / "ips_d6.toml", tmp_path / "ips_d6.toml")
    assert len(load_boat_config(target).propulsion_configs()) == 2


def _edit(path: Path, pattern: str, replacement: str) -> None:
    text = path.read_text()
    new, count = re.subn(pattern, replacement, text, count=1, flags=re.MULTILINE)
    assert count == 1, f"pattern {pattern!r} not found"
    path.write_text(new)


def test_shipped_boat_matches_thesis_table_1_1_and_sec_3_4_1():
    boat = load_boat_config()
    assert (boat.mass_kg, boat.loa_m, boat.beam_m, boat.depth_m) == (15000.0, 15.0, 5.173, 2.658)
    assert len(boat.drives) == 2
    for drive in boat.drives:
        assert drive.max_rpm == 3500.0
        assert drive.max_angle_rad == pytest.approx(math.pi / 6)  # 30 deg
        assert drive.position_m[0] < 0.0  # at the stern
    port, starboard = boat.drives
    assert port.position_m[1] == -starboard.position_m[1] > 0.0  # mirror pair, port = +y
    assert boat.hydro.rho_water == 1027.0 and boat.hydro.nu_water == 1e-6
    # Isherwood's table carries the air load alone; the thesis model has eq. 3.5's panels (C_air 0.85)
    assert (
        boat.air.rho_air == 1.225 and boat.air.C_air == 0.0 and boat.air.isherwood_model == "table"
    )
    assert load_boat_config(THESIS_BOAT).air.C_air == 0.85
    assert boat.wind.turbulence_factor == 0.05
    assert boat.hull_mesh_path.is_file()


def test_edge_units_convert_to_si():
    boat = load_boat_config()
    assert boat.top_speed_ms == pytest.approx(boat.top_speed_kn * 1852.0 / 3600.0, rel=1e-12)
    assert boat.wind.mean_speed_ms == pytest.approx(5.0 * 1852.0 / 3600.0)
    assert boat.wind.direction_noise_std_rad == pytest.approx(math.radians(2.0))
    assert boat.drives[0].angle_slew_rad_s == pytest.approx(math.radians(20.0))


def test_thrust_table_interpolates_linearly_and_scales():
    drive = load_boat_config(THESIS_BOAT).drives[0]
    rpm_tab, n_tab = drive.thrust_curve_rpm, drive.thrust_curve_n
    mid = 0.5 * (rpm_tab[3] + rpm_tab[4])
    assert drive.thrust_n(mid) == pytest.approx(0.5 * (n_tab[3] + n_tab[4]) * drive.thrust_scale)
    assert drive.thrust_n(drive.max_rpm) == pytest.approx(n_tab[-1] * drive.thrust_scale)
    # Astern: the same magnitude times the reverse factor, opposite sign.
    assert drive.thrust_n(-mid) == pytest.approx(-drive.reverse_thrust_factor * drive.thrust_n(mid))
    # The shipped table follows its stated assumption T = K_T rho (rpm / 60 / 1.9)^2 D^4.
    k_t, rho, gear, diameter = 0.35, 1027.0, 1.9, 0.45
    expected = k_t * rho * (np.asarray(rpm_tab) / 60.0 / gear) ** 2 * diameter**4
    np.testing.assert_allclose(n_tab, expected, atol=0.1)


def test_mesh_path_is_relative_to_the_toml_file(toml_copy: Path):
    _edit(toml_copy, r"^hull_mesh = .*$", 'hull_mesh = "meshes/other.stl"')
    boat = load_boat_config(toml_copy)
    assert boat.hull_mesh_path == (toml_copy.parent / "meshes" / "other.stl").resolve()


@pytest.mark.parametrize(
    "pattern, replacement, field",
    [
        (r"^mass_kg = .*$", "mass_kg = -15000.0", "mass_kg"),
        (r"^beam_m = .*$", "", "beam_m"),  # missing
        (r"^rho_water = .*$", 'rho_water = "salty"', "hydro.rho_water"),
        (r"^C_PD1 = .*$", "C_PD1 = -1.0", "C_PD1"),
        (r"^top_speed_kn = .*$", "top_speed_knots = 30.0", "top_speed_knots"),  # unknown
        (r"^thrust_curve_n = .*$", "thrust_curve_n = [0.0, 1.0]", "thrust_curve"),
        (r"^max_rpm = .*$", "max_rpm = 9000.0", "thrust_curve_rpm"),  # table stops short
        (r"^inertia_kgm2 = .*$", "inertia_kgm2 = [1.0, 1.0, 5.0]", "inertia_kgm2"),
        (r"^isherwood_cx = \[[^\]]*\]", "isherwood_cx = [1.0, 2.0]", "isherwood_cx"),
        (r"^C_air = .*$", 'C_air = 0.85\nisherwood_model = "1972"', "isherwood_model"),
        (r"^C_air = .*$", 'C_air = 0.85\nisherwood_model = "table"', "isherwood_cx"),
        (
            r"^direction_gust_fraction = .*$",
            "direction_gust_fraction = 1.5",
            "direction_gust_fraction",
        ),
    ],
)
def test_bad_field_error_names_field_and_file(toml_copy, pattern, replacement, field):
    _edit(toml_copy, pattern, replacement)
    with pytest.raises(ConfigError) as info:
        load_boat_config(toml_copy)
    message = str(info.value)
    assert str(toml_copy) in message
    assert field in message


def test_nested_drive_errors_name_the_drive(toml_copy: Path):
    _edit(toml_copy, r"^max_angle_deg = .*$", "max_angle_deg = 0.0")
    with pytest.raises(ConfigError, match=r"drives\[0\].*max_angle_deg"):
        load_boat_config(toml_copy)


def test_missing_file_and_bad_toml(tmp_path: Path):
    with pytest.raises(ConfigError, match="not found"):
        load_boat_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("mass_kg = = 3\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*invalid TOML"):
        load_boat_config(bad)


def test_a_boat_with_the_1972_table_loads_from_toml(toml_copy: Path):
    """The [air] lines of a boat whose air loads Isherwood's table carries alone."""
    for name in ("isherwood_cx", "isherwood_cy", "isherwood_cn"):
        _edit(toml_copy, rf"^{name} = \[[^\]]*\]\n", "")
    _edit(toml_copy, r"^isherwood_side_range_deg = .*\n", "")
    _edit(toml_copy, r"^C_air = .*$", 'C_air = 0.0\nisherwood_model = "table"')
    air = load_boat_config(toml_copy).air
    assert air.isherwood_model == "table" and air.C_air == 0.0 and air.isherwood_cx == ()
    _edit(toml_copy, r"^C_air = .*$", "C_air = 0.85")
    with pytest.raises(ConfigError, match="C_air must be 0"):
        load_boat_config(toml_copy)
