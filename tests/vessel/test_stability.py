"""The linearised heave-pitch system of the steady run (vessel.trials.stability) against
hydrostatics from trimesh and shapely at rest, and against Savitsky's porpoising chart and
openplaning's Faltinsen (2005) equations of motion at planing speed, on the calibrated boat."""

import math

import numpy as np
import pytest
import shapely
import trimesh

from taichi_ocean import runtime, units

runtime.init("cpu")

from vessel.config import load_boat_config  # noqa: E402
from vessel.panelling import simulation_hull  # noqa: E402
from vessel.sim import rotation  # noqa: E402
from vessel.sim_config import load_sim_config  # noqa: E402
from vessel.trials.manoeuvres import loaded  # noqa: E402
from vessel.trials.stability import (  # noqa: E402
    heave_pitch,
    oracle_heave_pitch,
    oscillatory_mode,
)

BOAT = load_boat_config()
SIM = load_sim_config()
HULL, _ = simulation_hull(BOAT, SIM.panelling)
FREQUENCY_RATIO_MIN = 0.7
"""The least damped mode's frequency over openplaning's: 0.75-0.85 on the six towing cases
(docs/physics.md); a regression guard, not a validation bar."""


def test_at_rest_the_stiffness_is_the_waterplane_s_and_the_damping_eq_3_10_s_linear_terms():
    """Still water: C_33 = rho g A, C_35 = C_53 = rho g S_x and C_55 = rho g (I_xx + V (z_B -
    z_G)), with the waterplane's area A (shapely) and its first and second moments about the CG's
    station (a quadrature of shapely's widths), and the centre of buoyancy from tetrahedra of trimesh's
    slice of the posed mesh."""
    system = heave_pitch(BOAT, 0.0, HULL, SIM)
    eq = system.equilibrium
    assert abs(eq.trim_deg) < 0.05  # the shipped CG floats level
    cg = np.asarray(BOAT.cg_m)
    pitch = -math.radians(eq.trim_deg)
    origin_z = eq.cg_height_m - float((rotation(0.0, pitch) @ cg)[2])
    posed = trimesh.Trimesh(
        HULL.vertices @ rotation(0.0, pitch).T + [0.0, 0.0, origin_z], HULL.faces, process=False
    )
    cg_world = rotation(0.0, pitch) @ cg + [0.0, 0.0, origin_z]
    section = posed.section(plane_origin=[0, 0, 0], plane_normal=[0, 0, 1])
    plane, _ = section.to_2D(to_2D=np.eye(4))  # keeps world x and y
    polygon = shapely.union_all(plane.polygons_full)
    area = polygon.area
    x = np.linspace(*polygon.bounds[0::2], 4001)
    widths = np.array([
        shapely.intersection(polygon, shapely.LineString([(xi, -50), (xi, 50)])).length for xi in x
    ])  # fmt: skip
    first = np.trapezoid(widths * (x - cg_world[0]), x)
    second = np.trapezoid(widths * (x - cg_world[0]) ** 2, x)
    wet = trimesh.intersections.slice_mesh_plane(
        posed, plane_normal=[0, 0, -1], plane_origin=[0, 0, 0], cap=False
    )
    tri = wet.triangles  # tetrahedra from the origin, which lies on the waterplane (open cap)
    six_vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    volume = six_vol.sum() / 6.0
    z_b = (six_vol * tri[:, :, 2].sum(axis=1)).sum() / 24.0 / volume
    rho_g = BOAT.hydro.rho_water * BOAT.g
    c = system.restoring
    assert np.trapezoid(widths, x) == pytest.approx(area, rel=1e-3)
    assert c[0, 0] == pytest.approx(rho_g * area, rel=0.01)
    assert c[0, 1] == pytest.approx(rho_g * first, rel=0.02, abs=0.01 * rho_g * area)
    assert c[1, 0] == pytest.approx(rho_g * first, rel=0.02, abs=0.01 * rho_g * area)
    assert c[1, 1] == pytest.approx(rho_g * (second + volume * (z_b - cg_world[2])), rel=0.01)
    # The damping at rest is eq. 3.10's linear terms, C_PD1 on the faces pushed into the water
    # and C_SD1 on those pulled out; the central difference takes their mean.
    linear = 0.5 * (BOAT.hydro.C_PD1 + BOAT.hydro.C_SD1)
    centres = wet.triangles_center - cg_world
    pitching = np.cross([0.0, -1.0, 0.0], centres)  # velocity per unit bow-up rate (level pose)
    v_n = np.einsum("ij,ij->i", pitching, wet.face_normals)
    b = system.damping
    assert b[0, 0] == pytest.approx(
        linear * np.sum(wet.area_faces * wet.face_normals[:, 2] ** 2), rel=0.01
    )
    assert b[1, 1] == pytest.approx(linear * np.sum(wet.area_faces * v_n**2), rel=0.02)


@pytest.mark.parametrize(("mass_kg", "kn"), [(15000.0, 30.0), (18000.0, 20.0)])
def test_planing_runs_are_stable_where_savitsky_s_chart_says_so(mass_kg, kn):
    """At 30 kn, 15 t (the design point) and 20 kn, 18 t (the least damped of the towing cases),
    Savitsky's chart puts the trim below the porpoising limit; every mode of the linearised
    simulator decays, and its least damped one oscillates near openplaning's frequency."""
    boat, speed = loaded(BOAT, mass_kg), units.knots_to_ms(kn)
    system, oracle = heave_pitch(boat, speed, HULL, SIM), oracle_heave_pitch(boat, speed)
    assert not oracle.chart_porpoises
    assert system.equilibrium.trim_deg < oracle.critical_trim_deg
    assert np.all(system.eigenvalues.real < 0.0), system.eigenvalues
    ours, theirs = oscillatory_mode(system.eigenvalues), oscillatory_mode(oracle.eigenvalues)
    print(f"{kn:.0f} kn {mass_kg / 1000:.0f} t: sim {ours:.3f}, openplaning {theirs:.3f}")
    assert FREQUENCY_RATIO_MIN <= ours.imag / theirs.imag <= 1.0 / FREQUENCY_RATIO_MIN
