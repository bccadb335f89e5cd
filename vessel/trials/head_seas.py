"""Head-seas trials of the simulated boat, and their comparison with Savitsky & Brown (1976).

**The sea** (:func:`head_sea`). Per case a long-crested irregular sea of significant wave height
H_s travelling toward the boat (world -x; the boat heads +x): the modes of the k_x axis of the
ocean's grid (k_y = 0) carry the ``spectrum`` of the wind whose fully developed sea has that H_s
(:mod:`taichi_ocean.spectra`: H_s grows as U^2, so U = sqrt(H_s / H_s(1 m/s))), with random phases
from the seed and the ocean's small-wave suppression, scaled so that the realised sea has exactly
H_s. Long-crested because Savitsky & Brown's regressions fit Fridsma's (1971) towing-tank tests in
long-crested irregular head seas; the project's spreading (``cos2``) would spread the same energy
over directions and lower the responses. A sea whose peak wavelength does not fit the tile, or
that the grid cannot resolve, is refused (ValueError), as :class:`taichi_ocean.ocean.SeaStates`
refuses it. Calm water is a sea of H_s = 0 in the same ocean.

**The run** (:func:`run_head_seas`). One :class:`vessel.sim.VesselSim` holds a boat per speed and
sea (calm water included), each started at its speed from its rest pose in its own sea, free in
six degrees of freedom, with the towing trial's boat and governor (:mod:`vessel.trials.towing`: the
drive tables with ``thrust_headroom``, still air, a PI loop setting the thrust), here on the
horizontal speed (a towing carriage's) with its integral kept within the drives' thrust. A
helmsman holds the heading into the waves with the drive angle (``heading_gain``,
``yaw_rate_gain``). The governor stays on: after ``warmup_s``, ``window_s`` are recorded at every
physics step (``record_substeps``); the ocean is updated as in ``sim.toml``.

**The results** (:class:`HeadSeasResult`):

* resistance: the mean horizontal thrust over the window less the momentum change of the boat
  m (u_end - u_start) / window (the rigid body has no surge added mass); the added resistance is a
  sea's resistance less calm water's at the same speed;
* the impact accelerations, as Savitsky & Brown and Fridsma report them: the vertical (world z)
  acceleration of a point of the boat in g, a_z / g, is the accelerometer's reading less its 1 g
  baseline; every excursion above that baseline (from an up-crossing of 0 to the next down-crossing)
  is one impact, and its peak value one sample; the average impact acceleration is the mean of the
  peaks. The points: the CG, and the bow (``bow_station_fraction`` of the length overall aft of the
  stem, on the centreline at the CG's height). The accelerations are differences of the points'
  velocities over one physics step;
* the wave encounters over the window: the zero up-crossings the realised spectrum gives at the
  encounter frequency omega + k U (Rice: window x sqrt(m2_e / m0) / 2 pi), for the count of impacts
  per encounter.

**The comparison** (:func:`compare`): at ``speeds_kn`` and ``hs_over_beam`` (times the transom's chine
beam), the boat's displacement, against :func:`vessel.trials.savitsky.savitsky_seaway` for the hull
parameters measured on its mesh. ``python -m vessel.trials.head_seas`` prints the table of
docs/physics.md ("Head seas against Savitsky & Brown").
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
from taichi_ocean.ocean import OceanConfig, SeaStates
from taichi_ocean.spectra import SPECTRA, spectrum_from_wind
from vessel.config import BoatConfig, load_boat_config
from vessel.hull import load_hull
from vessel.rigid_body import rotate_to_world
from vessel.sim_config import SimConfig, load_sim_config
from vessel.trials.planing_hull import PlaningHullParameters, planing_hull_parameters
from vessel.trials.savitsky import SeawayResult, savitsky_seaway
from vessel.trials.towing import TowingConfig, _rpm_for_thrust, load_towing_config, towing_boat

DEFAULT_HEAD_SEAS_TOML = Path(__file__).resolve().parent / "head_seas.toml"
"""The shipped trial settings."""

HEAD_SEA_DIRECTION_RAD = math.pi
"""Direction the waves travel toward (world, rad): -x, against the boat heading +x."""


@dataclass(frozen=True)
class HeadSeasAcceptance:
    """The documented tolerance of the comparison with Savitsky & Brown (``[acceptance]``)."""

    added_resistance_factor: float
    """f: 1/f <= R_AW,sim / R_AW,Savitsky-Brown <= f (-)."""
    impact_acceleration_factor: float
    """f: 1/f <= n_sim / n_Savitsky-Brown <= f, at the CG and at the bow (-)."""
    seed_spread: float
    """Largest |a - b| / mean of two seeds' figures (-)."""

    def __post_init__(self) -> None:
        require(self.added_resistance_factor > 1.0, "added_resistance_factor must exceed 1")
        require(self.impact_acceleration_factor > 1.0, "impact_acceleration_factor must exceed 1")
        require(self.seed_spread > 0.0, "seed_spread must be positive")


@dataclass(frozen=True)
class HeadSeasConfig:
    """Settings of the head-seas trials (``vessel/trials/head_seas.toml``)."""

    speeds_kn: tuple[float, ...]
    """Speeds of the comparison (kn)."""
    hs_over_beam: tuple[float, ...]
    """Significant wave heights of the comparison over the transom's chine beam (-)."""
    seeds: tuple[int, ...]
    """Seeds of the wave phases (-)."""
    spectrum: str
    """Spectrum of the sea (one of :data:`taichi_ocean.spectra.SPECTRA`)."""
    tile_m: float
    """Side of the ocean's periodic tile (m)."""
    resolution: int
    """Grid points per side (-)."""
    record_substeps: int
    """Physics steps per recorded sample (-)."""
    warmup_s: float
    """Governed time before the window (s)."""
    window_s: float
    """Recorded, averaged time (s)."""
    bow_station_fraction: float
    """The bow point's distance aft of the stem over the length overall (-)."""
    heading_gain: float
    """The helmsman's drive angle per heading error (rad/rad)."""
    yaw_rate_gain: float
    """The helmsman's drive angle per yaw rate (rad per rad/s, s)."""
    speed_tolerance: float
    """Largest |mean speed / governed speed - 1| of a run that counts as held (-)."""
    acceptance: HeadSeasAcceptance
    """The tolerance (``[acceptance]``)."""

    def __post_init__(self) -> None:
        require(
            len(self.speeds_kn) > 0 and all(s > 0 for s in self.speeds_kn),
            "speeds_kn must list positive speeds",
        )
        require(
            len(self.hs_over_beam) > 0 and all(h > 0 for h in self.hs_over_beam),
            "hs_over_beam must list positive ratios",
        )
        require(len(self.seeds) > 0, "seeds must list at least one seed")
        require(self.spectrum in SPECTRA, f"spectrum must be one of {sorted(SPECTRA)}")
        for name in ("tile_m", "warmup_s", "window_s"):
            require(getattr(self, name) > 0.0, f"{name} must be positive")
        require(self.record_substeps >= 1, "record_substeps must be >= 1")
        for name in ("heading_gain", "yaw_rate_gain"):
            require(getattr(self, name) >= 0.0, f"{name} must be >= 0")
        require(self.speed_tolerance > 0.0, "speed_tolerance must be positive")
        require(0.0 <= self.bow_station_fraction < 0.5, "bow_station_fraction must be in [0, 0.5)")


def load_head_seas_config(path: str | Path | None = None) -> HeadSeasConfig:
    """Load the trial settings (default ``vessel/trials/head_seas.toml``).

    Raises:
        taichi_ocean.config.ConfigError: naming the file and the field.
    """
    return load_toml(HeadSeasConfig, path if path is not None else DEFAULT_HEAD_SEAS_TOML)


def check_hs(hs_m: float) -> float:
    """``hs_m`` as a float if it is a finite significant wave height >= 0 (m), else ValueError."""
    hs = float(hs_m)
    if not (math.isfinite(hs) and hs >= 0.0):
        raise ValueError(f"the significant wave height must be a number >= 0 m, got {hs_m}")
    return hs


def _wind_for(hs_m: float, spectrum: str, cfg: OceanConfig):
    """The wind speed (m/s) whose fully developed ``spectrum`` has H_s = ``hs_m``, and the spectrum."""
    g = cfg.dispersion.gravity
    unit = spectrum_from_wind(spectrum, 1.0, cfg.spectrum, g).significant_wave_height()
    wind = math.sqrt(hs_m / unit)
    return wind, spectrum_from_wind(spectrum, wind, cfg.spectrum, g)


def check_head_sea(hs_m: float, config: HeadSeasConfig, ocean: OceanConfig | None = None) -> float:
    """``hs_m`` (m) if :func:`head_sea` can realise it on ``config``'s tile: a number >= 0 whose
    peak wavelength fits the tile and is resolved by the grid, else ValueError."""
    from taichi_ocean.dispersion import wavenumber

    cfg = ocean or OceanConfig()
    hs = check_hs(hs_m)
    if hs > 0.0:
        wind, spec = _wind_for(hs, config.spectrum, cfg)
        k_peak = float(wavenumber(spec.peak_frequency, cfg.dispersion))
        try:
            SeaStates.check_peak(config.tile_m, config.resolution, wind, k_peak)
        except ValueError as exc:
            raise ValueError(f"H_s {hs:g} m: {exc} (head_seas.toml: tile_m, resolution)") from None
    return hs


def head_sea_modes(
    hs_m,
    seeds,
    size_m: float,
    resolution: int,
    spectrum: str = "pierson-moskowitz",
    config: OceanConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The mode amplitudes h0 (G, N, N) (FFT order, as :meth:`SeaStates.from_amplitudes` takes
    them) and wind speeds (G,) (m/s) of :func:`head_sea`'s seas.

    Raises:
        ValueError: an H_s that is not a number >= 0, or a sea whose peak wavelength does not fit
            the tile or is not resolved by the grid.
    """
    from taichi_ocean.dispersion import wavenumber

    cfg = config or OceanConfig()
    heights = [check_hs(h) for h in np.atleast_1d(hs_m)]
    seeds = [int(s) for s in np.atleast_1d(seeds)]
    require(len(heights) == len(seeds), "one seed per significant wave height")
    n = int(resolution)
    dk = 2.0 * math.pi / size_m
    m = np.arange(1, n // 2)  # the live modes of one half axis (no mean, no Nyquist line)
    k = m * dk
    cutoff = cfg.small_wave_cutoff * size_m / n
    h0 = np.zeros((len(heights), n, n), dtype=np.complex128)
    winds = np.zeros(len(heights))
    for sea, (hs, seed) in enumerate(zip(heights, seeds)):
        if hs == 0.0:
            continue
        wind, spec = _wind_for(hs, spectrum, cfg)
        winds[sea] = wind
        k_peak = float(wavenumber(spec.peak_frequency, cfg.dispersion))
        SeaStates.check_peak(size_m, n, wind, k_peak)
        density = spec.wavenumber_density(k, cfg.dispersion) * np.exp(-((k * cutoff) ** 2))
        xi = np.random.default_rng(seed).standard_normal((2, k.size))  # a sea is (H_s, seed)
        amp = (xi[0] + 1j * xi[1]) * np.sqrt(density * dk / 2.0) / math.sqrt(2.0)
        amp *= (hs / 4.0) / math.sqrt(2.0 * np.sum(np.abs(amp) ** 2))  # the realised H_s is hs
        h0[sea, n - m, 0] = amp  # k_x = -m dk: travelling toward -x
    return h0, winds


def head_sea(
    hs_m,
    seeds,
    size_m: float,
    resolution: int,
    spectrum: str = "pierson-moskowitz",
    config: OceanConfig | None = None,
) -> SeaStates:
    """Long-crested seas travelling toward world -x, one per (``hs_m[g]``, ``seeds[g]``) (see the
    module doc); H_s = 0 gives calm water.

    Raises:
        ValueError: as :func:`head_sea_modes`.
    """
    cfg = config or OceanConfig()
    h0, winds = head_sea_modes(hs_m, seeds, size_m, resolution, spectrum, cfg)
    sea_states = SeaStates.from_amplitudes(size_m, h0, cfg)
    # Known direction and wind: the simulator's wave drift (eq. 3.11) acts along the waves.
    sea_states.wind_directions = np.full(len(winds), HEAD_SEA_DIRECTION_RAD)
    sea_states.wind_speeds = winds
    return sea_states


def encounters(sea: SeaStates, index: int, speed_ms: float, seconds: float) -> float:
    """Expected zero up-crossings of the wave elevation met at ``speed_ms`` into the waves of sea
    ``index`` over ``seconds`` (Rice, at the encounter frequency omega + k U of each mode)."""
    power = np.abs(sea.h0[index]) ** 2
    kx, ky = np.meshgrid(*(2 * [np.fft.fftfreq(sea.n, d=sea.size / sea.n) * 2 * math.pi]),
                         indexing="ij")  # fmt: skip
    omega_e = sea.omega + np.hypot(kx, ky) * speed_ms
    m0 = power.sum()
    if m0 == 0.0:
        return 0.0
    return float(seconds * math.sqrt((power * omega_e**2).sum() / m0) / (2.0 * math.pi))


@dataclass(frozen=True)
class Impacts:
    """The impact statistics of one point's vertical acceleration (g above the 1 g baseline)."""

    average_g: float
    """Mean of the excursions' peaks (g); NaN without excursions."""
    count: int
    """Excursions above the baseline (-)."""
    highest_tenth_g: float
    """Mean of the highest tenth of the peaks (g); NaN with fewer than 10."""


def impact_peaks(accel_g: np.ndarray) -> np.ndarray:
    """Peak values of the excursions of ``accel_g`` (T,) above 0: each run of samples > 0 between
    an up-crossing and the next down-crossing gives its maximum (a run cut by either end of the
    record is left out)."""
    above = np.asarray(accel_g) > 0.0
    edges = np.flatnonzero(np.diff(above.astype(np.int8)))
    starts = edges[~above[edges]] + 1  # up-crossings: the first sample above
    ends = edges[above[edges]] + 1  # down-crossings: one past the last sample above
    if starts.size == 0 or ends.size == 0:
        return np.zeros(0)
    ends = ends[ends > starts[0]]
    starts = starts[: ends.size]
    return np.array([accel_g[a:b].max() for a, b in zip(starts, ends)])


def impacts(accel_g: np.ndarray) -> Impacts:
    """:class:`Impacts` of ``accel_g`` (T,), g above the 1 g baseline."""
    peaks = impact_peaks(accel_g)
    top = np.sort(peaks)[::-1][: peaks.size // 10]
    return Impacts(
        average_g=float(peaks.mean()) if peaks.size else math.nan,
        count=int(peaks.size),
        highest_tenth_g=float(top.mean()) if top.size else math.nan,
    )


@dataclass(frozen=True)
class HeadSeasResult:
    """One boat of :func:`run_head_seas` (SI; g and degrees where named)."""

    speed_ms: float
    """Governed speed (m/s)."""
    mass_kg: float
    """Displacement (kg)."""
    hs_m: float
    """Significant wave height of its sea (m; 0: calm water)."""
    seed: int
    """Seed of its sea's phases (-)."""
    mean_speed_ms: float
    """Mean surge speed over the window (m/s)."""
    resistance_n: float
    """Mean horizontal thrust less m du / window (N)."""
    added_resistance_n: float
    """Resistance less calm water's at the same speed (N; 0 in calm water)."""
    cg: Impacts
    """Impact accelerations at the CG."""
    bow: Impacts
    """Impact accelerations at the bow point."""
    stem: Impacts
    """Impact accelerations at the stem (the bow point's sensitivity)."""
    encounters: float
    """Expected wave encounters over the window (-)."""
    trim_deg: float
    """Mean trim, bow up positive (deg)."""
    heave_std_m: float
    """Standard deviation of the CG's height (m)."""
    pitch_std_deg: float
    """Standard deviation of the trim (deg)."""
    trim_max_deg: float
    """Largest trim over the window (deg)."""
    heading_max_deg: float
    """Largest |heading| over the window (deg; the waves come from 0)."""

    def speed_error(self) -> float:
        """Mean speed over the governed one, less 1 (-)."""
        return self.mean_speed_ms / self.speed_ms - 1.0


def bow_point(boat: BoatConfig, fraction: float) -> np.ndarray:
    """Body position (m, mesh frame) ``fraction`` of the length overall aft of the stem, on the
    centreline at the CG's height."""
    vertices = load_hull(boat.hull_mesh_path).vertices
    return np.array([vertices[:, 0].max() - fraction * boat.loa_m, 0.0, boat.cg_m[2]])


def run_head_seas(
    boat: BoatConfig,
    speeds_ms,
    hs_m,
    seeds,
    config: HeadSeasConfig,
    towing: TowingConfig | None = None,
    sim_config: SimConfig | None = None,
) -> list[HeadSeasResult]:
    """Head-seas trials of ``boat`` (taken as it is; :func:`vessel.trials.towing.towing_boat` is
    applied here) at every speed of ``speeds_ms`` (m/s, > 0) in calm water and in each sea
    (``hs_m`` (m, > 0), ``seeds``) pair, all boats in one simulator; rows speed-major, calm water
    first. The hull is the one certification and training simulate.

    Raises:
        ValueError: a speed that is not positive, a bad H_s or a sea that does not fit the tile.
    """
    from vessel.panelling import simulation_hull
    from vessel.sim import VesselSim

    towing = towing if towing is not None else load_towing_config()
    base = sim_config if sim_config is not None else load_sim_config()
    sim_config = dataclasses.replace(
        base,
        substeps=config.record_substeps,
        ocean_every=max(1, round(base.ocean_every * base.substeps / config.record_substeps)),
    )
    speeds = [float(s) for s in np.atleast_1d(speeds_ms)]
    require(all(math.isfinite(s) and s > 0.0 for s in speeds), "speeds must be positive")
    heights = [check_hs(h) for h in np.atleast_1d(hs_m)]
    seeds = [int(s) for s in np.atleast_1d(seeds)]
    require(len(heights) == len(seeds), "one seed per significant wave height")
    sea = head_sea([0.0, *heights], [0, *seeds], config.tile_m, config.resolution, config.spectrum)
    cases = [(s, i) for s in speeds for i in range(len(heights) + 1)]  # sea 0 is calm water
    n = len(cases)

    towed = towing_boat(boat, towing)
    hull, _ = simulation_hull(towed, sim_config.panelling)
    sim = VesselSim(n, boat=towed, sim=sim_config, hull=hull, water=sea, wind=True)
    dev = sim.device
    # No per-boat offsets: a sea is its (H_s, seed), so a case's run does not depend on the others.
    sim.assign_seas(np.array([i for _, i in cases], dtype=np.int32), np.zeros((n, 2)))
    target = torch.tensor([s for s, _ in cases], dtype=torch.float32, device=dev)
    zeros = torch.zeros_like(target)
    start = torch.tensor(sim.equilibrium.cg_world_m, dtype=torch.float32, device=dev).repeat(n, 1)
    start[:, 2] += towing.start_raise_m
    sim.reset(
        torch.arange(n, device=dev),
        position=start,
        velocity_body=torch.stack([target, zeros, zeros], dim=-1),
        wind_speed_ms=0.0,
        wind_direction_rad=0.0,
    )
    mass, step = towed.mass_kg, sim_config.step_s
    w, zeta = towing.governor_bandwidth_rad_s, towing.governor_damping
    kp, ki = 2.0 * zeta * w * mass, w * w * mass
    thrust_i = torch.full(
        (n,), towing.initial_thrust_fraction * towed.weight_n, dtype=torch.float64
    )
    thrust_i = thrust_i.to(dev)
    nd = len(towed.drives)
    most = float(sum(d.thrust_n(d.max_rpm) for d in towed.drives))
    max_angle = min(d.max_angle_rad for d in towed.drives)
    state = sim.state
    warm = int(round(config.warmup_s / step))
    steps = int(round(config.window_s / step))
    record = torch.empty(steps, n, 13 + 2 * nd, dtype=torch.float32, device=dev)
    for i in range(warm + steps):
        # The carriage's speed is horizontal: surge alone would run ~2 % fast at the trims of a
        # pitching boat (u = v_x cos(trim) + v_z sin(trim)).
        error = (target - state.speed_over_ground).to(torch.float64)
        # The integral stays within what the drives can give (no wind-up while saturated).
        thrust_i = (thrust_i + ki * error * step).clamp(0.0, most)
        total = (thrust_i + kp * error).clamp_min(0.0)
        # The helmsman holds the heading into the waves (a positive angle turns to starboard,
        # i.e. toward negative yaw); calm water needs no helm.
        helm = config.heading_gain * state.heading + config.yaw_rate_gain * state.omega[:, 2]
        for k, drive in enumerate(towed.drives):
            sim.commands[:, k, 0] = _rpm_for_thrust(drive, total / nd)
            sim.commands[:, k, 1] = helm.clamp(-max_angle, max_angle)
        sim.step()
        if i >= warm:
            record[i - warm] = state.buffer[:, : 13 + 2 * nd]
    rec = record.to(torch.float64).cpu()
    return _results(rec, cases, towed, sea, config, [0, *seeds], [0.0, *heights], step)


def _results(rec, cases, boat, sea, config, seeds, heights, step) -> list[HeadSeasResult]:
    nd = len(boat.drives)
    pos, quat, vel, omega = rec[..., 0:3], rec[..., 3:7], rec[..., 7:10], rec[..., 10:13]
    rpm = rec[..., 13 : 13 + 2 * nd : 2].numpy()
    thrust = sum(d.thrust_n(rpm[..., k]) for k, d in enumerate(boat.drives))  # (T, B)
    x_axis = rotate_to_world(
        quat, torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64).expand_as(vel)
    )
    thrust_h = thrust * torch.linalg.vector_norm(x_axis[..., :2], dim=-1).numpy()
    trim = np.degrees(torch.asin(x_axis[..., 2].clamp(-1, 1)).numpy())
    heading = torch.atan2(x_axis[..., 1], x_axis[..., 0]).numpy()
    cg = np.asarray(boat.cg_m, dtype=np.float64)

    def vertical_accel_g(point_body: np.ndarray) -> np.ndarray:
        r = torch.tensor(point_body - cg, dtype=torch.float64).expand_as(omega)
        v = vel + rotate_to_world(quat, torch.linalg.cross(omega, r, dim=-1))
        return np.gradient(v[..., 2].numpy(), step, axis=0) / boat.g

    a_cg = vertical_accel_g(cg)
    a_bow = vertical_accel_g(bow_point(boat, config.bow_station_fraction))
    a_stem = vertical_accel_g(bow_point(boat, 0.0))
    window = rec.shape[0] * step
    u = vel[..., 0].numpy()
    out, calm = [], {}
    for b, (speed, index) in enumerate(cases):
        resistance = float(thrust_h[:, b].mean()) - boat.mass_kg * (u[-1, b] - u[0, b]) / window
        if index == 0:
            calm[speed] = resistance
        out.append(
            HeadSeasResult(
                speed_ms=speed,
                mass_kg=boat.mass_kg,
                hs_m=heights[index],
                seed=seeds[index],
                mean_speed_ms=float(u[:, b].mean()),
                resistance_n=resistance,
                added_resistance_n=resistance - calm[speed],
                cg=impacts(a_cg[:, b]),
                bow=impacts(a_bow[:, b]),
                stem=impacts(a_stem[:, b]),
                encounters=encounters(sea, index, speed, window),
                trim_deg=float(trim[:, b].mean()),
                heave_std_m=float(pos[:, b, 2].std()),
                pitch_std_deg=float(trim[:, b].std()),
                trim_max_deg=float(trim[:, b].max()),
                heading_max_deg=float(np.degrees(np.abs(heading[:, b]).max())),
            )
        )
    return out


def speed_rows_in_head_seas(
    boat: BoatConfig,
    rows: list,
    hs_m: float,
    seed: int,
    config: HeadSeasConfig | None = None,
    sim_config: SimConfig | None = None,
) -> list:
    """``rows`` (:class:`vessel.trials.manoeuvres.SpeedRow`, calm water) with the head-seas figures
    of ``ap trials speed --hs``: each row's calm-water steady speed run by :func:`run_head_seas` in
    a sea of ``hs_m`` (m) from ``seed``; a row at rest gets None."""
    config = config if config is not None else load_head_seas_config()
    check_head_sea(hs_m, config)
    moving = [i for i, r in enumerate(rows) if r.speed_mps > 0.0]
    speeds = [rows[i].speed_mps for i in moving]
    out = list(rows)
    if not speeds:
        return out
    results = run_head_seas(boat, speeds, [hs_m], [seed], config, sim_config=sim_config)
    for i, waves in zip(moving, results[1::2]):
        out[i] = dataclasses.replace(
            rows[i],
            added_resistance_n=waves.added_resistance_n,
            impact_accel_cg_g=waves.cg.average_g,
            impact_accel_bow_g=waves.bow.average_g,
        )
    return out


@dataclass(frozen=True)
class HeadSeasComparison:
    """One speed and sea: the simulator (one row per seed) against Savitsky & Brown."""

    params: PlaningHullParameters
    """The hull parameters both use."""
    sims: tuple[HeadSeasResult, ...]
    """The trial, one per seed."""
    oracle: SeawayResult
    """openplaning's Savitsky & Brown (1976)."""

    def mean(self, name: str) -> float:
        """The seeds' mean of a figure: ``added_resistance_n``, ``cg`` or ``bow`` (average g)."""
        values = [getattr(s, name) for s in self.sims]
        return float(np.mean([v.average_g if isinstance(v, Impacts) else v for v in values]))

    def spread(self, name: str) -> float:
        """(max - min) / |mean| of a figure over the seeds (-)."""
        values = [getattr(s, name) for s in self.sims]
        values = [v.average_g if isinstance(v, Impacts) else v for v in values]
        return float(np.ptp(values) / abs(np.mean(values)))

    def ratios(self) -> dict[str, float]:
        """Simulated over Savitsky & Brown's: added resistance, CG and bow impacts (-)."""
        o = self.oracle
        return {
            "added_resistance_n": self.mean("added_resistance_n") / o.added_resistance_n,
            "cg": self.mean("cg") / o.impact_accel_cg_g,
            "bow": self.mean("bow") / o.impact_accel_bow_g,
        }

    def passes(self, acceptance: HeadSeasAcceptance) -> dict[str, bool]:
        """Each ratio within its factor."""
        factors = {
            "added_resistance_n": acceptance.added_resistance_factor,
            "cg": acceptance.impact_acceleration_factor,
            "bow": acceptance.impact_acceleration_factor,
        }
        return {k: 1.0 / factors[k] <= r <= factors[k] for k, r in self.ratios().items()}


def compare(
    boat: BoatConfig | None = None,
    config: HeadSeasConfig | None = None,
    towing: TowingConfig | None = None,
    sim_config: SimConfig | None = None,
    speeds_kn=None,
    hs_over_beam=None,
) -> list[HeadSeasComparison]:
    """Simulator and Savitsky & Brown at every speed and H_s/b of ``config`` (or those given), the
    boat's displacement, every seed; speed-major. Hull parameters from the boat's own mesh."""
    boat = boat if boat is not None else load_boat_config()
    config = config if config is not None else load_head_seas_config()
    towing = towing if towing is not None else load_towing_config()
    params = planing_hull_parameters(load_hull(boat.hull_mesh_path), boat)
    speeds = [units.knots_to_ms(s) for s in (speeds_kn or config.speeds_kn)]
    ratios = list(hs_over_beam or config.hs_over_beam)
    heights = [r * params.chine_beam_m for r in ratios for _ in config.seeds]
    seeds = [s for _ in ratios for s in config.seeds]
    results = run_head_seas(boat, speeds, heights, seeds, config, towing, sim_config)
    out = []
    per_speed = 1 + len(heights)
    for i, speed in enumerate(speeds):
        rows = results[i * per_speed + 1 : (i + 1) * per_speed]
        for j, ratio in enumerate(ratios):
            group = tuple(rows[j * len(config.seeds) : (j + 1) * len(config.seeds)])
            oracle = savitsky_seaway(
                params, speed, ratio * params.chine_beam_m, towing.oracle,
                boat.hydro.rho_water, boat.hydro.nu_water,
            )  # fmt: skip
            out.append(HeadSeasComparison(params, group, oracle))
    return out


def _each(sims, name: str, fmt: str, scale: float = 1.0) -> str:
    """One figure of every seed's row, formatted, joined by " / "."""
    values = [getattr(s, name) for s in sims]
    values = [v.average_g if isinstance(v, Impacts) else v for v in values]
    return " / ".join(f"{v * scale:{fmt}}" for v in values)


def table(comparisons: list[HeadSeasComparison], config: HeadSeasConfig) -> str:
    """The Markdown table of docs/physics.md ("Head seas against Savitsky & Brown")."""
    acc = config.acceptance
    lines = [
        "| speed kn | H_s m (H_s/b) | speed error | encounters / impacts CG | sim R_AW kN "
        "| S&B R_AW kN "
        "| sim n_cg g | S&B n_cg g | sim n_bow g | S&B n_bow g | ratios R / cg / bow "
        "| within |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        s0, o = c.sims[0], c.oracle
        r, ok = c.ratios(), c.passes(acc)

        lines.append(
            f"| {units.ms_to_knots(s0.speed_ms):.0f} | {s0.hs_m:.2f} "
            f"({s0.hs_m / c.params.chine_beam_m:.1f}) "
            f"| {' / '.join(f'{s.speed_error():+.1%}' for s in c.sims)} "
            f"| {' / '.join(f'{s.encounters:.0f}:{s.cg.count}' for s in c.sims)} "
            f"| {_each(c.sims, 'added_resistance_n', '.2f', 1e-3)} | {o.added_resistance_n / 1e3:.2f} "
            f"| {_each(c.sims, 'cg', '.2f')} | {o.impact_accel_cg_g:.2f} "
            f"| {_each(c.sims, 'bow', '.2f')} | {o.impact_accel_bow_g:.2f} "
            f"| {r['added_resistance_n']:.2f} / {r['cg']:.2f} / {r['bow']:.2f} "
            f"| {' / '.join('yes' if ok[k] else 'no' for k in ('added_resistance_n', 'cg', 'bow'))} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Print the comparison (simulator against Savitsky & Brown) of docs/physics.md."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--boat", default=None, help="boat TOML (default: the shipped boat)")
    parser.add_argument("--config", default=None, help="trial TOML (default: head_seas.toml)")
    args = parser.parse_args(argv)
    from taichi_ocean import runtime

    runtime.init()
    boat = load_boat_config(args.boat)
    config = load_head_seas_config(args.config)
    comparisons = compare(boat, config)
    print(table(comparisons, config))
    print()
    for c in comparisons:
        for s in c.sims:
            print(
                f"  {units.ms_to_knots(s.speed_ms):.0f} kn, H_s {s.hs_m:.2f} m, seed {s.seed}: "
                f"mean speed {s.mean_speed_ms:.3f} m/s, trim {s.trim_deg:.2f} deg "
                f"(std {s.pitch_std_deg:.2f}, max {s.trim_max_deg:.1f}), heave std "
                f"{s.heave_std_m:.3f} m, |heading| max {s.heading_max_deg:.1f} deg, "
                f"n_1/10 cg {s.cg.highest_tenth_g:.2f} g bow {s.bow.highest_tenth_g:.2f} g, "
                f"stem {s.stem.average_g:.2f} g, impacts bow {s.bow.count}"
            )
        o = c.oracle
        print(f"  Savitsky trim {o.trim_deg:.2f} deg; openplaning: {'; '.join(o.notes) or '-'}")


if __name__ == "__main__":
    main()
