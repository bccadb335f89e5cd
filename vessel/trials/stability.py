"""Heave-pitch stability of the steady calm-water run: the simulator's hull law, linearised.

At the steady attitude of :func:`vessel.trials.equilibrium.equilibrium` (speed U along world x,
heave z of the CG, trim tau), the hull loads of :func:`vessel.reference.hull_loads` are
differentiated by central differences in the heave z, the trim tau, the heave velocity w and
the trim rate q (bow up), with the thrust held at its balancing value along body x. With the
simulator's mass matrix (the rigid body plus the strip-theory added mass scaled by the wetted
fraction, as :class:`vessel.sim.VesselSim` steps it) that gives the linear system

    M x'' + B x' + C x = 0,     x = (z, tau),

whose eigenvalues say whether the run is stable (all real parts negative) or porpoises. The same
three matrices come from openplaning's ``get_eom_matrices`` (Faltinsen 2005, sec. 9.4.1:
Savitsky-based restoring and damping, 2D+t added mass), the oracle of
:func:`comparison_table`. ``python -m vessel.trials.stability [--boat FILE]`` prints it for the
towing trials' speeds and displacements; docs/physics.md records the result.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np

from taichi_ocean import units
from vessel import reference
from vessel.added_mass import strip_added_mass
from vessel.config import BoatConfig, load_boat_config
from vessel.forces import HullCoefficients
from vessel.hull import HullMesh, load_hull
from vessel.hydrostatics import settle
from vessel.panelling import simulation_hull
from vessel.sim import rotation
from vessel.sim_config import SimConfig, load_sim_config
from vessel.trials.equilibrium import Equilibrium, equilibrium, pitch_quaternion
from vessel.trials.manoeuvres import loaded
from vessel.trials.planing_hull import planing_hull_parameters
from vessel.trials.savitsky import planing_boat
from vessel.trials.towing import load_towing_config

HEAVE_STEP_M = 1e-4
"""Central-difference step in heave (m)."""
TRIM_STEP_RAD = 1e-5
"""Central-difference step in trim (rad)."""
RATE_STEP = 1e-3
"""Central-difference step in the heave velocity (m/s) and the trim rate (rad/s)."""


@dataclass(frozen=True)
class HeavePitch:
    """The linearised heave-pitch system of a steady run, x = (z up in m, trim bow up in rad);
    the rows are the vertical force (N) and the bow-up pitch moment about the CG (N m)."""

    equilibrium: Equilibrium
    """The steady attitude linearised about."""
    mass: np.ndarray
    """(2, 2) M: mass and pitch inertia with the added mass (kg, kg m^2)."""
    damping: np.ndarray
    """(2, 2) B = -d(load)/d(w, q) (kg/s, kg m/s, kg m^2/s)."""
    restoring: np.ndarray
    """(2, 2) C = -d(load)/d(z, tau) (N/m, N/rad, N, N m/rad)."""
    wetted_fraction: float
    """Displaced volume / the rest volume, the added mass's factor (-)."""

    @property
    def eigenvalues(self) -> np.ndarray:
        """(4,) eigenvalues of the state matrix (1/s), largest real part first."""
        return state_eigenvalues(self.mass, self.damping, self.restoring)


def state_eigenvalues(mass: np.ndarray, damping: np.ndarray, restoring: np.ndarray) -> np.ndarray:
    """Eigenvalues (1/s) of d/dt (x, x') for M x'' + B x' + C x = 0, largest real part first."""
    n = len(mass)
    state = np.block(
        [
            [np.zeros((n, n)), np.eye(n)],
            [-np.linalg.solve(mass, restoring), -np.linalg.solve(mass, damping)],
        ]
    )
    values = np.linalg.eigvals(state)
    return values[np.argsort(-values.real, kind="stable")]


def heave_pitch(
    boat: BoatConfig, speed_ms: float, hull: HullMesh, sim_config: SimConfig
) -> HeavePitch:
    """The linearised heave-pitch system of ``boat`` running steadily at ``speed_ms`` (module doc).

    ``hull`` is the mesh simulated; slamming and eq. 3.5's panel air drag are off, as in
    :func:`vessel.trials.equilibrium.equilibrium`.
    """
    eq = equilibrium(boat, speed_ms, hull, sim_config)
    cg = np.asarray(boat.cg_m, dtype=np.float64)
    vertices = hull.vertices - cg
    coeffs = dataclasses.replace(
        HullCoefficients.from_configs(boat, sim_config), C_air=0.0, slamming_scale=0.0
    )
    drive = np.mean([d.position_m for d in boat.drives], axis=0) - cg
    trim0 = math.radians(eq.trim_deg)
    # Perturbations, one per boat: +-heave, +-trim, +-heave velocity, +-trim rate, and the balance.
    steps = np.zeros((9, 4))
    for j, h in enumerate((HEAVE_STEP_M, TRIM_STEP_RAD, RATE_STEP, RATE_STEP)):
        steps[2 * j, j], steps[2 * j + 1, j] = h, -h
    trims = trim0 + steps[:, 1]
    pos = np.zeros((9, 3))
    pos[:, 2] = eq.cg_height_m + steps[:, 0]
    quat = np.concatenate([pitch_quaternion(t) for t in trims])
    vel = np.zeros((9, 3))
    vel[:, 0], vel[:, 2] = speed_ms, steps[:, 2]
    omega = np.zeros((9, 3))
    omega[:, 1] = -steps[:, 3]  # body axes: bow up is about -y
    hl = reference.hull_loads(vertices, hull.faces, coeffs, pos, quat, vel, omega, sim_config.dt_s)
    thrust = -hl.force[8, 0] / math.cos(trim0)
    axis = np.stack([np.cos(trims), np.zeros(9), np.sin(trims)], axis=1)
    up = np.stack([-np.sin(trims), np.zeros(9), np.cos(trims)], axis=1)
    arm = drive[0] * axis + drive[2] * up
    vertical = hl.force[:, 2] + thrust * axis[:, 2]
    bow_up = -(hl.torque[:, 1] + np.cross(arm, thrust * axis)[:, 1])
    loads = np.stack([vertical, bow_up], axis=1)  # (9, 2)
    h = np.array([HEAVE_STEP_M, TRIM_STEP_RAD, RATE_STEP, RATE_STEP])
    jacobian = (loads[0:8:2] - loads[1:8:2]).T / (2.0 * h)  # (2 loads, 4 states)

    rest = settle(hull, boat.mass_kg, cg, boat.hydro.rho_water)
    posed = hull.vertices @ rotation(rest.roll_rad, rest.pitch_rad).T + np.array(
        [0.0, 0.0, rest.heave_m]
    )
    added = strip_added_mass(
        posed,
        hull.faces,
        rest.cg_world_m,
        boat.hydro.rho_water,
        sim_config.strips,
        (sim_config.added_mass_heave, sim_config.added_mass_roll, sim_config.added_mass_pitch),
    )
    wet = float(np.clip(hl.volume[8] * boat.hydro.rho_water / boat.mass_kg, 0.0, 1.0))
    mass = np.diag(
        [boat.mass_kg + wet * added.heave_kg, boat.inertia_kgm2[1] + wet * added.pitch_kgm2]
    )
    return HeavePitch(
        equilibrium=eq,
        mass=mass,
        damping=-jacobian[:, 2:],
        restoring=-jacobian[:, :2],
        wetted_fraction=wet,
    )


@dataclass(frozen=True)
class OracleHeavePitch:
    """openplaning's heave-pitch system at its own steady trim (same units as :class:`HeavePitch`)."""

    trim_deg: float
    mass: np.ndarray
    damping: np.ndarray
    restoring: np.ndarray
    chart_porpoises: bool
    """Savitsky's (1964) porpoising chart: the trim lies above the critical trim."""
    critical_trim_deg: float

    @property
    def eigenvalues(self) -> np.ndarray:
        return state_eigenvalues(self.mass, self.damping, self.restoring)


def oracle_heave_pitch(boat: BoatConfig, speed_ms: float) -> OracleHeavePitch:
    """openplaning's Faltinsen matrices and Savitsky's porpoising chart for ``boat``'s hull
    parameters (measured on its mesh) at ``speed_ms``, with the towing trials' oracle settings."""
    params = planing_hull_parameters(load_hull(boat.hull_mesh_path), boat)
    oracle = load_towing_config().oracle
    planing = planing_boat(params, speed_ms, oracle, boat.hydro.rho_water, boat.hydro.nu_water)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its range-of-applicability notes
        planing.get_steady_trim()
        planing.get_eom_matrices()
        planing.check_porpoising()
    (_, _), (chart, critical) = planing.porpoising
    return OracleHeavePitch(
        trim_deg=float(planing.tau),
        mass=np.asarray(planing.mass_matrix, dtype=np.float64),
        damping=np.asarray(planing.damping_matrix, dtype=np.float64),
        restoring=np.asarray(planing.restoring_matrix, dtype=np.float64),
        chart_porpoises=bool(chart),
        critical_trim_deg=float(critical),
    )


def oscillatory_mode(eigenvalues: np.ndarray) -> complex:
    """The least damped complex eigenvalue (upper half plane), or the largest real one."""
    complex_ones = [e for e in eigenvalues if e.imag > 1e-9]
    return max(complex_ones or list(eigenvalues), key=lambda e: e.real)


def comparison_table(boat: BoatConfig, sim_config: SimConfig) -> str:
    """Markdown: the simulator's least damped heave-pitch mode against openplaning's."""
    config = load_towing_config()
    hull, _ = simulation_hull(boat, sim_config.panelling)
    lines = [
        "| speed kn | mass t | trim deg | sim mode 1/s | openplaning mode 1/s | frequency ratio "
        "| Savitsky chart (critical trim deg) |",
        "|---|---|---|---|---|---|---|",
    ]
    for mass in (boat.mass_kg, config.loaded_mass_kg):
        at_mass = loaded(boat, mass)
        for speed in config.speeds_ms:
            own = heave_pitch(at_mass, speed, hull, sim_config)
            ref = oracle_heave_pitch(at_mass, speed)
            a, b = oscillatory_mode(own.eigenvalues), oscillatory_mode(ref.eigenvalues)
            chart = "porpoises" if ref.chart_porpoises else "stable"
            lines.append(
                f"| {units.ms_to_knots(speed):.0f} | {mass / 1000:.0f} "
                f"| {own.equilibrium.trim_deg:.2f} | {a.real:+.3f} {a.imag:+.2f}j "
                f"| {b.real:+.3f} {b.imag:+.2f}j | {a.imag / b.imag:.2f} "
                f"| {chart} ({ref.critical_trim_deg:.2f}) |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Print the linearised heave-pitch modes of a boat's steady runs against openplaning."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--boat", default=None, help="boat TOML (default: the Test boat)")
    args = parser.parse_args(argv)
    print(comparison_table(load_boat_config(args.boat), load_sim_config()))


if __name__ == "__main__":
    main()
