"""Calm-water hydrostatics against Archimedes, box formulas, and trimesh's independent plane slicing."""

import numpy as np
import pytest
import trimesh

from vessel.config import load_boat_config
from vessel.hull import check_hull, default_hull
from vessel.hydrostatics import (
    HydrostaticsError,
    hydrostatics,
    level_centre_of_buoyancy,
    rotation,
    settle,
)

RHO = 1025.0
L, B, H = 10.0, 4.0, 2.0


@pytest.fixture(scope="module")
def box():
    return check_hull(trimesh.creation.box(extents=(L, B, H)), "box")


@pytest.fixture(scope="module")
def hull():
    return default_hull()


@pytest.fixture(scope="module")
def boat():
    return load_boat_config()


def _trimesh_reference(mesh, heave, roll, pitch):
    """Displaced volume, centre of buoyancy and waterplane area by trimesh (independent code)."""
    posed = trimesh.Trimesh(
        mesh.vertices @ rotation(roll, pitch).T + [0.0, 0.0, heave], mesh.faces, process=False
    )
    wet = trimesh.intersections.slice_mesh_plane(
        posed, plane_normal=[0, 0, -1], plane_origin=[0, 0, 0], cap=False
    )
    tri = wet.triangles  # tetrahedra from the origin, which lies on the waterplane
    six_vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    volume = six_vol.sum() / 6.0
    centre = (six_vol[:, None] * tri.sum(axis=1)).sum(axis=0) / 24.0 / volume
    section, _ = posed.section(plane_origin=[0, 0, 0], plane_normal=[0, 0, 1]).to_2D()
    return volume, centre, section.area


def test_box_floats_at_the_archimedes_draft(box):
    mass = 20000.0
    eq = settle(box, mass, (0.0, 0.0, -0.5), RHO)
    draft = mass / (RHO * L * B)  # Archimedes, wall-sided
    hs = eq.hydrostatics
    assert hs.draft_m == pytest.approx(draft, rel=1e-6)  # spec asks 2 %; the solver is exact
    assert hs.displaced_volume_m3 == pytest.approx(mass / RHO, rel=1e-9)
    assert hs.waterplane_area_m2 == pytest.approx(L * B, rel=1e-12)
    assert abs(eq.roll_rad) < 1e-9 and abs(eq.pitch_rad) < 1e-9
    # Centre of buoyancy half the draft down; waterplane second moments L B^3/12 and B L^3/12.
    np.testing.assert_allclose(hs.centre_of_buoyancy_m, [0.0, 0.0, -draft / 2], atol=1e-9)
    np.testing.assert_allclose(
        hs.waterplane_inertia_m4[:2], [L * B**3 / 12, B * L**3 / 12], rtol=1e-9
    )
    # GM = KB + BM - KG with KB = T/2, BM = I/V, KG measured from the keel at -H/2.
    kg = -0.5 - (-H / 2)
    volume = mass / RHO
    assert eq.gm_transverse_m == pytest.approx(draft / 2 + L * B**3 / 12 / volume - kg, rel=1e-6)
    assert eq.gm_longitudinal_m == pytest.approx(draft / 2 + B * L**3 / 12 / volume - kg, rel=1e-6)


def test_heeled_box_matches_wall_sided_formula(box):
    # Wall-sided box heeled by phi with draft T on the centreline (the waterline stays on the
    # sides): volume L B T, and in the heeled body frame the centre of buoyancy moves
    # B^2 tan(phi) / (12 T) toward the low side and rises B^2 tan^2(phi) / (24 T) (textbook result).
    draft, phi = 0.8, np.radians(5.0)
    heave = (H / 2 - draft) * np.cos(phi)  # puts the centreline waterline point on z = 0
    hs = hydrostatics(box, heave_m=heave, roll_rad=phi)
    assert hs.displaced_volume_m3 == pytest.approx(L * B * draft, rel=1e-9)
    body_centre = rotation(phi, 0.0).T @ (hs.centre_of_buoyancy_m - [0.0, 0.0, heave])
    tan = np.tan(phi)
    expected = [
        0.0,
        -(B**2) * tan / (12 * draft),  # positive roll puts starboard (-y) down
        -H / 2 + draft / 2 + B**2 * tan**2 / (24 * draft),
    ]
    np.testing.assert_allclose(body_centre, expected, atol=1e-9)
    assert hs.waterplane_area_m2 == pytest.approx(L * B / np.cos(phi), rel=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_random_poses_match_trimesh_slicing(hull, seed):
    gen = np.random.default_rng(seed)
    heave = -gen.uniform(0.3, 1.8)
    roll, pitch = gen.uniform(-0.4, 0.4), gen.uniform(-0.15, 0.15)
    hs = hydrostatics(hull, heave, roll, pitch)
    volume, centre, area = _trimesh_reference(hull, heave, roll, pitch)
    assert hs.displaced_volume_m3 == pytest.approx(volume, rel=1e-9)
    np.testing.assert_allclose(hs.centre_of_buoyancy_m, centre, atol=1e-9)
    assert hs.waterplane_area_m2 == pytest.approx(area, rel=1e-9)


def test_volume_derivative_is_the_waterplane_area(hull):
    # dV/d(heave) = -A_wp: calculus ties the volume integral to the waterplane integral.
    heave, roll, pitch, step = -0.8, 0.05, 0.02, 1e-5
    up = hydrostatics(hull, heave + step, roll, pitch).displaced_volume_m3
    down = hydrostatics(hull, heave - step, roll, pitch).displaced_volume_m3
    area = hydrostatics(hull, heave, roll, pitch).waterplane_area_m2
    assert -(up - down) / (2 * step) == pytest.approx(area, rel=1e-6)


def test_default_hull_floats_level_with_its_displacement_equal_to_its_mass(hull, boat):
    eq = settle(hull, boat.mass_kg, boat.cg_m, boat.hydro.rho_water)
    displaced_mass = eq.hydrostatics.displaced_volume_m3 * boat.hydro.rho_water
    assert displaced_mass == pytest.approx(boat.mass_kg, rel=0.01)
    # The CG is the level centre of buoyancy rounded to 1 cm; 1 cm over GM_L ~ 28 m is ~0.02 deg.
    assert abs(np.degrees(eq.pitch_rad)) < 0.1
    assert abs(np.degrees(eq.roll_rad)) < 1e-6  # symmetric hull, CG on the centreline
    assert eq.gm_transverse_m > 0.5  # stable in roll
    assert 0.6 < eq.hydrostatics.draft_m < 1.0
    # Equilibrium: the centre of buoyancy lies plumb under the CG.
    np.testing.assert_allclose(
        eq.hydrostatics.centre_of_buoyancy_m[:2], eq.cg_world_m[:2], atol=1e-6
    )


def test_moving_the_cg_aft_trims_by_the_stern_by_the_metacentric_amount(hull, boat):
    rho, mass = boat.hydro.rho_water, boat.mass_kg
    centred = level_centre_of_buoyancy(hull, mass, rho)
    level = settle(hull, mass, centred, rho)
    shift = 0.3
    aft = settle(hull, mass, centred - [shift, 0.0, 0.0], rho)
    assert abs(level.pitch_rad) < 1e-8
    # Small-angle trimming moment: tan(theta) = -shift / GM_L (bow up for a CG moved aft).
    assert np.tan(aft.pitch_rad) == pytest.approx(-shift / level.gm_longitudinal_m, rel=0.1)


def test_too_heavy_hull_sinks_with_a_clear_error(box):
    with pytest.raises(HydrostaticsError, match="sinks"):
        settle(box, RHO * L * B * H * 1.01, (0.0, 0.0, 0.0), RHO)
