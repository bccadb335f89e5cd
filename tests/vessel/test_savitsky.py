"""The simulated hull against Savitsky's planing method (openplaning): vessel.trials.

* the prismatic hull parameters against trimesh's plane sections of the shipped mesh and the
  generator's shape (vessel.hull.PlaningHullShape);
* the towing trial's internal consistency: steady, Newton's balance of its parts, Archimedes at
  zero speed;
* openplaning's own steady equilibrium;
* the issue's acceptance at 20, 25, 30 kn and two displacements (slow).

The boat is the calibrated one, the shipped vessel/boats/test_boat.toml (the planing pressure law); the
hull parameters are the shipped mesh's, which every boat file shares.
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest

from taichi_ocean import runtime, units

runtime.init("cpu")

from vessel.config import load_boat_config  # noqa: E402
from vessel.hull import PlaningHullShape, load_hull  # noqa: E402
from vessel.hydrostatics import hydrostatics  # noqa: E402
from vessel.panelling import simulation_hull  # noqa: E402
from vessel.sim_config import load_sim_config  # noqa: E402
from vessel.trials.equilibrium import equilibrium  # noqa: E402
from vessel.trials.planing_hull import (  # noqa: E402
    TRANSOM_OFFSET_M,
    planing_hull_parameters,
    wetted_lengths,
)
from vessel.trials.savitsky import planing_boat, savitsky  # noqa: E402
from vessel.trials.towing import (  # noqa: E402
    compare,
    load_towing_config,
    run_trials,
    towing_boat,
)

BOAT = load_boat_config()
CONFIG = load_towing_config()
SPEED_30_KN = units.knots_to_ms(30.0)
STEADY_TRIM_DEG = 0.1
"""Largest trim swing over a steady run's window (deg). Porpoising swings by degrees; the planing
hull keeps a ripple of 0.05 deg peak to peak at 20 kn, 15 t, the same after 10, 30 and 60 s of
free running and at half the time step, where the linearised heave-pitch modes decay."""


@pytest.fixture(scope="module")
def mesh():
    return load_hull(BOAT.hull_mesh_path)


def trimesh_station(mesh, x):
    """Keel, starboard chine half-breadth and deadrise of the section at x, by trimesh.

    Independent of vessel.trials.planing_hull: trimesh's plane section, a least-squares line
    through the bottom points near the keel (the deadrise), and the chine as the outermost section
    point on that line (a hard chine ends the straight bottom; between the generator's stations
    its twisted panels bend the line by ~0.1 deg)."""
    points = mesh.to_trimesh().section(plane_origin=[x, 0, 0], plane_normal=[1, 0, 0]).vertices
    keel = points[np.argmin(points[:, 2])]
    side = points[points[:, 1] <= keel[1] + 1e-9]
    dy, dz = np.abs(side[:, 1] - keel[1]), side[:, 2] - keel[2]
    near = (dy < 0.25 * dy.max()) & (dz < 0.5 * dz.max())  # the bottom, not the deck
    slope = np.sum(dy[near] * dz[near]) / np.sum(dy[near] ** 2)
    on_line = np.abs(dz - slope * dy) < 3e-3 * dy + 1e-6  # within ~0.2 deg of the bottom line
    return keel, float(dy[on_line].max()), math.degrees(math.atan(slope))


def test_hull_parameters_match_trimesh_sections_and_the_generator(mesh):
    params = planing_hull_parameters(mesh, BOAT)
    shape = PlaningHullShape()
    lo, _ = mesh.to_trimesh().bounds
    x_t = float(lo[0])
    keel, half, deadrise = trimesh_station(mesh, x_t + TRANSOM_OFFSET_M)
    print(f"transom: chine beam {params.chine_beam_m:.4f} m (trimesh {2 * half:.4f}), deadrise "
          f"{params.deadrise_deg:.3f} deg (trimesh {deadrise:.3f})")  # fmt: skip
    assert params.chine_beam_m == pytest.approx(2 * half, abs=1e-3)
    assert params.deadrise_deg == pytest.approx(deadrise, abs=0.05)
    # The generator's transom section (the station 1 cm forward widens the beam by 0.5 mm).
    assert params.chine_beam_m == pytest.approx(
        shape.chine_half_beam_transom * BOAT.beam_m, abs=1e-3
    )
    assert params.deadrise_deg == pytest.approx(shape.deadrise_transom_deg, abs=0.05)
    # The mid station (the CG's): trimesh, and the generator's planform and deadrise laws.
    x_mid = BOAT.cg_m[0]
    _, half_mid, deadrise_mid = trimesh_station(mesh, x_mid)
    s = (x_mid + 0.5 * BOAT.loa_m) / BOAT.loa_m
    widening = (shape.chine_half_beam_max - shape.chine_half_beam_transom) * s / shape.s_max_beam
    rise = (shape.deadrise_bow_deg - shape.deadrise_transom_deg) * s**2
    assert params.chine_beam_mid_m == pytest.approx(2 * half_mid, abs=1e-3)
    assert params.chine_beam_mid_m == pytest.approx(
        (shape.chine_half_beam_transom + widening) * BOAT.beam_m, abs=2e-3
    )
    assert params.deadrise_mid_deg == pytest.approx(deadrise_mid, abs=0.1)
    assert params.deadrise_mid_deg == pytest.approx(shape.deadrise_transom_deg + rise, abs=0.1)
    # CG and thrust line from the bounding box (keel = lowest point) and the config.
    assert params.lcg_m == pytest.approx(BOAT.cg_m[0] - x_t, abs=1e-9)
    assert params.vcg_m == pytest.approx(BOAT.cg_m[2] - float(keel[2]), abs=1e-6)
    assert params.vcg_m == pytest.approx(BOAT.cg_m[2] - float(lo[2]), abs=1e-6)
    assert params.mid_station_m == pytest.approx(params.lcg_m)
    drive_x = np.mean([d.position_m[0] for d in BOAT.drives])
    drive_z = np.mean([d.position_m[2] for d in BOAT.drives])
    assert params.thrust_lcg_m == pytest.approx(drive_x - x_t, abs=1e-9)
    assert params.thrust_vcg_m == pytest.approx(drive_z - float(lo[2]), abs=1e-6)
    assert params.keel_angle_deg == pytest.approx(0.0, abs=1e-6)  # the keel is straight aft
    assert params.thrust_angle_deg == pytest.approx(0.0, abs=1e-6)
    assert params.pitch_gyradius_m == pytest.approx(math.sqrt(BOAT.inertia_kgm2[1] / BOAT.mass_kg))
    assert params.mass_kg == BOAT.mass_kg
    assert planing_hull_parameters(mesh, BOAT, mass_kg=18000.0).mass_kg == 18000.0


def test_wetted_lengths_of_a_trimmed_pose(mesh):
    """The keel: straight aft of the forefoot, so at trim tau with the transom's keel d deep its
    wetted length is d / sin(tau). The chine: trimesh's chine at the computed length lies on the
    water."""
    tau, depth = math.radians(6.0), 0.8
    x_t = float(mesh.vertices[:, 0].min())
    pitch = -tau  # bow up
    heave = -depth + x_t * math.sin(pitch)
    keel, chine = wetted_lengths(mesh, heave, 0.0, pitch)
    assert keel == pytest.approx(depth / math.sin(tau), rel=1e-6)
    assert 0.0 < chine < keel
    x_c = x_t + chine
    _, half, _ = trimesh_station(mesh, x_c)
    points = mesh.to_trimesh().section(plane_origin=[x_c, 0, 0], plane_normal=[1, 0, 0]).vertices
    z_chine = points[np.argmin(np.abs(np.abs(points[:, 1]) - half)), 2]
    z_world = heave - x_c * math.sin(pitch) + z_chine * math.cos(pitch)
    assert abs(z_world) < 5e-3


def test_openplaning_solves_its_own_equilibrium(mesh):
    params = planing_hull_parameters(mesh, BOAT)
    rho, nu = BOAT.hydro.rho_water, BOAT.hydro.nu_water
    filters = list(warnings.filters)
    result = savitsky(params, SPEED_30_KN, CONFIG.oracle, rho, nu)
    assert warnings.filters == filters  # openplaning's filter changes do not leak
    boat = planing_boat(params, SPEED_30_KN, CONFIG.oracle, rho, nu)
    boat.tau, boat.z_wl = result.trim_deg, result.cg_height_m
    boat.get_forces()
    assert abs(boat.net_force[1]) < 1e-3 * params.weight_n  # heave balanced
    assert abs(boat.net_force[2]) < 1e-3 * params.weight_n * params.lcg_m  # pitch balanced
    assert result.resistance_n == pytest.approx(result.hydrodynamic_n + result.friction_n)
    tau = math.radians(result.trim_deg)
    assert result.hydrodynamic_n == pytest.approx(result.lift_n * math.tan(tau), rel=1e-9)
    print(f"openplaning 30 kn 15 t: R {result.resistance_n:.0f} N, trim {result.trim_deg:.2f} deg")


@pytest.fixture(scope="module")
def trials():
    """The 15 t boat at rest and at 30 kn (one simulation)."""
    return run_trials(BOAT, [0.0, SPEED_30_KN], CONFIG)


def test_the_trials_are_steady_below_max_rpm(trials):
    drives = towing_boat(BOAT, CONFIG).drives
    for r in trials:
        assert r.is_steady(CONFIG.steady_speed_tolerance_ms), r
        assert all(rpm < d.max_rpm for rpm, d in zip(r.rpm, drives))
        assert r.thrust_n == pytest.approx(sum(d.thrust_n(rpm) for rpm, d in zip(r.rpm, drives)))
    running = trials[1]
    assert running.trim_variation_deg < STEADY_TRIM_DEG  # no porpoising
    assert running.sinkage_m < 0.0  # it rises on the plane


def test_the_thrust_balances_the_loads_in_the_steady_state(trials):
    """Newton: the thrust's horizontal part equals the parts of the resistance, summed from the
    NumPy twin (hull terms, Isherwood, legs); the lift carries the weight."""
    r = trials[1]
    assert r.resistance_n == pytest.approx(r.parts.total_n, rel=5e-3)
    assert r.water_resistance_n == pytest.approx(r.parts.water_n, rel=5e-3)
    assert r.parts.hydrostatic_n == pytest.approx(0.0, abs=1.0)  # calm water: Archimedes
    # Straight ahead the foil legs carry no lift, only their profile drag 1/2 rho U^2 A C_D0.
    legs = BOAT.legs
    profile = 0.5 * BOAT.hydro.rho_water * r.speed_ms**2 * legs.area_m2 * legs.profile_drag
    assert r.parts.legs_n == pytest.approx(len(BOAT.drives) * profile, rel=0.02)
    lift = (
        r.parts.buoyancy_n
        + r.parts.dynamic_lift_n
        + r.thrust_n * math.sin(math.radians(r.trim_deg))
    )
    assert lift == pytest.approx(BOAT.weight_n, rel=1e-2)
    print(f"30 kn, 15 t: thrust {r.thrust_n:.0f} N, resistance {r.resistance_n:.0f} N "
          f"(water {r.water_resistance_n:.0f}), trim {r.trim_deg:.2f} deg")  # fmt: skip


def test_the_force_balance_finds_the_state_the_simulator_runs_in(trials):
    """Two independent routes to the steady state: the simulator run in time (the towing trial)
    and the force and moment balance solved on the NumPy twin (vessel.trials.equilibrium), air
    off on both sides."""
    r = trials[1]
    hull, _ = simulation_hull(BOAT, load_sim_config().panelling)
    eq = equilibrium(BOAT, SPEED_30_KN, hull, load_sim_config())
    assert eq.residual < 1e-9
    assert eq.resistance_n == pytest.approx(r.water_resistance_n, rel=5e-3)
    assert eq.trim_deg == pytest.approx(r.trim_deg, abs=0.05)
    assert eq.cg_height_m == pytest.approx(r.cg_height_m, abs=5e-3)


def test_at_zero_speed_the_boat_displaces_its_weight(trials):
    """Archimedes: the pose the trial measures at rest (started 5 cm high) displaces m / rho, by
    the exact NumPy hydrostatics of the simulated mesh and by the hull kernel, and the CG is back
    at its rest height."""
    r = trials[0]
    hull, _ = simulation_hull(towing_boat(BOAT, CONFIG), load_sim_config().panelling)
    volume = hydrostatics(hull, r.heave_m, r.roll_rad, r.pitch_rad).displaced_volume_m3
    archimedes = BOAT.mass_kg / BOAT.hydro.rho_water
    assert volume == pytest.approx(archimedes, rel=5e-3)
    assert r.displaced_volume_m3 == pytest.approx(archimedes, rel=5e-3)
    assert abs(r.sinkage_m) < 5e-3
    assert r.thrust_n < 10.0


# The acceptance.
CASES = [
    pytest.param(m, kn, id=f"{kn:.0f}kn-{m / 1000:.0f}t")
    for m in (BOAT.mass_kg, CONFIG.loaded_mass_kg)
    for kn in CONFIG.speeds_kn
]


@pytest.fixture(scope="module")
def comparisons():
    """Simulator and openplaning at every speed and displacement of towing.toml."""
    return {
        (c.sim.mass_kg, round(units.ms_to_knots(c.sim.target_speed_ms), 6)): c
        for c in compare(BOAT, CONFIG)
    }


def _case(comparisons, mass, kn):
    c = comparisons[(mass, round(kn, 6))]
    print(
        f"{kn:.0f} kn, {mass / 1000:.0f} t: R sim {c.sim.water_resistance_n:.0f} N, Savitsky "
        f"{c.oracle.resistance_n:.0f} N (ratio {c.resistance_ratio:.3f}); trim sim "
        f"{c.sim.trim_deg:.2f} deg, Savitsky {c.oracle.trim_deg:.2f} deg"
    )
    return c


@pytest.mark.slow
def test_every_comparison_run_is_steady(comparisons):
    """Not marked: a run that is not steady must fail, whatever the comparison gives."""
    assert len(comparisons) == len(CASES)
    for c in comparisons.values():
        assert c.sim.is_steady(CONFIG.steady_speed_tolerance_ms), c.sim
        assert c.sim.trim_variation_deg < STEADY_TRIM_DEG, c.sim


@pytest.mark.slow
@pytest.mark.parametrize(("mass", "kn"), CASES)
def test_resistance_within_tolerance_of_savitsky(comparisons, mass, kn):
    c = _case(comparisons, mass, kn)
    assert abs(c.resistance_ratio - 1.0) <= CONFIG.acceptance.resistance_tolerance


@pytest.mark.slow
@pytest.mark.parametrize(("mass", "kn"), CASES)
def test_trim_within_tolerance_of_savitsky(comparisons, mass, kn):
    c = _case(comparisons, mass, kn)
    assert abs(c.trim_difference_deg) <= CONFIG.acceptance.trim_tolerance_deg


def test_the_loaded_case_keeps_the_cg_and_the_radii_of_gyration():
    from vessel.trials.manoeuvres import loaded

    heavy = loaded(BOAT, CONFIG.loaded_mass_kg)
    assert heavy.cg_m == BOAT.cg_m
    radii = np.sqrt(np.divide(heavy.inertia_kgm2, heavy.mass_kg))
    assert np.allclose(radii, np.sqrt(np.divide(BOAT.inertia_kgm2, BOAT.mass_kg)))
    assert dataclasses.replace(heavy, mass_kg=BOAT.mass_kg, inertia_kgm2=BOAT.inertia_kgm2) == BOAT
