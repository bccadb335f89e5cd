"""Calm-water towing-tank trials of the simulated boat, and their comparison with Savitsky's method.

**The measurement** (:func:`run_trials`). Boats of one :class:`vessel.sim.VesselSim` run in calm
water (``FlatWater``), still air (the Isherwood loads of their own apparent wind remain, as in
:mod:`vessel.calibrate`), drives straight ahead, free in all six degrees of freedom (straight ahead
only surge, heave and pitch move). Each starts at its target speed from its rest pose, raised by
``start_raise_m``. The rigid body has no way to hold the surge speed without changing the step
kernel, and a sweep over rpm would need long runs at each rpm (the surge time constant m / (dR/dU)
is ~10 s) and an interpolation to the target speeds. So the trial is self-propelled at a governed
speed: for ``governed_s`` a PI loop on the surge speed sets the total thrust, split evenly over the
drives and turned into rpm through each drive's thrust table; then the rpm is frozen at the loop's
integral (its estimate of the steady thrust) and the boat runs free for ``settle_s`` and is
averaged over ``window_s``. What is measured is thus a plain
fixed-rpm steady run whose speed is the target: thrust = resistance, with the thrust read from the
drive table at the frozen rpm. The trial's drives have their ``thrust_scale`` times
``thrust_headroom`` so that every case runs below max rpm; the drive legs' lift is zero straight
ahead, so the drives add only their thrust, at their position (the thrust line of Savitsky's
equilibrium).

**The results** (:class:`TowingResult`, SI; degrees where named):

* resistance: the horizontal force of water and air against the motion, = the thrust's
  horizontal part T cos(trim) in the steady state; its water part subtracts the air loads;
* trim: the body x axis's angle to the horizontal, bow up positive (the keel's is trim + the keel's
  rise angle, :class:`vessel.trials.planing_hull.PlaningHullParameters`, 0 for the shipped hull);
* sinkage: the CG's drop from its rest height at the same displacement (negative: it rises);
* the parts of the resistance and of the lift, from the NumPy twin :func:`vessel.reference.hull_loads`
  at the final state with the terms switched off one at a time: hydrostatic pressure (eqs.
  3.6-3.7, with the velocity zeroed), friction (eqs. 3.8-3.9), pressure and suction drag (eq.
  3.10), air on the hull (eq. 3.5), and apart from the hull the Isherwood loads
  (:func:`vessel.wind.wind_loads`), the drive legs (:func:`vessel.reference.drive_loads` at zero
  rpm), and the share of all hull terms on the transom's faces;
* the wetted bottom area (:func:`vessel.hydrostatics.hydrostatics` of the faces that are not
  transom) and the wetted keel and chine lengths (:func:`vessel.trials.planing_hull.wetted_lengths`)
  of the mean pose.

**The comparison** (:func:`compare`): at each of ``speeds_kn`` and the two displacements (the
boat's and ``loaded_mass_kg``), the simulated water resistance and trim against
:func:`vessel.trials.savitsky.savitsky` for the hull parameters measured on the boat's mesh.
``python -m vessel.trials.towing`` prints the tables of docs/physics.md ("Against Savitsky").
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from taichi_ocean import units
from taichi_ocean.config import load_toml, require
from vessel.calibrate import calm_air
from vessel.config import BoatConfig, DriveConfig, load_boat_config
from vessel.hull import HullMesh, load_hull
from vessel.hydrostatics import hydrostatics, rotation
from vessel.sim_config import SimConfig, load_sim_config
from vessel.trials.drag import TRANSOM_NORMAL_X, ResistanceParts, resistance_parts
from vessel.trials.manoeuvres import loaded
from vessel.trials.planing_hull import (
    PlaningHullParameters,
    planing_hull_parameters,
    wetted_lengths,
)
from vessel.trials.savitsky import OracleConfig, SavitskyResult, savitsky

DEFAULT_TOWING_TOML = Path(__file__).resolve().parent / "towing.toml"
"""The shipped trial settings."""


@dataclass(frozen=True)
class AcceptanceConfig:
    """The issue's acceptance of the simulated hull against Savitsky (``[acceptance]``)."""

    resistance_tolerance: float
    """Largest |R_sim / R_savitsky - 1| (-)."""
    trim_tolerance_deg: float
    """Largest |trim_sim - trim_savitsky| (deg)."""

    def __post_init__(self) -> None:
        require(self.resistance_tolerance > 0.0, "resistance_tolerance must be positive")
        require(self.trim_tolerance_deg > 0.0, "trim_tolerance_deg must be positive")


@dataclass(frozen=True)
class TowingConfig:
    """Settings of the towing trials (``vessel/trials/towing.toml``)."""

    speeds_kn: tuple[float, ...]
    """Speeds of the comparison (kn)."""
    loaded_mass_kg: float
    """The loaded displacement (kg); CG and radii of gyration as the boat's."""
    thrust_headroom: float
    """Factor on every drive's thrust_scale in the trials (-)."""
    start_raise_m: float
    """Height above the rest pose at which the boats start (m)."""
    initial_thrust_fraction: float
    """The governor's starting thrust as a fraction of the weight (-)."""
    governor_bandwidth_rad_s: float
    """Natural frequency of the speed loop (rad/s)."""
    governor_damping: float
    """Damping ratio of the speed loop (-)."""
    governed_s: float
    """Time with the governor on (s)."""
    settle_s: float
    """Time at frozen rpm before the window (s)."""
    window_s: float
    """Averaging window at frozen rpm (s)."""
    steady_speed_tolerance_ms: float
    """Largest speed variation over the window and largest |mean speed - target| (m/s)."""
    oracle: OracleConfig
    """How openplaning runs (``[oracle]``)."""
    acceptance: AcceptanceConfig
    """The acceptance (``[acceptance]``)."""

    def __post_init__(self) -> None:
        require(
            len(self.speeds_kn) > 0 and all(s > 0 for s in self.speeds_kn),
            "speeds_kn must list positive speeds",
        )
        for name in (
            "loaded_mass_kg",
            "thrust_headroom",
            "governor_bandwidth_rad_s",
            "governor_damping",
            "governed_s",
            "window_s",
            "steady_speed_tolerance_ms",
        ):
            require(getattr(self, name) > 0.0, f"{name} must be positive")
        for name in ("start_raise_m", "initial_thrust_fraction", "settle_s"):
            require(getattr(self, name) >= 0.0, f"{name} must be >= 0")

    @property
    def speeds_ms(self) -> tuple[float, ...]:
        """Speeds of the comparison (m/s)."""
        return tuple(units.knots_to_ms(s) for s in self.speeds_kn)


def load_towing_config(path: str | Path | None = None) -> TowingConfig:
    """Load the trial settings (default ``vessel/trials/towing.toml``).

    Raises:
        taichi_ocean.config.ConfigError: naming the file and the field.
    """
    return load_toml(TowingConfig, path if path is not None else DEFAULT_TOWING_TOML)


def towing_boat(boat: BoatConfig, config: TowingConfig) -> BoatConfig:
    """The boat of the trials: still air, every drive's thrust_scale times the headroom.

    A trial measures the hull: the thrust is only the towing force, read from each drive's table.
    So a drive with a propulsion model tows with its table here (its propeller does not matter).
    """
    drives = tuple(
        dataclasses.replace(d, thrust_scale=d.thrust_scale * config.thrust_headroom, propulsion="")
        for d in boat.drives
    )
    return calm_air(dataclasses.replace(boat, drives=drives))


@dataclass(frozen=True)
class TowingResult:
    """The steady calm-water state of one boat of :func:`run_trials` (SI; degrees where named)."""

    mass_kg: float
    """Displacement mass (kg)."""
    target_speed_ms: float
    """Speed the governor held (m/s)."""
    speed_ms: float
    """Mean surge speed over the window (m/s)."""
    speed_variation_ms: float
    """Largest minus smallest surge speed over the window (m/s)."""
    rpm: tuple[float, ...]
    """Frozen shaft speed of each drive (rpm)."""
    thrust_n: float
    """Sum of the drives' thrust at that rpm (N)."""
    resistance_n: float
    """Horizontal part of the thrust, T cos(trim): the resistance (N)."""
    parts: ResistanceParts
    """Its parts, and the lift's (NumPy twin at the final state)."""
    trim_deg: float
    """Mean trim of body x, bow up positive (deg)."""
    trim_variation_deg: float
    """Largest minus smallest trim over the window (deg)."""
    sinkage_m: float
    """Drop of the CG from its rest height (m; negative: it rises)."""
    cg_height_m: float
    """Mean height of the CG above the still water (m)."""
    heave_m: float
    """Height of the mesh origin above the still water in the mean pose (m)."""
    roll_rad: float
    """Mean roll (rad)."""
    pitch_rad: float
    """Mean pitch (rad; positive bow down: trim = -pitch)."""
    displaced_volume_m3: float
    """Mean displaced volume of the hull kernel (vertical pressure force / rho g) (m^3)."""
    wetted_area_m2: float
    """Wetted area of the hull's non-transom faces in the mean pose (m^2)."""
    keel_wetted_length_m: float
    """Wetted keel length forward of the transom in the mean pose (m)."""
    chine_wetted_length_m: float
    """Wetted chine length forward of the transom in the mean pose (m)."""

    @property
    def water_resistance_n(self) -> float:
        """The resistance less its air and drive-leg parts: the hull's water resistance (N)."""
        return self.resistance_n - self.parts.air_n - self.parts.legs_n

    def is_steady(self, tolerance_ms: float) -> bool:
        """The speed varied by less than ``tolerance_ms`` over the window and its mean is that
        close to the target."""
        return (
            self.speed_variation_ms < tolerance_ms
            and abs(self.speed_ms - self.target_speed_ms) < tolerance_ms
        )


def _rpm_for_thrust(drive: DriveConfig, thrust_n: torch.Tensor) -> torch.Tensor:
    """Shaft speed (rpm) giving ``thrust_n`` ahead: the drive's scaled table inverted, clipped."""
    dev = thrust_n.device
    table_n = torch.tensor(drive.thrust_curve_n, dtype=torch.float64, device=dev)
    table_n = table_n * drive.thrust_scale
    table_rpm = torch.tensor(drive.thrust_curve_rpm, dtype=torch.float64, device=dev)
    t = thrust_n.to(torch.float64).clamp(0.0, float(table_n[-1]))
    hi = torch.searchsorted(table_n, t, right=True).clamp(1, len(table_n) - 1)
    n0, n1 = table_n[hi - 1], table_n[hi]
    frac = ((t - n0) / (n1 - n0).clamp_min(1e-9)).clamp(0.0, 1.0)
    rpm = table_rpm[hi - 1] + frac * (table_rpm[hi] - table_rpm[hi - 1])
    return rpm.clamp(max=drive.max_rpm).to(torch.float32)


def run_trials(
    boat: BoatConfig,
    speeds_ms,
    config: TowingConfig,
    sim_config: SimConfig | None = None,
    hull: HullMesh | None = None,
) -> list[TowingResult]:
    """The towing trials of ``boat`` at ``speeds_ms`` (m/s, one boat each; 0 allowed), together.

    ``boat`` is taken as it is (:func:`towing_boat` is applied here); ``hull`` defaults to the one
    certification and training simulate (:func:`vessel.panelling.simulation_hull`).
    """
    from vessel.panelling import simulation_hull
    from vessel.sim import VesselSim

    sim_config = sim_config if sim_config is not None else load_sim_config()
    boat = towing_boat(boat, config)
    if hull is None:
        hull, _ = simulation_hull(boat, sim_config.panelling)
    targets = np.asarray(speeds_ms, dtype=np.float64).reshape(-1)
    n = len(targets)
    sim = VesselSim(n, boat=boat, sim=sim_config, hull=hull, wind=True)
    dev = sim.device
    target = torch.tensor(targets, dtype=torch.float32, device=dev)
    zeros = torch.zeros_like(target)
    rest = sim.equilibrium
    start = torch.tensor(rest.cg_world_m, dtype=torch.float32, device=dev).repeat(n, 1)
    start[:, 2] += config.start_raise_m
    sim.reset(
        torch.arange(n, device=dev),
        position=start,
        velocity_body=torch.stack([target, zeros, zeros], dim=-1),
        wind_speed_ms=0.0,
        wind_direction_rad=0.0,
    )
    mass, step = boat.mass_kg, sim_config.step_s
    w, zeta = config.governor_bandwidth_rad_s, config.governor_damping
    kp, ki = 2.0 * zeta * w * mass, w * w * mass
    thrust_i = torch.where(target > 0.0, config.initial_thrust_fraction * boat.weight_n, 0.0).to(
        torch.float64
    )
    sim.commands.zero_()
    for _ in range(int(round(config.governed_s / step))):
        error = (target - sim.state.surge).to(torch.float64)
        thrust_i += ki * error * step
        total = (thrust_i + kp * error).clamp_min(0.0)
        for k, drive in enumerate(boat.drives):
            sim.commands[:, k, 0] = _rpm_for_thrust(drive, total / len(boat.drives))
        sim.step()
    # Freeze at the loop's integral, its estimate of the steady thrust, without the last
    # proportional correction (which carries the heave-pitch mode's residual swing).
    for k, drive in enumerate(boat.drives):
        sim.commands[:, k, 0] = _rpm_for_thrust(drive, thrust_i.clamp_min(0.0) / len(boat.drives))
    for _ in range(int(round(config.settle_s / step))):
        sim.step()
    record = []
    for _ in range(int(round(config.window_s / step))):
        sim.step()
        record.append(
            torch.cat(
                [
                    sim.state.surge[:, None],
                    sim.state.euler[:, :2],
                    sim.state.position[:, 2:3],
                    sim.last_loads[:, 6:7],
                ],
                dim=1,
            )
        )
    history = torch.stack(record).to(torch.float64).cpu().numpy()  # (T, B, 5)
    surge, roll, pitch, cg_z, volume = np.moveaxis(history, -1, 0)
    trim = -np.degrees(pitch)
    rpm = sim.state.drives[:, :, 0].to(torch.float64).cpu().numpy()

    parts = resistance_parts(sim, hull, sim_config)
    cg = np.asarray(boat.cg_m, dtype=np.float64)
    transom = np.flatnonzero(hull.face_normals[:, 0] < TRANSOM_NORMAL_X)
    bottom = np.setdiff1d(np.arange(len(hull.faces)), transom)
    results = []
    for b in range(n):
        r_mean, p_mean = float(roll[:, b].mean()), float(pitch[:, b].mean())
        z_mean = float(cg_z[:, b].mean())
        heave = z_mean - float((rotation(r_mean, p_mean) @ cg)[2])
        bottom_hull = HullMesh(hull.vertices, hull.faces[bottom], hull.source)
        lk, lc = wetted_lengths(hull, heave, r_mean, p_mean)
        thrust = float(sum(d.thrust_n(rpm[b, k]) for k, d in enumerate(boat.drives)))
        results.append(
            TowingResult(
                mass_kg=boat.mass_kg,
                target_speed_ms=float(targets[b]),
                speed_ms=float(surge[:, b].mean()),
                speed_variation_ms=float(np.ptp(surge[:, b])),
                rpm=tuple(float(r) for r in rpm[b]),
                thrust_n=thrust,
                resistance_n=thrust * math.cos(math.radians(float(trim[:, b].mean()))),
                parts=parts[b],
                trim_deg=float(trim[:, b].mean()),
                trim_variation_deg=float(np.ptp(trim[:, b])),
                sinkage_m=float(rest.cg_world_m[2]) - z_mean,
                cg_height_m=z_mean,
                heave_m=heave,
                roll_rad=r_mean,
                pitch_rad=p_mean,
                displaced_volume_m3=float(volume[:, b].mean()),
                wetted_area_m2=hydrostatics(bottom_hull, heave, r_mean, p_mean).wetted_area_m2,
                keel_wetted_length_m=lk,
                chine_wetted_length_m=lc,
            )
        )
    return results


@dataclass(frozen=True)
class Comparison:
    """One speed and displacement: the simulator against Savitsky."""

    params: PlaningHullParameters
    """The hull parameters both use."""
    sim: TowingResult
    """The towing trial."""
    oracle: SavitskyResult
    """openplaning."""

    @property
    def resistance_ratio(self) -> float:
        """Simulated over Savitsky's water resistance (-)."""
        return self.sim.water_resistance_n / self.oracle.resistance_n

    @property
    def trim_difference_deg(self) -> float:
        """Simulated minus Savitsky's keel trim (deg)."""
        return self.sim.trim_deg + self.params.keel_angle_deg - self.oracle.trim_deg

    def resistance_passes(self, acceptance: AcceptanceConfig) -> bool:
        """Resistance within the acceptance's tolerance."""
        return abs(self.resistance_ratio - 1.0) <= acceptance.resistance_tolerance

    def trim_passes(self, acceptance: AcceptanceConfig) -> bool:
        """Trim within the acceptance's tolerance."""
        return abs(self.trim_difference_deg) <= acceptance.trim_tolerance_deg


def compare(
    boat: BoatConfig | None = None,
    config: TowingConfig | None = None,
    sim_config: SimConfig | None = None,
) -> list[Comparison]:
    """Simulator and Savitsky at every speed of ``config`` and both displacements (the boat's,
    then the loaded one), in that order. Hull parameters from the boat's own mesh."""
    boat = boat if boat is not None else load_boat_config()
    config = config if config is not None else load_towing_config()
    own = load_hull(boat.hull_mesh_path)
    out = []
    for mass in (boat.mass_kg, config.loaded_mass_kg):
        at_mass = loaded(boat, mass)
        params = planing_hull_parameters(own, at_mass)
        for sim in run_trials(at_mass, config.speeds_ms, config, sim_config):
            oracle = savitsky(
                params, sim.target_speed_ms, config.oracle, boat.hydro.rho_water,
                boat.hydro.nu_water,
            )  # fmt: skip
            out.append(Comparison(params, sim, oracle))
    return out


def _kn(value: float) -> str:
    return f"{value / 1000.0:.2f}"


def tables(comparisons: list[Comparison], config: TowingConfig) -> str:
    """The Markdown tables of docs/physics.md ("Against Savitsky") for ``comparisons``.

    Resistances are the water's (air excluded on both sides). Pairs read simulator / Savitsky. The
    simulator's pressure is hydrostatic + eq. 3.10, its air eq. 3.5 + Isherwood; Savitsky's pressure
    is lift x tan(trim). Bottom pressure is the lift over the wetted area, "sim buoyancy" the share
    of the simulated lift that is hydrostatic, "sim transom" the share of the simulated water
    resistance on the transom's faces.
    """
    acc = config.acceptance
    lines = [
        "| speed kn | mass t | sim R kN | sim trim deg | Savitsky R kN | Savitsky trim deg "
        "| R ratio | trim diff deg | R / trim within |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        ok = ("yes" if c.resistance_passes(acc) else "no") + " / "
        ok += "yes" if c.trim_passes(acc) else "no"
        lines.append(
            f"| {units.ms_to_knots(c.sim.target_speed_ms):.0f} | {c.sim.mass_kg / 1000:.0f} "
            f"| {_kn(c.sim.water_resistance_n)} | {c.sim.trim_deg:.2f} "
            f"| {_kn(c.oracle.resistance_n)} | {c.oracle.trim_deg:.2f} "
            f"| {c.resistance_ratio:.3f} | {c.trim_difference_deg:+.2f} | {ok} |"
        )
    lines += [
        "",
        "| speed kn | mass t | sim pressure kN | sim friction kN | sim air kN | sim transom kN "
        "| sim thrust kN | Savitsky pressure kN | Savitsky friction kN |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        s, o, p = c.sim, c.oracle, c.sim.parts
        lines.append(
            f"| {units.ms_to_knots(s.target_speed_ms):.0f} | {s.mass_kg / 1000:.0f} "
            f"| {_kn(p.hydrostatic_n + p.pressure_drag_n)} | {_kn(p.friction_n)} "
            f"| {_kn(p.air_n)} | {_kn(p.transom_n)} | {_kn(s.thrust_n)} | {_kn(o.hydrodynamic_n)} "
            f"| {_kn(o.friction_n)} |"
        )
    lines += [
        "",
        "| speed kn | mass t | wetted area m^2 | bottom pressure kPa | sim buoyancy "
        "| L_K m | L_C m | CG above water m | sim sinkage m | Savitsky porpoising |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        s, o, p = c.sim, c.oracle, c.sim.parts
        pressure = (p.buoyancy_n + p.dynamic_lift_n) / s.wetted_area_m2
        buoyancy = p.buoyancy_n / (p.buoyancy_n + p.dynamic_lift_n)
        porpoise = "eigen " + ("yes" if o.porpoising_eigenvalue else "no")
        porpoise += f" ({o.pitch_settling_s:.0f} s), chart "
        porpoise += f"{'yes' if o.porpoising_chart else 'no'} ({o.critical_trim_deg:.2f} deg)"
        lines.append(
            f"| {units.ms_to_knots(s.target_speed_ms):.0f} | {s.mass_kg / 1000:.0f} "
            f"| {s.wetted_area_m2:.1f} / {o.wetted_area_m2:.1f} "
            f"| {pressure / 1000:.2f} / {o.lift_n / o.wetted_area_m2 / 1000:.2f} "
            f"| {buoyancy:.0%} | {s.keel_wetted_length_m:.2f} / {o.keel_wetted_length_m:.2f} "
            f"| {s.chine_wetted_length_m:.2f} / {o.chine_wetted_length_m:.2f} "
            f"| {s.cg_height_m:.3f} / {o.cg_height_m:.3f} | {s.sinkage_m:+.3f} | {porpoise} |"
        )
    return "\n".join(lines)


def parameter_table(params: PlaningHullParameters) -> str:
    """The hull parameters as a Markdown table."""
    rows = [
        ("chine beam, transom station", f"{params.chine_beam_m:.3f} m"),
        ("deadrise, transom station", f"{params.deadrise_deg:.2f} deg"),
        (
            f"chine beam / deadrise, mid station ({params.mid_station_m:.2f} m fwd of transom)",
            f"{params.chine_beam_mid_m:.3f} m / {params.deadrise_mid_deg:.2f} deg",
        ),
        ("LCG forward of the transom", f"{params.lcg_m:.3f} m"),
        ("VCG above the keel", f"{params.vcg_m:.3f} m"),
        ("pitch radius of gyration", f"{params.pitch_gyradius_m:.3f} m"),
        ("thrust: forward of transom / above keel", f"{params.thrust_lcg_m:.3f} m / "
         f"{params.thrust_vcg_m:.3f} m"),
        ("thrust angle to the keel / keel rise", f"{params.thrust_angle_deg:.2f} deg / "
         f"{params.keel_angle_deg:.2f} deg"),
        ("length (mesh)", f"{params.loa_m:.2f} m"),
    ]  # fmt: skip
    return "\n".join(["| parameter | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows])


def main(argv: list[str] | None = None) -> None:
    """Print the comparison tables (simulator against openplaning) of docs/physics.md."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--boat", default=None, help="boat TOML (default: the Test boat)")
    parser.add_argument("--config", default=None, help="trial TOML (default: towing.toml)")
    args = parser.parse_args(argv)
    from taichi_ocean import runtime

    runtime.init()
    boat = load_boat_config(args.boat)
    config = load_towing_config(args.config)
    comparisons = compare(boat, config)
    print(parameter_table(comparisons[0].params))
    print()
    print(tables(comparisons, config))
    notes = dict.fromkeys(n for c in comparisons for n in c.oracle.notes)
    for note in notes:
        print(f"openplaning: {note}")
    mid = dataclasses.replace(config.oracle, station="mid")
    print()
    print("Savitsky with the mid station's chine beam and deadrise (sensitivity):")
    for c in comparisons:
        o = savitsky(
            c.params, c.sim.target_speed_ms, mid, boat.hydro.rho_water, boat.hydro.nu_water
        )
        print(
            f"  {units.ms_to_knots(o.speed_ms):.0f} kn, {o.mass_kg / 1000:.0f} t: "
            f"R {_kn(o.resistance_n)} kN ({o.resistance_n / c.oracle.resistance_n - 1:+.1%}), "
            f"trim {o.trim_deg:.2f} deg ({o.trim_deg - c.oracle.trim_deg:+.2f})"
        )


if __name__ == "__main__":
    main()
