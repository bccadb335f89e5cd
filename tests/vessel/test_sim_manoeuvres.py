"""Calm-water manoeuvres of the Test boat: straight running, decay of free motion, turning circles;
and on the thesis-model boat (test_boat_thesis.toml, an rpm table scaled to 30 kn) its top speed
and the thrust calibration itself."""

import math

import numpy as np
import pytest
import torch

from taichi_ocean import runtime

runtime.init("cpu")

from vessel.calibrate import (  # noqa: E402
    calibrate_thrust_scale,
    calm_air,
    steady_speed,
    with_thrust_scale,
    write_thrust_scale,
)
from vessel.config import BOATS_DIR, load_boat_config  # noqa: E402
from vessel.sim import VesselSim  # noqa: E402


@pytest.fixture(scope="module")
def boat():
    return calm_air(load_boat_config())


@pytest.fixture(scope="module")
def two_boats(boat):
    """Two Test boats in calm water and still air (the Isherwood loads of their own motion act)."""
    return VesselSim(2, boat=boat, wind=True, seed=1)


def full_ahead(sim, angle=0.0):
    sim.commands[..., 0] = torch.tensor([d.max_rpm for d in sim.boat.drives])
    sim.commands[..., 1] = angle


@pytest.fixture(scope="module")
def thesis_boats():
    """Two boats of the thesis's model, whose thrust scale `vessel.calibrate` sets."""
    return VesselSim(
        2, boat=calm_air(load_boat_config(BOATS_DIR / "test_boat_thesis.toml")), seed=1
    )


@pytest.mark.slow
def test_top_speed_from_rest_matches_the_configured_top_speed(thesis_boats):
    sim = thesis_boats
    sim.reset(torch.arange(2), heading=torch.tensor([0.0, 2.0]), wind_speed_ms=0.0)
    full_ahead(sim)
    for _ in range(int(150.0 / sim.config.step_s)):
        sim.step()
    top = sim.boat.top_speed_ms
    np.testing.assert_allclose(sim.state.surge.numpy(), top, rtol=0.05)
    # Straight ahead, whatever the heading: no yaw, sway or heel build up.
    np.testing.assert_allclose(sim.state.heading.numpy(), [0.0, 2.0], atol=1e-4)
    assert np.all(np.abs(sim.state.sway.numpy()) < 1e-3)


def test_symmetric_thrust_gives_no_yaw_drift_over_60_s(two_boats):
    sim = two_boats
    sim.reset(torch.arange(2), heading=torch.tensor([0.5, -1.0]), wind_speed_ms=0.0)
    full_ahead(sim)
    sim.commands[1, :, 0] *= 0.5  # a second throttle setting
    start = sim.state.position[:, :2].clone()
    for _ in range(int(60.0 / sim.config.step_s)):
        sim.step()
    s = sim.state
    np.testing.assert_allclose(s.heading.numpy(), [0.5, -1.0], atol=math.radians(0.05))
    travel = s.position[:, :2] - start
    track = torch.stack(
        [torch.cos(torch.tensor([0.5, -1.0])), torch.sin(torch.tensor([0.5, -1.0]))], 1
    )
    along = (travel * track).sum(1)
    across = travel[:, 0] * track[:, 1] - travel[:, 1] * track[:, 0]
    assert torch.all(along > 100.0)  # it did run
    assert torch.all(across.abs() < 0.05)  # metres off the straight line after > 100 m


def turning_circle(sim, angle):
    """Advance and tactical diameter (m) with both drives put to ``angle`` at the start, full ahead.

    Approach: steady top speed straight ahead along +x. Advance: distance along the approach course
    when the heading has changed by 90 deg; tactical diameter: distance off the approach course at
    180 deg (IMO MSC.137(76) definitions).
    """
    steady_speed(sim, sim.boat.top_speed_ms)
    sim.state.position[0, :2] = 0.0
    full_ahead(sim, angle)
    yaw0 = sim.state.heading[0].item()
    unwrapped, last = 0.0, yaw0
    advance = tactical = None
    for _ in range(int(300.0 / sim.config.step_s)):
        sim.step()
        yaw = sim.state.heading[0].item()
        unwrapped += math.remainder(yaw - last, 2.0 * math.pi)
        last = yaw
        x, y = sim.state.position[0, :2].tolist()
        if advance is None and abs(unwrapped) >= math.pi / 2:
            advance = x
        if abs(unwrapped) >= math.pi:
            tactical = abs(y)
            break
    return advance, tactical


def test_turning_circles_mirror_each_other(two_boats):
    sim = two_boats
    boat = sim.boat
    max_angle = boat.drives[0].max_angle_rad
    starboard = turning_circle(sim, +max_angle)  # thrust toward port at the stern: turns starboard
    port = turning_circle(sim, -max_angle)
    loa = boat.loa_m
    for advance, tactical in (starboard, port):
        assert advance is not None and tactical is not None
        assert 0.0 < advance / loa < 50.0 and 0.0 < tactical / loa < 50.0
    assert port[0] == pytest.approx(starboard[0], rel=0.02)
    assert port[1] == pytest.approx(starboard[1], rel=0.02)
    print(f"advance {starboard[0] / loa:.2f} L, tactical diameter {starboard[1] / loa:.2f} L")


@pytest.mark.slow
def test_a_turn_from_top_speed_only_bleeds_speed_and_turns_harder_than_it_ends_up(boat):
    """Drives stepped from straight running at top speed to 5-30 deg, full ahead, for 20 s.

    Energy: the same thrust, part of it turned sideways, against a hull that now also slides, so
    the speed over ground can only fall. Momentum: the boat turns fastest in the first seconds,
    before it has slowed, so the steady turn (DEVELOPERS.md) understates what a short bend can
    get. Prints the envelope: the tightest course curvature while the speed is still above a
    fraction of top speed. Port and starboard mirror each other, so starboard alone is stepped.
    """
    angles_deg = np.array([5.0, 10.0, 15.0, 20.0, 30.0])
    n = len(angles_deg)
    sim = VesselSim(n, boat=boat, wind=True, seed=1)
    max_rpm = torch.tensor([d.max_rpm for d in boat.drives])
    straight = torch.stack([max_rpm, torch.zeros_like(max_rpm)], dim=-1).expand(n, -1, -1)
    sim.reset(
        torch.arange(n),
        velocity_body=torch.tensor([boat.top_speed_ms, 0.0, 0.0]).expand(n, 3),
        drives=straight.contiguous(),
        wind_speed_ms=0.0,
    )
    sim.commands.copy_(straight)
    for _ in range(int(30.0 / sim.config.step_s)):
        sim.step()
    start = sim.state.speed_over_ground.clone()
    sim.commands[..., 1] = torch.tensor(np.radians(angles_deg), dtype=sim.commands.dtype)[:, None]
    course = torch.atan2(sim.state.velocity[:, 1], sim.state.velocity[:, 0])
    speeds, rates = [], []
    for _ in range(int(20.0 / sim.config.step_s)):
        sim.step()
        new = torch.atan2(sim.state.velocity[:, 1], sim.state.velocity[:, 0])
        rates.append(torch.remainder(new - course + math.pi, 2.0 * math.pi) - math.pi)
        course = new
        speeds.append(sim.state.speed_over_ground.clone())
    speed = torch.stack(speeds).numpy()  # (T, n) m/s
    rate = -torch.stack(rates).numpy() / sim.config.step_s  # (T, n) rad/s to starboard
    assert np.all(speed <= start.numpy() * (1.0 + 1e-3))
    assert np.all(rate[-1] > 0.0)  # a positive drive angle turns to starboard
    # From 10 deg of drive up, the fastest turn beats the one the boat settles into by 15 % or more.
    harder = angles_deg >= 10.0
    assert np.all(rate.max(axis=0)[harder] >= 1.15 * rate[-1][harder])
    top = boat.top_speed_ms
    for j, angle in enumerate(angles_deg):
        k = int(rate[:, j].argmax())
        print(
            f"{angle:4.0f} deg: fastest {math.degrees(rate[k, j]):5.1f} deg/s at "
            f"{speed[k, j] / top:4.0%} of top speed after {(k + 1) * sim.config.step_s:4.1f} s; "
            f"after 20 s {math.degrees(rate[-1, j]):5.1f} deg/s at {speed[-1, j] / top:4.0%}"
        )
    curvature = rate / speed
    for fraction in (0.95, 0.9, 0.8, 0.7):
        kappa = np.where(speed >= fraction * top, curvature, 0.0).max()
        print(
            f"speed >= {fraction:.0%} of top: tightest radius {1.0 / kappa:5.1f} m, "
            f"{math.degrees(kappa * fraction * top):4.1f} deg/s"
        )


def free_motion_decays(sim, seconds, energy_left, attitude_tol_deg):
    """Boats thrown into motion with the drives off come to rest; nothing blows up.

    Roll and heave are lightly damped (the force model has no wave-radiation damping), so the
    residual kinetic energy and attitude after ``seconds`` are checked to ``energy_left`` (fraction)
    and ``attitude_tol_deg``."""
    boat = sim.boat
    sim.reset(
        torch.arange(2),
        velocity_body=torch.tensor([[12.0, 1.0, 0.5], [-3.0, 2.0, -0.5]]),
        omega_body=torch.tensor([[0.3, 0.1, 0.4], [0.5, -0.2, -0.5]]),
        wind_speed_ms=0.0,
    )
    energy = []
    for i in range(int(seconds / sim.config.step_s)):
        sim.step()
        if i % 200 == 0:
            s = sim.state
            assert torch.all(torch.isfinite(s.buffer))
            energy.append(
                0.5 * boat.mass_kg * (s.velocity**2).sum(1)
                + 0.5 * (torch.tensor(boat.inertia_kgm2) * s.omega**2).sum(1)
            )
    s = sim.state
    energy = torch.stack(energy)
    assert torch.all(energy[-1] < energy_left * energy[0])
    assert torch.all(energy[len(energy) // 2 :].max(0).values < 0.05 * energy[0])
    assert torch.all(torch.abs(s.position[:, 2] - float(sim.equilibrium.cg_world_m[2])) < 0.02)
    np.testing.assert_allclose(
        s.euler[:, :2].numpy(),
        [[0.0, sim.equilibrium.pitch_rad]] * 2,
        atol=math.radians(attitude_tol_deg),
    )


def test_free_motion_decays_over_120_s(two_boats):
    free_motion_decays(two_boats, 120.0, energy_left=1e-2, attitude_tol_deg=3.0)


@pytest.mark.slow
def test_free_motion_decays_over_600_s(two_boats):
    free_motion_decays(two_boats, 600.0, energy_left=1e-4, attitude_tol_deg=0.5)


@pytest.mark.slow
def test_calibration_reproduces_the_shipped_thrust_scale(tmp_path, thesis_boats):
    """The shipped TOML holds the calibrated factor; re-running the speed balance confirms it and
    a run with twice the thrust is faster (the calibration has something to do)."""
    sim = thesis_boats
    boat = sim.boat
    shipped = steady_speed(sim, boat.top_speed_ms)
    assert shipped == pytest.approx(boat.top_speed_ms, rel=5e-3)
    sim.drive_model.set_thrust_scale(2.0 * boat.drives[0].thrust_scale)
    try:
        assert steady_speed(sim, boat.top_speed_ms, max_s=60.0) > 1.15 * shipped
    finally:
        sim.drive_model.set_thrust_scale([d.thrust_scale for d in boat.drives])
    toml = tmp_path / "boat.toml"
    toml.write_text("[[drives]]\nthrust_scale = 1.0 # kept\n[[drives]]\nthrust_scale = 2\n")
    assert write_thrust_scale(toml, 0.5) == 2
    assert toml.read_text().count("thrust_scale = 0.5000") == 2 and "# kept" in toml.read_text()
    assert with_thrust_scale(boat, 0.5).drives[1].thrust_scale == 0.5


def test_calibration_refuses_a_boat_with_a_propulsion_model():
    """The shipped drives' thrust follows engine, governor and propellers: no scale to fit."""
    with pytest.raises(ValueError, match="propulsion model.*no thrust scale"):
        calibrate_thrust_scale(load_boat_config())
