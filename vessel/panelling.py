"""A coarser panelling of the generated planing hull, shared by certification and training.

The hull loads cost ~99 % of a simulator step, in proportion to the triangles. The generated hull's
cross sections are straight keel-chine, chine-sheer and deck lines, so fewer panels across them
leave the shape unchanged; fewer stations approximate the planform more coarsely. The coarse hull
is used only when the boat's own mesh is the generated one and the coarse mesh's calm-water
hydrostatics (equilibrium draft, displaced volume, waterplane area, GM_T, GM_L) stay within a
tolerance of it. Training and certification use the same :func:`simulation_hull`, so a policy is
certified on the plant it was trained on.
"""

from __future__ import annotations

import numpy as np

from vessel.config import BoatConfig
from vessel.hull import HullMesh, PlaningHullShape, load_hull, planing_hull
from vessel.hydrostatics import settle
from vessel.sim_config import PanellingConfig


def _vertex_set(hull: HullMesh) -> np.ndarray:
    """The vertices in lexicographic order (a loaded STL keeps the points, not their order)."""
    v = np.round(hull.vertices, 4)
    return v[np.lexsort(v.T[::-1])]


def _hydrostatic_figures(hull: HullMesh, boat: BoatConfig) -> np.ndarray:
    """Equilibrium draft, displaced volume, waterplane area, GM_T and GM_L of ``hull``."""
    eq = settle(hull, boat.mass_kg, np.asarray(boat.cg_m), boat.hydro.rho_water)
    hs = eq.hydrostatics
    return np.array(
        [
            hs.draft_m,
            hs.displaced_volume_m3,
            hs.waterplane_area_m2,
            eq.gm_transverse_m,
            eq.gm_longitudinal_m,
        ]
    )


def simulation_hull(boat: BoatConfig, settings: PanellingConfig) -> tuple[HullMesh, str | None]:
    """The hull to simulate: the coarse panelling if it may be used, else the boat's mesh.

    Returns the mesh and a note saying which one and why (None for the boat's mesh by choice).
    """
    own = load_hull(boat.hull_mesh_path)
    if not settings.coarse:
        return own, None
    generated = planing_hull(boat.loa_m, boat.beam_m, boat.depth_m)
    if own.faces.shape != generated.faces.shape or not np.allclose(
        _vertex_set(own), _vertex_set(generated), atol=1e-4
    ):
        return own, f"hull: {boat.hull_mesh_path} is not the generated planing hull; used as is"
    coarse = planing_hull(
        boat.loa_m,
        boat.beam_m,
        boat.depth_m,
        PlaningHullShape(
            n_stations=settings.stations,
            n_bottom=settings.bottom_panels,
            n_side=settings.side_panels,
            n_deck=settings.deck_panels,
        ),
    )
    ref, got = _hydrostatic_figures(own, boat), _hydrostatic_figures(coarse, boat)
    worst = float(np.max(np.abs(got / ref - 1.0)))
    if worst > settings.tolerance:
        return own, (
            f"hull: the coarse panelling's hydrostatics differ by {100 * worst:.2f} % "
            f"(> {100 * settings.tolerance:g} %); the full mesh is used"
        )
    return coarse, (
        f"hull: coarse panelling, {len(coarse.faces)} of {len(own.faces)} triangles; "
        f"draft, displacement, waterplane area and GMs within {100 * worst:.2f} %"
    )
