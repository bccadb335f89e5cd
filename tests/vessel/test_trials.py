"""`ap trials`: the sea-trial manoeuvres against references computed here from the raw motion.

The turning circle's radius is held to a least-squares circle through the simulated positions (a
fit independent of the trial's U / r); port and starboard must mirror (the hull, the drives and the
calm sea are symmetric); the top speed at max rpm is the one the drives were calibrated to
(`vessel.calibrate`); a heavier load case is slower; the zig-zag reverses at its heading change.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cli import main
from taichi_ocean.units import deg_to_rad
from vessel.config import load_boat_config
from vessel.trials import manoeuvres as m

ANGLE_DEG = 10.0


THESIS_BOAT = Path(__file__).resolve().parents[2] / "vessel" / "boats" / "test_boat_thesis.toml"
"""The shipped boat in the thesis's model: an rpm table scaled to 30 kn."""


@pytest.fixture(scope="module")
def boat():
    return m.trial_boat(load_boat_config())


@pytest.fixture(scope="module")
def turns(boat):
    return {row.side: row for row in m.turning(boat, [ANGLE_DEG])}


def _circle_radius(xy: np.ndarray) -> float:
    """Kasa's algebraic least-squares circle through (N, 2) points: its radius."""
    a = np.column_stack((2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))))
    b = (xy**2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(a, b, rcond=None)[0]
    return float(math.sqrt(c + cx * cx + cy * cy))


def assert_turns_mirror(turns, rel=0.02):
    """Port and starboard rows of one drive angle agree in every steady figure within ``rel``."""
    port, starboard = turns["port"], turns["starboard"]
    for field in ("speed_mps", "yaw_rate_deg_s", "drift_deg", "heel_deg", "radius_m",
                  "advance_m", "tactical_diameter_m"):  # fmt: skip
        a, b = getattr(port, field), getattr(starboard, field)
        assert a == pytest.approx(b, rel=rel), field


def test_port_and_starboard_turns_mirror_within_2_percent(turns):
    assert_turns_mirror(turns)
    starboard = turns["starboard"]
    # a planing hull heels into the turn, with the bow inside it
    assert starboard.heel_deg > 0 and starboard.drift_deg > 0


@pytest.mark.slow
def test_the_steady_radius_is_the_circle_the_boat_sails(boat, turns):
    cfg = m.load_trial_config()
    run = m._Run(boat, 1)
    rpm = boat.drives[0].max_rpm
    run.start(boat.top_speed_ms, rpm)
    run.command(rpm, 0.0)
    run.record(cfg.approach_s)
    run.command(rpm, deg_to_rad(ANGLE_DEG))
    rec = run.record(cfg.turn_s)[:, 0]
    steady = rec[-run.steps(cfg.steady_window_s) :, :2]
    assert _circle_radius(steady) == pytest.approx(turns["starboard"].radius_m, rel=0.02)
    # the tactical diameter lies between one and two steady diameters plus the advance's overshoot
    row = turns["starboard"]
    assert 2 * row.radius_m < row.tactical_diameter_m < 2 * row.radius_m + row.advance_m


@pytest.mark.slow
def test_full_rpm_reaches_the_calibrated_top_speed_and_a_heavier_boat_is_slower():
    """The thesis-model boat on its own mesh, the one `vessel.calibrate` sets the thrust scale on
    (the trials default to certification's coarser panelling)."""
    from vessel.hull import load_hull

    boat = m.trial_boat(load_boat_config(THESIS_BOAT))

    rpm = boat.drives[0].max_rpm
    own = load_hull(boat.hull_mesh_path)
    light = m.speed_power(boat, [rpm], hull=own)[0]
    assert light.steady
    assert light.speed_mps == pytest.approx(boat.top_speed_ms, rel=0.01)
    assert light.resistance_n == pytest.approx(sum(d.thrust_n(rpm) for d in boat.drives))
    # Newton at the steady state: the parts of the resistance add up to the horizontal thrust
    parts = sum(light.drag_breakdown_n.values())
    horizontal = light.thrust_n * math.cos(math.radians(light.trim_deg))
    assert parts == pytest.approx(horizontal, rel=0.02)
    heavy = m.speed_power(
        m.trial_boat(load_boat_config(THESIS_BOAT), 1.2 * boat.mass_kg), [rpm], hull=own
    )[0]
    assert heavy.speed_mps < light.speed_mps


def test_load_case_scales_mass_and_inertia_and_refuses_nonsense(boat):
    heavy = m.trial_boat(load_boat_config(), 18000.0)
    assert heavy.mass_kg == 18000.0
    np.testing.assert_allclose(
        np.array(heavy.inertia_kgm2) / np.array(boat.inertia_kgm2), 18000.0 / boat.mass_kg
    )
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="mass"):
            m.trial_boat(boat, bad)
    with pytest.raises(ValueError, match="drive angles"):
        m.turning(boat, [0.0])


@pytest.mark.slow
def test_zigzag_reverses_at_its_heading_change_and_overshoots(boat):
    (row,) = m.zigzag(boat, [ANGLE_DEG])
    assert 0.0 < row.first_overshoot_deg < 90.0 and 0.0 < row.second_overshoot_deg < 90.0
    assert 0.0 < row.initial_turning_time_s < row.period_s
    # the first reversal comes when the heading has changed by delta; from a steady turn rate the
    # drive's slew makes it later than delta / r_steady but not by more than a few seconds
    steady_rate = m.turning(boat, [ANGLE_DEG])[0].yaw_rate_deg_s
    assert row.initial_turning_time_s > ANGLE_DEG / steady_rate


def test_ap_trials_turning_json_has_the_fields_of_the_issue():
    result = CliRunner().invoke(main, ["trials", "turning", "--angles", "5", "--json"])
    assert result.exit_code == 0, result.output
    text = result.output[result.output.index("{") :]  # Taichi's start-up lines may follow
    out = json.JSONDecoder(parse_constant=_no_constant).raw_decode(text)[0]
    fields = {"drive_angle_deg", "side", "speed_mps", "speed_fraction", "yaw_rate_deg_s",
              "drift_deg", "heel_deg", "radius_m", "advance_m", "tactical_diameter_m",
              "lateral_accel_g", "drag_breakdown_n"}  # fmt: skip
    assert {r["side"] for r in out["rows"]} == {"port", "starboard"}
    assert all(fields <= set(r) for r in out["rows"])


def _no_constant(name):
    raise ValueError(f"{name} is not JSON")


def test_trial_json_has_null_for_a_figure_not_reached():
    """JSON has no NaN: a non-finite figure (a turn short of 180 deg has no tactical diameter)
    is written as null, nested or not; strict JSON parsers read the output."""
    from vessel.trials.commands import _strict

    row = {"tactical_diameter_m": math.nan, "drag_breakdown_n": {"air": math.inf, "legs": 1.5}}
    text = json.dumps(_strict({"rows": [row]}), allow_nan=False)
    assert json.loads(text, parse_constant=_no_constant) == {
        "rows": [{"tactical_diameter_m": None, "drag_breakdown_n": {"air": None, "legs": 1.5}}]
    }


def test_ap_trials_refuses_a_bad_angle_list():
    result = CliRunner().invoke(main, ["trials", "zigzag", "--angles", "ten"])
    assert result.exit_code != 0 and "comma-separated numbers" in result.output


def test_trial_settings_are_checked(tmp_path):
    bad = tmp_path / "t.toml"
    text = m.DEFAULT_TRIALS_TOML.read_text().replace("turn_s = 150.0", "turn_s = -1.0")
    bad.write_text(text)
    with pytest.raises(ValueError, match="turn_s"):
        m.load_trial_config(bad)
    torch.manual_seed(0)  # nothing random here; the trials draw nothing


@pytest.mark.slow  # a 20 s run; test_propulsion_kernel.py holds the drive output to the model
def test_speed_rows_of_a_propulsion_boat_report_its_thrust_and_shaft_power(boat):
    """With propulsion models the row's thrust and delivered power are the drive output's at the end
    of the run; Newton's balance of the breakdown holds as for the table; table rows have none."""
    import dataclasses

    from vessel.propulsion.drive import IpsDrive

    propelled = dataclasses.replace(
        boat,
        drives=tuple(
            dataclasses.replace(d, propulsion="ips_d6.toml", thrust_scale=1.0) for d in boat.drives
        ),
    )
    rpm = 2500.0
    row = m.speed_power(propelled, [rpm])[0]
    assert row.steady and row.engine_rpm is not None and row.shaft_power_w is not None
    # the oracle's steady state at the row's speed (surge = the drives' axial inflow when straight)
    drive = IpsDrive(propelled.propulsion_configs()[0])
    ref = drive.steady_state(2.0 * math.pi * rpm / 60.0, row.speed_mps)
    assert row.engine_rpm == pytest.approx(ref.engine_speed_rpm, rel=0.01)
    assert row.thrust_n == pytest.approx(2 * ref.effective_thrust_n, rel=0.02)
    assert row.shaft_power_w == pytest.approx(2 * ref.delivered_power_w, rel=0.02)
    assert row.resistance_n == row.thrust_n
    parts = sum(row.drag_breakdown_n.values())
    assert parts == pytest.approx(row.thrust_n * math.cos(math.radians(row.trim_deg)), rel=0.02)


def test_the_thesis_model_boat_is_the_shipped_boat_but_for_its_model():
    """test_boat_thesis.toml is the shipped boat in the thesis's own model: the parsed files differ
    only in the name, the drives' propulsion (an rpm table with a thrust scale instead), the air
    model (eq. 3.5 panels plus the Isherwood fit), the foil legs and the hull's pressure law."""
    from taichi_ocean.config import read_toml
    from vessel.config import DEFAULT_BOAT_TOML

    ours, thesis = read_toml(DEFAULT_BOAT_TOML), read_toml(THESIS_BOAT)
    assert set(ours) - set(thesis) == {"legs"}
    planing = {"pressure_law", "planing_lift_slope", "planing_relief", "planing_beam_m"}
    assert ours["hydro"].pop("pressure_law") == "planing"
    assert {k: v for k, v in ours["hydro"].items() if k not in planing} == thesis["hydro"]
    for key in set(thesis) - {"name", "drives", "air", "hydro"}:
        assert ours[key] == thesis[key], key
    for drive, theirs in zip(ours["drives"], thesis["drives"], strict=True):
        assert drive.pop("propulsion") == "ips_d6.toml"
        assert 0.0 < theirs.pop("thrust_scale") < 1.0
        assert drive == theirs
    assert ours["air"].pop("isherwood_model") == "table" and ours["air"].pop("C_air") == 0.0
    kept = {
        k: v for k, v in thesis["air"].items() if not k.startswith("isherwood") and k != "C_air"
    }
    assert ours["air"] == kept
    boat = load_boat_config(DEFAULT_BOAT_TOML)
    assert boat.legs is not None and all(d.thrust_scale == 1.0 for d in boat.drives)


@pytest.mark.slow
def test_ap_trials_speed_option_sets_the_approach_speed():
    """--speed KN: the approach runs at the rpm found on the boat's own speed-power curve (to
    0.5 %), so the turn starts at that speed within 2 % (the 40 s approach starts from a guess);
    beyond the top speed the command refuses, naming what the boat makes."""
    result = CliRunner().invoke(
        main, ["trials", "turning", "--angles", "10", "--speed", "20", "--json"]
    )
    assert result.exit_code == 0, result.output
    text = result.output[result.output.index("{") :]
    rows = json.JSONDecoder().raw_decode(text)[0]["rows"]  # Taichi's start-up lines may follow
    for row in rows:
        assert row["approach_speed_mps"] == pytest.approx(20.0 * 1852.0 / 3600.0, rel=0.02)
    result = CliRunner().invoke(main, ["trials", "stop", "--speed", "60"])
    assert result.exit_code != 0 and "the boat makes at most" in result.output
