"""Dynamic validation of the vessel simulator in calm water against analytic references.

Archimedes and the heave natural period of a box (flat-plate strip-theory added mass computed here by
hand), the free-floating equilibrium of the Test boat (C's exact hydrostatics), subset resets, and
the drive/capability limits of the step against the configured numbers.
"""

import dataclasses
import math

import numpy as np
import pytest
import torch
import trimesh

from taichi_ocean import runtime

runtime.init("cpu")

from vessel.calibrate import calm_air  # noqa: E402
from vessel.config import load_boat_config  # noqa: E402
from vessel.hull import HullMesh  # noqa: E402
from vessel.sim import VesselSim  # noqa: E402
from vessel.sim_config import load_sim_config  # noqa: E402

BOX_L, BOX_B, BOX_H = 10.0, 4.0, 2.0  # m
BOX_DRAFT = 0.5  # m, the intended Archimedes draft


@pytest.fixture(scope="module")
def box():
    """A 10 x 4 x 2 m box of mass rho L B T (T = 0.5 m), CG 0.5 m above its bottom, no wind."""
    boat = load_boat_config()
    rho = boat.hydro.rho_water
    mass = rho * BOX_L * BOX_B * BOX_DRAFT
    box = trimesh.creation.box(extents=(BOX_L, BOX_B, BOX_H))
    box = box.subdivide().subdivide()  # 192 triangles: several cut by the waterline
    hull = HullMesh(np.asarray(box.vertices, np.float64), np.asarray(box.faces, np.int64), "box")
    ixx = mass * (BOX_B**2 + BOX_H**2) / 12.0
    iyy = mass * (BOX_L**2 + BOX_H**2) / 12.0
    izz = mass * (BOX_L**2 + BOX_B**2) / 12.0
    boat = dataclasses.replace(
        boat,
        mass_kg=mass,
        loa_m=BOX_L,
        beam_m=BOX_B,
        depth_m=BOX_H,
        cg_m=(0.0, 0.0, -BOX_H / 2 + 0.5),
        inertia_kgm2=(ixx, iyy, izz),
    )
    return VesselSim(1, boat=boat, hull=hull, wind=False)


def run_mean(sim, seconds, average_last, quantity):
    """Step for ``seconds`` and return the time mean of ``quantity(sim)`` over the last part.

    Heave is lightly damped (no radiation damping in the thesis's force model: ~3 % of critical
    for the box), so the settled state is the centre of the residual oscillation."""
    steps = int(seconds / sim.config.step_s)
    tail = int(average_last / sim.config.step_s)
    values = []
    for i in range(steps):
        sim.step()
        if i >= steps - tail:
            values.append(quantity(sim))
    return np.mean(values, axis=0)


def test_box_settles_at_archimedes_draft(box):
    sim = box
    sim.reset([0])
    sim.state.position[0, 2] += 0.1  # dropped from 0.1 m above its rest height
    cg_height = run_mean(sim, 120.0, 30.0, lambda s: s.state.position[0, 2].item())
    draft = 0.5 - cg_height  # the CG sits 0.5 m above the bottom
    archimedes = sim.boat.mass_kg / (sim.boat.hydro.rho_water * BOX_L * BOX_B)
    assert archimedes == pytest.approx(BOX_DRAFT)
    print(f"box draft {draft:.4f} m, Archimedes {archimedes:.4f} m")
    assert draft == pytest.approx(archimedes, rel=0.02)
    assert abs(sim.state.position[0, 2].item() - cg_height) < 0.02  # and it has settled


def test_box_heave_period_matches_added_mass_estimate(box):
    """T = 2 pi sqrt((m + a33) / (rho g A_wp)), a33 = rho pi B^2 L / 8 (flat plate, strip theory)."""
    sim = box
    sim.reset([0])
    rho, g = sim.boat.hydro.rho_water, sim.boat.g
    z0 = sim.state.position[0, 2].item()
    sim.state.position[0, 2] += 0.05
    times, heave = [], []
    for _ in range(int(20.0 / sim.config.step_s)):
        sim.step()
        times.append(sim.time)
        heave.append(sim.state.position[0, 2].item() - z0)
    heave = np.array(heave)
    times = np.array(times)
    up = np.flatnonzero((heave[:-1] < 0.0) & (heave[1:] >= 0.0))  # upward zero crossings
    assert len(up) >= 3
    t_cross = times[up] + (times[up + 1] - times[up]) * (-heave[up]) / (heave[up + 1] - heave[up])
    period = float(np.mean(np.diff(t_cross)))
    a33 = rho * math.pi * BOX_B**2 * BOX_L / 8.0
    expected = 2.0 * math.pi * math.sqrt((sim.boat.mass_kg + a33) / (rho * g * BOX_L * BOX_B))
    print(f"box heave period {period:.3f} s, strip-theory estimate {expected:.3f} s")
    assert period == pytest.approx(expected, rel=0.20)
    dry = 2.0 * math.pi * math.sqrt(sim.boat.mass_kg / (rho * g * BOX_L * BOX_B))
    assert abs(period - expected) < abs(period - dry)  # the added mass is really there


@pytest.fixture(scope="module")
def test_boats():
    """Four Test boats on calm water in still air (wind model on, no mean wind, no gusts)."""
    return VesselSim(4, boat=calm_air(load_boat_config()), wind=True, seed=9)


def test_default_hull_equilibrium_displaces_its_mass_at_level_trim(test_boats):
    sim = test_boats
    rest = sim.equilibrium.cg_world_m[2]
    sim.reset(torch.arange(4), wind_speed_ms=0.0)
    sim.reset([0], position=torch.tensor([[0.0, 0.0, rest + 0.25]]), wind_speed_ms=0.0)
    mean = run_mean(
        sim,
        90.0,
        30.0,
        lambda s: np.concatenate(
            [
                [s.last_loads[0, 6].item(), s.state.position[0, 2].item()],
                s.state.euler[0, :2].numpy(),
            ]
        ),
    )
    volume, height, roll, pitch = mean
    assert volume * sim.boat.hydro.rho_water == pytest.approx(sim.boat.mass_kg, rel=0.01)
    assert abs(pitch) < math.radians(0.25)  # centred CG: level trim (C's settle: 0.008 deg)
    assert abs(roll) < math.radians(0.05)
    assert height == pytest.approx(rest, abs=5e-3)


def test_reset_of_a_subset_leaves_the_others_untouched(test_boats):
    sim = test_boats
    sim.reset(
        torch.arange(4),
        velocity_body=torch.tensor([5.0, 0.0, 0.0]),
        drives=torch.tensor([[2000.0, 0.1], [2000.0, 0.1]]),
        wind_speed_ms=4.0,
    )
    sim.commands[:, :, 0] = 3000.0
    for _ in range(20):
        sim.step()
    before = sim.state.buffer.clone()
    commands = sim.commands.clone()
    wind = sim.wind.state.to_numpy().copy()
    swept = sim.hull.swept.to_numpy().copy()
    mask = torch.tensor([False, True, False, True])
    sim.reset(
        mask,
        position=torch.tensor([[10.0, 20.0], [30.0, 40.0]]),
        heading=torch.tensor([1.0, -2.0]),
        wind_speed_ms=torch.tensor([3.0, 8.0]),
    )
    after = sim.state.buffer
    keep = ~mask
    assert torch.equal(after[keep], before[keep])
    assert torch.equal(sim.commands[keep], commands[keep])
    assert np.array_equal(sim.wind.state.to_numpy()[keep.numpy()], wind[keep.numpy()])
    assert np.array_equal(sim.hull.swept.to_numpy()[keep.numpy()], swept[keep.numpy()])
    # The reset boats are at rest in their new pose, drives off, full capability, fresh wind.
    s = sim.state
    np.testing.assert_allclose(s.position[mask, :2].numpy(), [[10.0, 20.0], [30.0, 40.0]])
    np.testing.assert_allclose(s.heading[mask].numpy(), [1.0, -2.0], atol=1e-6)
    assert torch.all(s.velocity[mask] == 0) and torch.all(s.drives[mask] == 0)
    assert torch.all(sim.commands[mask] == 0) and torch.all(sim.capability[mask] == 1)
    np.testing.assert_allclose(sim.wind.state.to_numpy()[mask.numpy(), 0], [3.0, 8.0], rtol=1e-6)
    # Index form, and the other boats keep moving as before.
    sim.reset(torch.tensor([0]))
    assert torch.all(s.velocity[0] == 0)
    with pytest.raises(ValueError, match="reset indices"):
        sim.reset(torch.tensor([4]))
    with pytest.raises(ValueError, match="mask"):
        sim.reset(torch.tensor([True, False]))


def test_drive_slew_and_capability_limits(test_boats):
    """Commanded beyond the capability: drives move at the slew rates and stop at the limits. The
    shipped drives have a propulsion model: the rpm command moves the governor's set-point (the
    throttle lever), and the engine follows it through the torque balance."""
    sim = test_boats
    assert sim.propulsion is not None
    sim.reset(torch.arange(4))
    drive = sim.boat.drives[0]
    sim.commands[:, :, 0] = 1e5
    sim.commands[:, :, 1] = -10.0
    sim.capability[:] = torch.tensor([[1.0, 1.0], [0.5, 0.5], [0.0, 1.0], [1.0, 0.0]])[:, None, :]
    sim.step()
    s = sim.state
    t = sim.config.step_s
    full = min(drive.rpm_slew_rpm_s * t, drive.max_rpm)
    np.testing.assert_allclose(s.set_point[0].numpy(), full, rtol=1e-5)
    np.testing.assert_allclose(s.drives[0, :, 1].numpy(), -drive.angle_slew_rad_s * t, rtol=1e-5)
    for _ in range(int(10.0 / t)):
        sim.step()
    np.testing.assert_allclose(
        s.set_point[:, 0].numpy(),
        [drive.max_rpm, 0.5 * drive.max_rpm, 0.0, drive.max_rpm],
        rtol=1e-5,
    )
    np.testing.assert_allclose(
        s.drives[:, 0, 1].numpy(),
        [-drive.max_angle_rad, -0.5 * drive.max_angle_rad, -drive.max_angle_rad, 0.0],
        rtol=1e-5,
        atol=1e-7,
    )
    sim.capability[:] = 1.0
    sim.reset(torch.arange(4))


def test_config_errors_name_the_field(tmp_path):
    bad = tmp_path / "sim.toml"
    text = (load_sim_config.__globals__["DEFAULT_SIM_TOML"]).read_text()
    bad.write_text(text.replace("dt_s = 0.01", "dt_s = -0.01"))
    with pytest.raises(ValueError, match=r"sim.toml.*dt_s"):
        load_sim_config(bad)
    with pytest.raises(ValueError, match="num_boats"):
        VesselSim(0)
