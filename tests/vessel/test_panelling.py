"""The coarse panelling of the generated hull (vessel.panelling), checked against trimesh."""

import dataclasses

import numpy as np
import pytest
import trimesh

from vessel.config import load_boat_config
from vessel.hull import load_hull
from vessel.hydrostatics import settle
from vessel.panelling import simulation_hull
from vessel.sim_config import PanellingConfig

SHIPPED = PanellingConfig(
    coarse=True, stations=24, bottom_panels=3, side_panels=1, deck_panels=1, tolerance=0.01
)
"""The panelling certify/certify.toml and rl/env.toml ship (tests/rl checks they agree)."""


def test_the_coarse_hull_keeps_the_hydrostatics_within_tolerance_or_is_not_used():
    boat = load_boat_config()
    coarse, note = simulation_hull(boat, SHIPPED)
    own = load_hull(boat.hull_mesh_path)
    assert len(coarse.faces) < len(own.faces) / 3 and "coarse panelling" in note
    # Independent reference: trimesh's closed-mesh volume, and its horizontal sections (shapely
    # areas) at the shipped hull's rest pose: the waterplane area and, integrated over depth, the
    # displaced volume.
    eq = settle(own, boat.mass_kg, np.asarray(boat.cg_m), boat.hydro.rho_water)

    def figures(hull):
        mesh = hull.to_trimesh()
        mesh.apply_transform(
            trimesh.transformations.euler_matrix(eq.roll_rad, eq.pitch_rad, 0.0, "sxyz")
        )
        mesh.apply_translation([0.0, 0.0, eq.heave_m])
        depths = np.linspace(mesh.bounds[0, 2] + 1e-4, 0.0, 80)

        def area(z):
            section = mesh.section(plane_origin=[0.0, 0.0, z], plane_normal=[0.0, 0.0, 1.0])
            return section.to_2D()[0].area

        areas = np.array([area(z) for z in depths])
        return np.array([hull.volume_m3, np.trapezoid(areas, depths), areas[-1]])

    reference = figures(own)
    assert reference[1] == pytest.approx(
        boat.mass_kg / boat.hydro.rho_water, rel=5e-3
    )  # Archimedes
    assert np.allclose(figures(coarse), reference, rtol=SHIPPED.tolerance)
    strict = dataclasses.replace(SHIPPED, tolerance=1e-6)
    fallback, note = simulation_hull(boat, strict)
    assert len(fallback.faces) == len(own.faces) and "full mesh" in note
    assert simulation_hull(boat, dataclasses.replace(SHIPPED, coarse=False))[1] is None


def test_bad_panelling_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="stations"):
        dataclasses.replace(SHIPPED, stations=2)
    with pytest.raises(ValueError, match="tolerance"):
        dataclasses.replace(SHIPPED, tolerance=0.0)
