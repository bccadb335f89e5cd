"""Where the resistance goes: the parts of the forces against a boat's motion, from the NumPy twin.

:func:`resistance_parts` evaluates :mod:`vessel.reference` (the float64 twin of the step kernel's
loads) at the simulator's current state, once with every term and once with each term switched
off, and projects the differences on the boat's horizontal direction of motion. Slamming is left
out (zero in steady calm-water running); the drive legs are taken at zero rpm, so their part is
the leg's lift and drag without the thrust.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from vessel import reference
from vessel.forces import HullCoefficients
from vessel.hull import HullMesh
from vessel.sim_config import SimConfig
from vessel.wind import wind_loads

TRANSOM_NORMAL_X = -0.9
"""A face whose outward normal has an x component below this faces aft: the transom (-)."""


@dataclass(frozen=True)
class ResistanceParts:
    """Horizontal forces against the motion (N) and vertical forces (N) of the steady state."""

    hydrostatic_n: float
    """Hydrostatic pressure on the hull (eqs. 3.6-3.7), horizontal (N)."""
    pressure_drag_n: float
    """Pressure and suction drag (eq. 3.10), horizontal (N)."""
    friction_n: float
    """Friction (eqs. 3.8-3.9), horizontal (N)."""
    hull_air_n: float
    """Air on the hull's dry faces (eq. 3.5), horizontal (N)."""
    wind_n: float
    """Isherwood loads of the apparent wind (eq. 3.17), horizontal (N)."""
    legs_n: float
    """Drive-leg lift, horizontal (N)."""
    transom_n: float
    """All hull terms on the transom's faces, horizontal (N; included in the above)."""
    buoyancy_n: float
    """Hydrostatic pressure on the hull, vertical (N)."""
    dynamic_lift_n: float
    """Pressure and suction drag (eq. 3.10), vertical (N)."""

    @property
    def water_n(self) -> float:
        """The water's part: hydrostatic + pressure drag + friction (N)."""
        return self.hydrostatic_n + self.pressure_drag_n + self.friction_n

    @property
    def air_n(self) -> float:
        """The air's part: hull faces and Isherwood (N)."""
        return self.hull_air_n + self.wind_n

    @property
    def total_n(self) -> float:
        """Everything but the thrust (N)."""
        return self.water_n + self.air_n + self.legs_n


def resistance_parts(sim, hull: HullMesh, sim_config: SimConfig) -> list[ResistanceParts]:
    """The parts of every boat of ``sim`` (a :class:`vessel.sim.VesselSim` simulating ``hull``
    with ``sim_config``) at its current state, one :class:`ResistanceParts` per boat."""
    state = sim.state.buffer.to(torch.float64).cpu().numpy()
    pos, quat, vel, omega = state[:, 0:3], state[:, 3:7], state[:, 7:10], state[:, 10:13]
    rot = reference.quat_matrix(quat)
    heading = rot[:, :, 0] * np.array([1.0, 1.0, 0.0])
    motion = np.where(
        (np.linalg.norm(vel[:, :2], axis=1) > 1e-6)[:, None], vel * [1.0, 1.0, 0.0], heading
    )
    motion /= np.linalg.norm(motion, axis=1, keepdims=True)
    cg = np.asarray(sim.boat.cg_m, dtype=np.float64)
    vertices_cg = hull.vertices - cg
    transom = np.flatnonzero(hull.face_normals[:, 0] < TRANSOM_NORMAL_X)
    coeffs = dataclasses.replace(
        HullCoefficients.from_configs(sim.boat, sim_config), slamming_scale=0.0
    )
    no_air = dataclasses.replace(coeffs, C_air=0.0)
    # Without the velocity-dependent pressure: eq. 3.10 at zero, or the planing law's dynamic
    # pressure and its relief of the hydrostatics (so the relief counts as pressure, not friction).
    no_drag = dataclasses.replace(no_air, C_PD1=0.0, C_PD2=0.0, C_SD1=0.0, C_SD2=0.0, planing=False)

    def hull_force(c, faces=None, still=False):
        f = hull.faces if faces is None else hull.faces[faces]
        v, o = (np.zeros_like(vel), np.zeros_like(omega)) if still else (vel, omega)
        return reference.hull_loads(vertices_cg, f, c, pos, quat, v, o, sim_config.dt_s).force

    full, air_off, drag_off = hull_force(coeffs), hull_force(no_air), hull_force(no_drag)
    static = hull_force(no_air, still=True)
    transom_force = hull_force(coeffs, faces=transom)
    vel_body = np.einsum("bji,bj->bi", rot, vel)
    fx, fy, _ = wind_loads(
        sim.boat, 0.0, 0.0, np.arctan2(heading[:, 1], heading[:, 0]), vel_body[:, 0], vel_body[:, 1]
    )
    wind_world = np.einsum("bij,bj->bi", rot, np.stack([fx, fy, np.zeros_like(fx)], -1))
    legs_body, _ = reference.drive_loads(
        sim.boat.drives,
        cg,
        sim.boat.hydro.rho_water,
        sim_config.drive_leg_area_m2,
        sim_config.drive_leg_lift_slope,
        sim_config.drive_leg_lift_max,
        np.zeros((sim.num_boats, len(sim.boat.drives))),
        sim.state.drives[:, :, 1].to(torch.float64).cpu().numpy(),
        vel_body,
        omega,
        sim.boat.legs,
    )
    legs_world = np.einsum("bij,bj->bi", rot, legs_body)

    def against(force):
        return -np.einsum("bi,bi->b", force, motion)

    return [
        ResistanceParts(
            hydrostatic_n=float(against(static)[b]),
            pressure_drag_n=float(against(air_off - drag_off)[b]),
            friction_n=float(against(drag_off - static)[b]),
            hull_air_n=float(against(full - air_off)[b]),
            wind_n=float(against(wind_world)[b]),
            legs_n=float(against(legs_world)[b]),
            transom_n=float(against(transom_force)[b]),
            buoyancy_n=float(static[b, 2]),
            dynamic_lift_n=float((air_off - drag_off)[b, 2]),
        )
        for b in range(sim.num_boats)
    ]
