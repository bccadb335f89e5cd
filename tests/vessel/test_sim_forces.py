"""Taichi hull, drive and step physics against independent references.

* the NumPy float64 re-implementation of :mod:`vessel.reference` (array-masked clipper, cross-product
  areas, edge-midpoint moments) for random poses, velocities, waves and slamming history,
* the exact calm-water clipper of :mod:`vessel.hydrostatics` (engineer C's, divergence theorem) for
  buoyancy and its moment.
"""

import dataclasses

import numpy as np
import pytest
import torch

from taichi_ocean import runtime

runtime.init("cpu")

from taichi_ocean.ocean import SeaStates  # noqa: E402
from vessel import reference  # noqa: E402
from vessel.config import load_boat_config  # noqa: E402
from vessel.forces import WATERLINE_SLICES, WaterlineRuns  # noqa: E402
from vessel.hull import load_hull  # noqa: E402
from vessel.hydrostatics import hydrostatics  # noqa: E402
from vessel.rigid_body import quaternion_from_euler  # noqa: E402
from vessel.sim import VesselSim  # noqa: E402
from vessel.sim_config import load_sim_config  # noqa: E402

N_BOATS = 24


@pytest.fixture(scope="module")
def sea():
    """A wind sea (256 m tile, 64^2, 12 m/s): Hs ~ 3 m, so waterlines are far from level."""
    return SeaStates(256.0, 64, [12.0], [0.7], seed=3)


@pytest.fixture(scope="module")
def wavy_sim(sea):
    return VesselSim(
        N_BOATS,
        water=sea,
        wind=True,
        seed=5,
        sim=dataclasses.replace(load_sim_config(), substeps=1),
    )


def random_poses(sim, rng, heave=0.4, tilt=0.25, sea=None):
    """Random CG positions, attitudes and velocities around the rest pose on the local water level
    (of ``sea`` at the boat's sampling point, or z = 0); returns them as float64 of the float32 state."""
    n = sim.num_boats
    eq = sim.equilibrium
    pos = np.zeros((n, 3))
    pos[:, :2] = rng.uniform(-60.0, 60.0, (n, 2))
    level = 0.0 if sea is None else sea.heights(pos[:, :2] + sim.offset.to_numpy())
    pos[:, 2] = level + eq.cg_world_m[2] + rng.uniform(-heave, heave, n)
    euler = np.stack(
        [
            rng.uniform(-tilt, tilt, n),
            eq.pitch_rad + rng.uniform(-tilt, tilt, n) / 3,
            rng.uniform(-np.pi, np.pi, n),
        ],
        1,
    )
    quat = quaternion_from_euler(*torch.tensor(euler.T, dtype=torch.float64)).numpy()
    vel = rng.normal(0.0, [6.0, 1.5, 0.8], (n, 3))
    omega = rng.normal(0.0, 0.25, (n, 3))
    s = sim.state
    s.position[:] = torch.tensor(pos)
    s.quaternion[:] = torch.tensor(quat)
    s.velocity[:] = torch.tensor(vel)
    s.omega[:] = torch.tensor(omega)
    return [np.asarray(t, dtype=np.float32).astype(np.float64) for t in (pos, quat, vel, omega)]


def ocean_height(sim, sea):
    """Reference height function: the ocean's own host sampling at the boats' offset points."""
    offsets = sim.offset.to_numpy().astype(np.float64)

    def height(points):
        pts = points.reshape(sim.num_boats, -1, 2) + offsets[:, None, :]
        return sea.heights(pts.reshape(-1, 2))

    return height


def assert_loads_close(got, ref, sim, rtol=2e-4):
    weight = sim.boat.mass_kg * sim.boat.g
    length = sim.boat.loa_m
    force, torque, volume = got[:, :3], got[:, 3:6], got[:, 6]
    np.testing.assert_allclose(force, ref.force, rtol=rtol, atol=rtol * weight)
    np.testing.assert_allclose(torque, ref.torque, rtol=rtol, atol=rtol * weight * length)
    np.testing.assert_allclose(volume, ref.volume, rtol=rtol, atol=rtol * sim.rigid.volume_eq)


def reference_in_sea(sim, sea, pos, quat, vel, omega, coeffs=None):
    """The NumPy twin's hull loads of ``sim``'s boats at the given state on ``sea`` (wave drift
    along 0.7 rad, the seas of these tests), with ``coeffs`` (default the simulator's)."""
    refb = reference.reference_from_sim(sim)
    n = sim.num_boats
    return reference.hull_loads(
        refb.vertices_cg,
        refb.faces,
        refb.coeffs if coeffs is None else coeffs,
        pos,
        quat,
        vel,
        omega,
        sim.config.dt_s,
        height=ocean_height(sim, sea),
        wave_amp=np.full(n, sim.wave_amplitude[0]),
        wave_dir=np.tile([np.cos(0.7), np.sin(0.7)], (n, 1)),
    )


def test_hull_loads_match_numpy_reference_in_waves_with_slamming(wavy_sim, sea):
    sim = wavy_sim
    rng = np.random.default_rng(11)
    sim.assign_seas(np.zeros(sim.num_boats, np.int32), rng.uniform(0.0, 256.0, (sim.num_boats, 2)))
    sea.update(7.3)
    sim.reset(torch.arange(sim.num_boats))  # slamming history "unknown"
    pos, quat, vel, omega = random_poses(sim, rng, sea=sea)
    got = sim.hull_loads().numpy().astype(np.float64)
    ref_args = dict(
        height=ocean_height(sim, sea),
        wave_amp=np.full(sim.num_boats, sim.wave_amplitude[0]),
        wave_dir=np.tile([np.cos(0.7), np.sin(0.7)], (sim.num_boats, 1)),
    )
    refb = reference.reference_from_sim(sim)
    first = reference.hull_loads(
        refb.vertices_cg,
        refb.faces,
        refb.coeffs,
        pos,
        quat,
        vel,
        omega,
        sim.config.dt_s,
        **ref_args,
    )
    assert np.all(first.volume > 0.2 * sim.rigid.volume_eq)  # afloat, in partly wet poses
    assert np.all(first.volume < 3.0 * sim.rigid.volume_eq)
    assert_loads_close(got, first, sim)

    # Second evaluation: the hull plunges faster, so rising swept fluxes trigger slamming.
    sim.state.velocity[:, 2] -= 1.5
    vel2 = sim.state.velocity.numpy().astype(np.float64)
    got2 = sim.hull_loads().numpy().astype(np.float64)
    second = reference.hull_loads(
        refb.vertices_cg,
        refb.faces,
        refb.coeffs,
        pos,
        quat,
        vel2,
        omega,
        sim.config.dt_s,
        swept=first.swept,
        **ref_args,
    )
    no_slam = reference.hull_loads(
        refb.vertices_cg,
        refb.faces,
        dataclasses.replace(refb.coeffs, slamming_scale=0.0),
        pos,
        quat,
        vel2,
        omega,
        sim.config.dt_s,
        swept=first.swept,
        **ref_args,
    )
    slam_share = np.abs(second.force - no_slam.force).max() / (sim.boat.mass_kg * sim.boat.g)
    assert slam_share > 0.01, "the test poses must exercise the slamming term"
    assert_loads_close(got2, second, sim)
    np.testing.assert_allclose(sim.hull.swept.to_numpy(), second.swept, rtol=1e-3, atol=1e-5)


def test_hull_loads_match_numpy_reference_in_extreme_poses(wavy_sim, sea):
    """Heeled up to 70 deg, pitched up to 23 deg, one boat deep under water and one in the air:
    the faces the kernel takes unclassified (the runs judged from each vertex group's highest wet
    and lowest dry corner) must not change the loads."""
    sim = wavy_sim
    n = sim.num_boats
    rng = np.random.default_rng(31)
    sim.assign_seas(np.zeros(n, np.int32), rng.uniform(0.0, 256.0, (n, 2)))
    sea.update(4.1)
    sim.reset(torch.arange(n))
    random_poses(sim, rng, heave=1.5, tilt=1.2, sea=sea)
    sim.state.position[0, 2] -= 20.0
    sim.state.position[1, 2] += 20.0
    pos, quat, vel, omega = (
        t.numpy().astype(np.float64)
        for t in (sim.state.position, sim.state.quaternion, sim.state.velocity, sim.state.omega)
    )
    got = sim.hull_loads().numpy().astype(np.float64)
    ref = reference_in_sea(sim, sea, pos, quat, vel, omega)
    assert ref.volume[0] == pytest.approx(sim.mesh.volume_m3, rel=1e-3)  # all wet
    assert ref.volume[1] == 0.0  # all dry
    assert np.ptp(sim.state.euler[:, 0].numpy()) > 2.0  # heeled far to both sides
    assert_loads_close(got, ref, sim)


def test_waterline_runs_hold_only_faces_of_their_kind():
    """Against a classification of every face by its corner depths: over the Test boat's hull and
    tilted, rippled water surfaces, the faces of each group's dry run have no wet corner and those
    of its wet run no dry corner, and at a level waterline the runs hold most of the faces."""
    mesh = load_hull(load_boat_config().hull_mesh_path)
    vertices = mesh.vertices[np.argsort(mesh.vertices[:, 0], kind="stable")]
    faces = np.argsort(np.argsort(mesh.vertices[:, 0], kind="stable"))[mesh.faces]
    slices = WATERLINE_SLICES
    runs = WaterlineRuns.of(vertices, faces, slices)
    faces = faces[runs.face_order]
    group_of_vertex = np.repeat(np.arange(slices), np.diff(runs.vertex_start))
    rng = np.random.default_rng(4)
    z_mid = 0.5 * (vertices[:, 2].min() + vertices[:, 2].max())
    for trial in range(60):
        level, slope_x, slope_y = rng.uniform(-1.0, 1.0), *rng.uniform(-0.3, 0.3, 2)
        if trial == 0:
            level, slope_x, slope_y = 0.0, 0.0, 0.0
        depth = (
            z_mid
            + level
            + slope_x * vertices[:, 0]
            + slope_y * vertices[:, 1]
            + 0.1 * np.sin(3.0 * vertices[:, 0])
            - vertices[:, 2]
        )
        wet = depth > 0.0
        top = [runs.z_rank[wet & (group_of_vertex == g)].max(initial=-1) for g in range(slices)]
        bottom = [
            runs.z_rank[~wet & (group_of_vertex == g)].min(initial=len(vertices))
            for g in range(slices)
        ]
        skipped = 0
        for h in range(slices):
            h2 = min(h + 1, slices - 1)
            start, end = runs.group_start[h], runs.group_start[h + 1]
            dry_end = runs.dry_until[h, max(top[h], top[h2]) + 1]
            wet_start = runs.wet_from[h, min(bottom[h], bottom[h2])]
            assert start <= dry_end <= wet_start <= end
            assert not wet[faces[start:dry_end]].any()
            assert wet[faces[wet_start:end]].all()
            skipped += (dry_end - start) + (end - wet_start)
        if trial == 0:
            assert skipped > 0.7 * len(faces)
    for bad in (0, len(vertices) + 1):
        with pytest.raises(ValueError, match="waterline slices must be between 1 and"):
            WaterlineRuns.of(vertices, faces, bad)


def test_calm_water_buoyancy_equals_exact_hydrostatics():
    """At rest in calm water the hull loads are Archimedes' force through the centre of buoyancy."""
    sim = VesselSim(8, wind=False)
    rng = np.random.default_rng(2)
    eq = sim.equilibrium
    heave = eq.heave_m + rng.uniform(-0.3, 0.3, 8)
    roll = rng.uniform(-0.3, 0.3, 8)
    pitch = rng.uniform(-0.08, 0.08, 8)
    cg = np.asarray(sim.boat.cg_m)
    s = sim.state
    from vessel.hydrostatics import rotation

    expected = []
    for i in range(8):
        rot = rotation(roll[i], pitch[i])
        cg_world = rot @ cg + np.array([0.0, 0.0, heave[i]])
        s.position[i] = torch.tensor(cg_world)
        s.quaternion[i] = quaternion_from_euler(
            torch.tensor(roll[i]), torch.tensor(pitch[i]), torch.tensor(0.0)
        )
        hs = hydrostatics(sim.mesh, heave[i], roll[i], pitch[i])
        lift = sim.boat.hydro.rho_water * sim.boat.g * hs.displaced_volume_m3
        arm = hs.centre_of_buoyancy_m - cg_world
        expected.append(
            np.concatenate(
                [[0.0, 0.0, lift], np.cross(arm, [0.0, 0.0, lift]), [hs.displaced_volume_m3]]
            )
        )
    s.velocity.zero_()
    s.omega.zero_()
    got = sim.hull_loads().numpy().astype(np.float64)
    expected = np.array(expected)
    weight = sim.boat.mass_kg * sim.boat.g
    np.testing.assert_allclose(got[:, 6], expected[:, 6], rtol=2e-4)
    np.testing.assert_allclose(got[:, :3], expected[:, :3], atol=2e-4 * weight)
    np.testing.assert_allclose(got[:, 3:6], expected[:, 3:6], atol=2e-4 * weight * sim.boat.loa_m)


@pytest.fixture(scope="module")
def table_drive_sim(sea):
    """The shipped boat with its rpm thrust table in place of the propulsion model (the reference
    step has the table; tests/vessel/test_propulsion_kernel.py holds the model to NumPy's)."""
    shipped = load_boat_config()
    drives = tuple(dataclasses.replace(d, propulsion="", thrust_scale=1.0) for d in shipped.drives)
    return VesselSim(
        N_BOATS,
        boat=dataclasses.replace(shipped, drives=drives),
        water=sea,
        wind=True,
        seed=5,
        sim=dataclasses.replace(load_sim_config(), substeps=1),
    )


def test_one_step_matches_numpy_reference_step(table_drive_sim, sea):
    """Drives (capability, slew, thrust table, leg foils), wind, hull loads (the planing law) and
    the integrator."""
    sim = table_drive_sim
    assert sim.propulsion is None and sim.boat.hydro.pressure_law == "planing"
    rng = np.random.default_rng(21)
    n = sim.num_boats
    sea.update(3.0 + 0.5 * sim.config.step_s)  # the surface the step will see, for random_poses
    sim.reset(torch.arange(n), wind_speed_ms=torch.tensor(rng.uniform(2.0, 12.0, n)))
    random_poses(sim, rng, heave=0.2, tilt=0.1, sea=sea)
    sim.state.drives[..., 0] = torch.tensor(rng.uniform(-1000.0, 3500.0, (n, sim.num_drives)))
    sim.state.drives[..., 1] = torch.tensor(rng.uniform(-0.5, 0.5, (n, sim.num_drives)))
    sim.commands[..., 0] = torch.tensor(rng.uniform(-3500.0, 3500.0, (n, sim.num_drives)))
    sim.commands[..., 1] = torch.tensor(rng.uniform(-0.6, 0.6, (n, sim.num_drives)))
    sim.capability[:] = torch.tensor(rng.choice([0.0, 0.5, 1.0], (n, sim.num_drives, 2)))
    before = reference.state_from_sim(sim)
    cmd = sim.commands.numpy().astype(np.float64)
    cap = sim.capability.numpy().astype(np.float64)
    sim.time = 3.0
    sim.steps = 0
    sim.step()  # updates the sea to t = 3 + step_s / 2 first, which the reference then samples
    wind = (sim.wind.speed_ms(), sim.wind.direction_rad())  # the gusts used inside the step
    ref = reference.reference_step(
        reference.reference_from_sim(sim),
        before,
        cmd,
        cap,
        wind=wind,
        height=ocean_height(sim, sea),
        wave_amp=np.full(n, sim.wave_amplitude[0]),
        wave_dir=np.tile([np.cos(0.7), np.sin(0.7)], (n, 1)),
    )
    s = sim.state
    np.testing.assert_allclose(s.drives[..., 0].numpy(), ref["rpm"], atol=1e-2)
    np.testing.assert_allclose(s.drives[..., 1].numpy(), ref["angle"], atol=1e-6)
    np.testing.assert_allclose(s.velocity.numpy(), ref["vel"], atol=2e-4)
    np.testing.assert_allclose(s.omega.numpy(), ref["omega"], atol=2e-5)
    np.testing.assert_allclose(s.position.numpy(), ref["pos"], atol=2e-5)
    np.testing.assert_allclose(s.quaternion.numpy(), ref["quat"], atol=2e-6)
    # The step changed something worth checking: drive slew and accelerations are not tiny.
    assert np.abs(ref["vel"] - before["vel"]).max() > 1e-3


def test_drift_amplitude_is_that_of_the_waves_shorter_than_twice_the_hull():
    """Two plane waves, one longer and one shorter than 2 L: only the short one's amplitude counts."""
    from vessel.forces import drift_amplitudes

    size, n, length = 128.0, 32, 15.0
    h0 = np.zeros((2, n, n), dtype=np.complex128)
    h0[0, 1, 0] = 0.8  # 128 m waves, amplitude 2 |h0| = 1.6 m
    h0[0, 0, 12] = 0.1j  # 10.7 m waves, amplitude 0.2 m
    h0[1, 3, 3] = 0.25  # 30.2 m (> 2 L) only: nothing to reflect
    sea = SeaStates.from_amplitudes(size, h0)
    np.testing.assert_allclose(drift_amplitudes(sea, length), [0.2, 0.0], atol=1e-6)


def test_with_the_table_model_the_hull_takes_no_air_load_and_isherwood_all():
    """Air counted once: a boat with Isherwood's 1972 table (which requires C_air = 0) has no eq.
    3.5 panel drag, in the kernel and in the reference, so the head-wind drag is Isherwood's."""
    from vessel.config import BOATS_DIR
    from vessel.forces import HullCoefficients
    from vessel.wind import isherwood_1972_nodes, wind_loads

    air = load_boat_config().air  # the table, C_air = 0
    assert air.isherwood_model == "table"
    shipped = load_boat_config(BOATS_DIR / "test_boat_thesis.toml")  # eq. 3.5 panels, C_air 0.85
    boat = dataclasses.replace(shipped, air=air)
    sim = VesselSim(4, boat=boat, wind=False)
    refb = reference.reference_from_sim(sim)
    assert refb.coeffs.C_air == 0.0
    # Lifted clear of the water and moving through still air: every face is dry.
    s = sim.state
    s.position[:] = torch.tensor([[0.0, 0.0, 20.0]] * 4)
    s.quaternion[:] = quaternion_from_euler(*torch.tensor([0.05, 0.03, 0.2])).expand(4, 4)
    s.velocity[:] = torch.tensor([[15.0, 2.0, -1.0]] * 4)
    s.omega[:] = torch.tensor([[0.1, -0.2, 0.3]] * 4)
    state = [t.numpy().astype(np.float64) for t in (s.position, s.quaternion, s.velocity, s.omega)]
    assert np.all(sim.hull_loads().numpy() == 0.0)
    dry = reference.hull_loads(refb.vertices_cg, refb.faces, refb.coeffs, *state, sim.config.dt_s)
    assert np.all(dry.force == 0.0) and np.all(dry.torque == 0.0)
    # The thesis model's panels do take eq. 3.5 there (a drag against the motion).
    panels = HullCoefficients.from_configs(shipped, sim.config)
    shipped_dry = reference.hull_loads(
        refb.vertices_cg, refb.faces, panels, *state, sim.config.dt_s
    )
    assert shipped_dry.force[0, 0] < -1e3
    # So the forward air drag of a boat at rest in a head wind is Isherwood's alone: q A_T C_X(0).
    speed = 12.0
    f_x = wind_loads(boat, speed, np.pi, 0.0, 0.0, 0.0)[0]
    c_x0 = isherwood_1972_nodes(boat)[0, 0]
    assert f_x == pytest.approx(-0.5 * boat.air.rho_air * speed**2 * boat.air.A_T * c_x0)


PLANING = dict(
    pressure_law="planing", planing_lift_slope=0.55, planing_relief=0.8, planing_beam_m=4.14
)


@pytest.mark.slow  # the planing boat's own kernel compile (~20 s); make test-slow
def test_planing_kernel_matches_numpy_twin_in_waves():
    """Random poses and velocities (forward, astern, drifting) on a wind sea, slamming on."""
    sea = SeaStates(256.0, 64, [12.0], [0.7], seed=3)
    sim = VesselSim(
        16,
        boat=dataclasses.replace(
            load_boat_config(),
            hydro=dataclasses.replace(load_boat_config().hydro, **PLANING),
        ),
        water=sea,
        wind=False,
        seed=5,
        sim=dataclasses.replace(load_sim_config(), substeps=1),
    )
    rng = np.random.default_rng(8)
    sim.assign_seas(np.zeros(16, np.int32), rng.uniform(0.0, 256.0, (16, 2)))
    sea.update(4.1)
    sim.reset(torch.arange(16))
    pos, quat, vel, omega = random_poses(sim, rng, heave=0.3, tilt=0.15, sea=sea)
    vel[:, :2] *= 2.0  # planing speeds: up to ~25 m/s
    sim.state.velocity[:] = torch.tensor(vel)
    vel = sim.state.velocity.numpy().astype(np.float64)
    got = sim.hull_loads().numpy().astype(np.float64)
    ref = reference_in_sea(sim, sea, pos, quat, vel, omega)
    assert reference.reference_from_sim(sim).coeffs.planing
    assert_loads_close(got, ref, sim)
    # The law is in play: eq. 3.10 gives other loads for the same poses.
    plain = dataclasses.replace(reference.reference_from_sim(sim).coeffs, planing=False)
    eq310 = reference_in_sea(sim, sea, pos, quat, vel, omega, coeffs=plain)
    assert np.abs(eq310.force - ref.force).max() > 0.05 * sim.boat.weight_n
