"""The steady calm-water running attitude of a hull law, solved directly on the NumPy twin.

The towing trials (:mod:`vessel.trials.towing`) find the steady state by running the simulator;
this module finds it as Savitsky does, by force and moment balance, with the hull loads of
:func:`vessel.reference.hull_loads`: at speed U along world x, still air, the heave of the CG and
the trim tau (bow up, rotation about body y) are those where

    F_z + T sin(tau) = W,     M_y + (r_T x T e_x)_y = 0,     T = -F_x / cos(tau),

with (F, M) the hull's force and moment about the CG (world axes), T the thrust along the body x
axis e_x at the drives' mean position r_T, and W the weight. No time stepping, so the solution
exists whether or not it is stable: the towing trial tells which states the simulator holds.
``python -m vessel.trials.equilibrium --boat FILE`` prints it against openplaning for the towing
trials' speeds and displacements.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from taichi_ocean import units
from vessel import reference
from vessel.config import BoatConfig, load_boat_config
from vessel.forces import HullCoefficients
from vessel.hull import HullMesh, load_hull
from vessel.hydrostatics import settle
from vessel.panelling import simulation_hull
from vessel.sim_config import SimConfig, load_sim_config
from vessel.trials.manoeuvres import loaded
from vessel.trials.planing_hull import planing_hull_parameters
from vessel.trials.savitsky import savitsky
from vessel.trials.towing import TowingConfig, load_towing_config

STARTS = ((0.1, 2.0), (0.2, 4.0), (0.0, 6.0), (0.15, 3.0))
"""Starting points (CG rise above its calm-water rest height in m, trim in deg) of the solver; the
balance with the smallest residual wins (a planing hull may also balance bow down and deep)."""
TRIM_BOUNDS_DEG = (0.0, 15.0)
"""The trims searched (deg)."""
RISE_BOUNDS_M = (-0.5, 1.0)
"""The CG rises above its rest height searched (m)."""
TOLERANCE = 1e-12
"""Relative tolerance of the least-squares balance (-)."""


@dataclass(frozen=True)
class Equilibrium:
    """A steady running attitude (SI; degrees where named)."""

    speed_ms: float
    """Speed (m/s)."""
    mass_kg: float
    """Displacement mass (kg)."""
    cg_height_m: float
    """CG height above the calm water (m)."""
    trim_deg: float
    """Trim of the body x axis, bow up (deg)."""
    resistance_n: float
    """Horizontal water resistance, = T cos(tau) (N)."""
    residual: float
    """Largest normalised imbalance left: force / W, moment / (W L) (-)."""


def pitch_quaternion(trim_rad: float) -> np.ndarray:
    """(1, 4) quaternion of a bow-up trim (a rotation about body y by -trim)."""
    return np.array([[math.cos(-trim_rad / 2), 0.0, math.sin(-trim_rad / 2), 0.0]])


def equilibrium(
    boat: BoatConfig, speed_ms: float, hull: HullMesh, sim_config: SimConfig
) -> Equilibrium:
    """The steady attitude of ``boat`` at ``speed_ms`` in calm water and still air (module doc).

    ``hull`` is the mesh simulated (:func:`vessel.panelling.simulation_hull`); slamming is off
    (a steady state has no impacts) and so is eq. 3.5's panel air drag, so the resistance is the
    water's.
    """
    cg = np.asarray(boat.cg_m, dtype=np.float64)
    vertices = hull.vertices - cg
    coeffs = dataclasses.replace(
        HullCoefficients.from_configs(boat, sim_config), C_air=0.0, slamming_scale=0.0
    )
    drive = np.mean([d.position_m for d in boat.drives], axis=0) - cg
    weight = boat.weight_n
    rest = float(settle(hull, boat.mass_kg, cg, boat.hydro.rho_water).cg_world_m[2])
    velocity = np.array([[speed_ms, 0.0, 0.0]])

    def loads(x):
        rise, trim_deg = x
        trim = math.radians(trim_deg)
        pos = np.array([[0.0, 0.0, rest + rise]])
        return trim, reference.hull_loads(
            vertices, hull.faces, coeffs, pos, pitch_quaternion(trim), velocity,
            np.zeros((1, 3)), sim_config.dt_s,
        )  # fmt: skip

    def imbalance(x):
        trim, hl = loads(x)
        force, moment = hl.force[0], hl.torque[0]
        thrust = -force[0] / math.cos(trim)
        axis = np.array([math.cos(trim), 0.0, math.sin(trim)])
        up = np.array([-math.sin(trim), 0.0, math.cos(trim)])
        arm = drive[0] * axis + drive[2] * up
        pitch = moment[1] + np.cross(arm, thrust * axis)[1]
        return [
            (force[2] + thrust * math.sin(trim) - weight) / weight,
            pitch / (weight * boat.loa_m),
        ]

    best = None
    for start in STARTS:
        fit = least_squares(
            imbalance,
            start,
            bounds=([RISE_BOUNDS_M[0], TRIM_BOUNDS_DEG[0]], [RISE_BOUNDS_M[1], TRIM_BOUNDS_DEG[1]]),
            xtol=TOLERANCE,
            ftol=TOLERANCE,
        )
        if best is None or fit.cost < best.cost:
            best = fit
    _, hl = loads(best.x)
    return Equilibrium(
        speed_ms=float(speed_ms),
        mass_kg=boat.mass_kg,
        cg_height_m=rest + float(best.x[0]),
        trim_deg=float(best.x[1]),
        resistance_n=float(-hl.force[0, 0]),
        residual=float(np.max(np.abs(best.fun))),
    )


def comparison_table(boat: BoatConfig, config: TowingConfig, sim_config: SimConfig) -> str:
    """Markdown: the equilibrium against openplaning at ``config``'s speeds and displacements."""
    hull, _ = simulation_hull(boat, sim_config.panelling)
    own = load_hull(boat.hull_mesh_path)
    lines = [
        "| speed kn | mass t | R kN | trim deg | Savitsky R kN | Savitsky trim deg | R ratio "
        "| trim diff deg | residual |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for mass in (boat.mass_kg, config.loaded_mass_kg):
        at_mass = loaded(boat, mass)
        params = planing_hull_parameters(own, at_mass)
        for speed in config.speeds_ms:
            eq = equilibrium(at_mass, speed, hull, sim_config)
            oracle = savitsky(
                params, speed, config.oracle, boat.hydro.rho_water, boat.hydro.nu_water
            )
            lines.append(
                f"| {units.ms_to_knots(speed):.0f} | {mass / 1000:.0f} "
                f"| {eq.resistance_n / 1000:.2f} | {eq.trim_deg:.2f} "
                f"| {oracle.resistance_n / 1000:.2f} | {oracle.trim_deg:.2f} "
                f"| {eq.resistance_n / oracle.resistance_n:.3f} "
                f"| {eq.trim_deg - oracle.trim_deg:+.2f} | {eq.residual:.0e} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Print the steady equilibria of a boat's hull law against openplaning."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--boat", default=None, help="boat TOML (default: the Test boat)")
    parser.add_argument("--config", default=None, help="trial TOML (default: towing.toml)")
    args = parser.parse_args(argv)
    print(
        comparison_table(
            load_boat_config(args.boat), load_towing_config(args.config), load_sim_config()
        )
    )


if __name__ == "__main__":
    main()
