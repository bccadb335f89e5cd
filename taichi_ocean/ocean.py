"""The Taichi FFT ocean: G sea states updated by one set of kernel launches (thesis 2.4, 3.4.4).

Sampling contract (device side, for vessel kernels)
---------------------------------------------------
``SeaStates``, ``Ocean`` (G = 1) and ``FlatWater`` all provide, for use inside any Taichi kernel::

    @ti.func height_at(self, sea: ti.i32, x: ti.f32, y: ti.f32) -> ti.f32
    @ti.func amplitude_of(self, sea: ti.i32) -> ti.f32
    @ti.func grid_point(self, x: ti.f32, y: ti.f32) -> ti.math.vec2   (and attribute grid_per_metre)
    @ti.func height_near(self, sea: ti.i32, u: ti.f32, v: ti.f32) -> ti.f32

``height_at`` is the elevation z (m, world ENU, z up, 0 = mean level) of the displaced (choppy)
surface of sea state ``sea`` (0 <= sea < num_seas, not bounds-checked) above the world point
(x, y) in m, at the time of the last ``update(t)``. The sea tiles periodically with period ``size``
in x and y, so any finite (x, y) is valid. A sample is one bilinear lookup (thesis 3.4.1) of a field
that ``update`` has already corrected for the horizontal displacement: above each node p it holds
η(x0) with x0 + D(x0) = p, from ``height_iterations`` fixed-point steps x0 <- p - D(x0).
``height_at(sea, x, y)`` equals ``height_near(sea, *grid_point(x, y))``: a kernel sampling many
points near one origin (a hull) wraps the origin once with ``grid_point`` and adds each point's
offset times ``grid_per_metre``. ``amplitude_of`` is the wave amplitude A of eq. 3.11, Hs/2 of that
sea state (0 for flat water). Nothing in ``height_at`` copies to or from the host.

Boats that share a sea state sample it at their own position plus their own offset
(``random_offsets``; by translation invariance, the thesis's per-boat plane of eq. 3.22).
``sample_heights(points, sea_index, out)`` is the same sampling as a kernel over device arrays
(torch tensors or NumPy arrays): points (P, 2) f32, sea_index (P,) i32, out (P,) f32.

Numerics
--------
Modes live in NumPy's FFT order (index j <-> wave number m = j for j < N/2, j - N above: eq. 2.29's
-N/2 shift on the index instead of eq. 2.31's (-1)^(ix+iy) on the output). Per mode and sea::

    H(k, t) = h0(k) e^{-iωt} + conj(h0(-k)) e^{+iωt}       (eq. 2.21)
    D(k, t) = λ i k̂ H(k, t)                               (eqs. 2.18, 3.23; toward the crests)

The three real fields (η, Dx, Dy) of all G seas are packed two per complex transform, so one update
is ceil(3G/2) inverse FFTs in one batch, between an evolve and a finalize kernel (unpacking, then
the displaced surface above every node). docs/physics.md gives the sign and packing conventions.
"""

# No "from __future__ import annotations": Taichi evaluates kernel argument annotations.
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from taichi_ocean import runtime
from taichi_ocean.config import load_toml
from taichi_ocean.dispersion import DispersionConfig, angular_frequency, wavenumber
from taichi_ocean.runtime import ti
from taichi_ocean.spectra import SpectrumConfig, check_spectrum, spectrum_from_wind
from taichi_ocean.spreading import SpreadingConfig, get_spreading, wrap_angle

DEFAULT_CONFIG_PATH = Path(__file__).with_name("ocean.toml")
"""The shipped default constants (equal to the dataclass defaults)."""

TWO_PI = 2.0 * math.pi
MIN_RESOLUTION = 4
"""Smallest grid (points per side) that holds a mode besides the mean and the Nyquist line."""
MIN_POINTS_PER_PEAK_WAVE = 2.0
"""The peak wavelength must exceed the Nyquist length of two grid spacings."""


@dataclass(frozen=True)
class OceanConfig:
    """Constants of the FFT ocean; see ``taichi_ocean/ocean.toml``."""

    dispersion: DispersionConfig = field(default_factory=DispersionConfig)
    spectrum: SpectrumConfig = field(default_factory=SpectrumConfig)
    spreading: SpreadingConfig = field(default_factory=SpreadingConfig)
    choppiness: float = 1.0
    """λ of the horizontal displacement (dimensionless); 0: heave only."""
    height_iterations: int = 2
    """Fixed-point steps x0 <- p - D(x0) finding the displaced surface above each node (count)."""
    small_wave_cutoff: float = 0.25
    """l of the exp(-k² l²) small-wave suppression in grid spacings (dimensionless); 0: none."""
    hs_tolerance: float = 0.10
    """Relative Hs mismatch, grid vs continuous spectrum, above which a warning is raised."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.choppiness) and self.choppiness >= 0):
            raise ValueError(f"choppiness must be >= 0, got {self.choppiness}")
        if self.height_iterations < 1:
            raise ValueError(
                f"height_iterations must be >= 1 (the displaced surface needs at "
                f"least one correction), got {self.height_iterations}"
            )
        if not (math.isfinite(self.small_wave_cutoff) and self.small_wave_cutoff >= 0):
            raise ValueError(
                f"small_wave_cutoff must be >= 0 grid spacings, got {self.small_wave_cutoff}"
            )
        if not (math.isfinite(self.hs_tolerance) and self.hs_tolerance > 0):
            raise ValueError(f"hs_tolerance must be a positive fraction, got {self.hs_tolerance}")

    @classmethod
    def load(cls, path: str | Path = DEFAULT_CONFIG_PATH) -> "OceanConfig":
        """Read an ocean config TOML (errors name the file and the field)."""
        return load_toml(cls, path)


def mode_wavenumbers(size: float, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """(kx, ky) in rad/m of the (N, N) mode grid in FFT order, indexed [ix, iy] (eqs. 2.29, 3.24)."""
    m = np.fft.fftfreq(resolution, d=1.0 / resolution)
    dk = TWO_PI / size
    return np.meshgrid(m * dk, m * dk, indexing="ij")


_workspaces: dict[tuple[int, int], tuple[object, object]] = {}
"""(batch, n) -> (runtime info, FFT2): transform workspaces shared by sea states of one shape."""


def _fft_workspace(batch: int, n: int):
    """The FFT2 of this shape for the current Taichi runtime, created on first use.

    Sea states only use the transform between their evolve and finalize kernels inside one
    ``update``, so those of one shape can share it; this saves memory and, above all, the
    compilation of a new set of FFT kernels per ocean. A re-initialised runtime gets new ones.
    """
    from taichi_ocean.fft import FFT2

    info = runtime.ensure_init()
    cached = _workspaces.get((batch, n))
    if cached is None or cached[0] is not info:
        cached = (info, FFT2(batch, n))
        _workspaces[(batch, n)] = cached
    return cached[1]


def _validate_grid(size: float, resolution: int) -> None:
    if not (isinstance(size, (int, float)) and math.isfinite(size) and size > 0):
        raise ValueError(f"size must be a positive number of metres, got {size!r}")
    if (
        not isinstance(resolution, (int, np.integer))
        or resolution < MIN_RESOLUTION
        or resolution & (resolution - 1)
    ):
        raise ValueError(
            f"resolution must be a power of two >= {MIN_RESOLUTION} (the FFT's "
            f"grid points per side), got {resolution!r}"
        )


@ti.func
def _cmul(a, b):
    return ti.Vector([a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x])


@ti.func
def _pack(a, b):
    """a + i b for complex a, b stored as (re, im)."""
    return ti.Vector([a.x - b.y, a.y + b.x])


@ti.func
def _lerp2(c00, c01, c10, c11, tx, ty):
    """Bilinear blend of the corners c_ij of a cell at fractions (tx, ty) along (i, j)."""
    return (1.0 - tx) * ((1.0 - ty) * c00 + ty * c01) + tx * ((1.0 - ty) * c10 + ty * c11)


@ti.data_oriented
class WaterSurface:
    """What every water model offers on the host: sampling kernels around its ``height_at``."""

    num_seas: int
    """Number of sea states G."""

    @ti.kernel
    def sample_heights(
        self,
        points: ti.types.ndarray(dtype=ti.f32, ndim=2),
        sea_index: ti.types.ndarray(dtype=ti.i32, ndim=1),
        out: ti.types.ndarray(dtype=ti.f32, ndim=1),
    ):
        """out[p] = height_at(sea_index[p], points[p, 0], points[p, 1]), all on the device."""
        for p in range(points.shape[0]):
            out[p] = self.height_at(sea_index[p], points[p, 0], points[p, 1])

    def heights(self, points: np.ndarray, sea: int = 0) -> np.ndarray:
        """Elevation (m) of sea state ``sea`` above NumPy points (P, 2) of world x, y in m."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must have shape (P, 2) of world x, y in m, got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points must be finite")
        self._check_sea(sea)
        out = np.zeros(len(pts), dtype=np.float32)
        if len(pts):
            self.sample_heights(
                np.ascontiguousarray(pts, dtype=np.float32),
                np.full(len(pts), sea, dtype=np.int32),
                out,
            )
        return out.astype(np.float64)

    def _check_sea(self, sea: int) -> None:
        if not isinstance(sea, (int, np.integer)) or not 0 <= sea < self.num_seas:
            raise ValueError(f"sea must be an integer in [0, {self.num_seas}), got {sea!r}")


@ti.data_oriented
class FlatWater(WaterSurface):
    """Calm water at a constant level: the same device API as :class:`SeaStates`, without waves."""

    def __init__(self, level: float = 0.0, num_seas: int = 1):
        """``level``: elevation of the still surface (m); ``num_seas``: how many indices are valid."""
        runtime.ensure_init()
        if not math.isfinite(level):
            raise ValueError(f"level must be a finite number of metres, got {level}")
        if num_seas < 1:
            raise ValueError(f"num_seas must be >= 1, got {num_seas}")
        self.level = float(level)
        self.num_seas = int(num_seas)
        self.grid_per_metre = 1.0
        """Scale of ``grid_point`` (1/m): calm water has no grid, so coordinates stay metres."""
        self.time = 0.0

    @ti.func
    def height_at(self, sea: ti.i32, x: ti.f32, y: ti.f32) -> ti.f32:
        """The constant level (m), whatever the sea and point."""
        return ti.static(self.level)

    @ti.func
    def grid_point(self, x: ti.f32, y: ti.f32) -> ti.math.vec2:
        """(x, y) unchanged: calm water has no grid (``grid_per_metre`` = 1)."""
        return ti.math.vec2(x, y)

    @ti.func
    def height_near(self, sea: ti.i32, u: ti.f32, v: ti.f32) -> ti.f32:
        """The constant level (m), whatever the point."""
        return ti.static(self.level)

    @ti.func
    def amplitude_of(self, sea: ti.i32) -> ti.f32:
        """0: calm water has no waves."""
        return 0.0

    def update(self, t: float) -> None:
        """Nothing changes in calm water; records ``t`` (s)."""
        self.time = float(t)

    def significant_wave_height(self, sea: int = 0) -> float:
        """0 m."""
        self._check_sea(sea)
        return 0.0


@ti.data_oriented
class SeaStates(WaterSurface):
    """G wind seas on one periodic square grid, advanced together by :meth:`update`.

    Every sea state shares the size, resolution, spectrum, spreading and dispersion and has its own
    wind and random phases. By default each is calibrated to the fully developed Pierson-Moskowitz
    sea of its wind (U read as the mean wind speed at 19.5 m): Hs = 0.21 U²/g and ω_p = 0.877 g/U
    (see :mod:`taichi_ocean.spectra`). The grid must hold the peak wavelength (ValueError otherwise);
    a grid that loses more than ``hs_tolerance`` of Hs to its finite band warns.
    """

    def __init__(
        self,
        size: float,
        resolution: int,
        wind_speeds: Sequence[float],
        wind_directions: Sequence[float],
        spectrum: str = "tessendorf",
        spreading: str = "cos2",
        seed: int = 0,
        *,
        amplitude: float | None = None,
        config: OceanConfig | None = None,
    ):
        """
        Args:
            size: side of the periodic tile (m).
            resolution: grid points per side N, a power of two.
            wind_speeds: U per sea state (m/s at 19.5 m), >= 0; 0 gives a calm sea.
            wind_directions: direction each wind blows toward (rad, counter-clockwise from +x).
            spectrum: one of ``taichi_ocean.spectra.SPECTRA``.
            spreading: one of ``taichi_ocean.spreading.SPREADINGS``.
            seed: seed of the random phases; sea state g draws from (seed, g).
            amplitude: Tessendorf's A overriding the calibration (tessendorf spectrum only).
            config: constants; default ``OceanConfig()`` (= ocean.toml).
        """
        cfg = config or OceanConfig()
        _validate_grid(size, resolution)
        speeds = np.asarray(wind_speeds, dtype=np.float64).reshape(-1)
        directions = np.asarray(wind_directions, dtype=np.float64).reshape(-1)
        if speeds.size < 1 or speeds.shape != directions.shape:
            raise ValueError(
                f"need one wind direction per wind speed and at least one sea state, "
                f"got {speeds.size} speeds and {directions.size} directions"
            )
        if not (np.all(np.isfinite(speeds)) and np.all(speeds >= 0)):
            raise ValueError(f"wind speeds must be finite and >= 0 m/s, got {speeds.tolist()}")
        if not np.all(np.isfinite(directions)):
            raise ValueError(f"wind directions must be finite radians, got {directions.tolist()}")
        check_spectrum(spectrum, amplitude)
        spread = get_spreading(spreading)

        kx, ky = mode_wavenumbers(size, resolution)
        k = np.hypot(kx, ky)
        half = resolution // 2
        m = np.fft.fftfreq(resolution, d=1.0 / resolution)
        # The mean and the Nyquist lines have no -k partner of their own: leave them empty.
        live = (k > 0) & (np.abs(m)[:, None] != half) & (np.abs(m)[None, :] != half)
        k_live = k[live]
        omega_live = angular_frequency(k_live, cfg.dispersion)
        heading = np.arctan2(ky[live], kx[live])
        dk2 = (TWO_PI / size) ** 2
        cutoff = cfg.small_wave_cutoff * size / resolution
        g = cfg.dispersion.gravity

        h0 = np.zeros((speeds.size, resolution, resolution), dtype=np.complex128)
        for sea, (u, direction) in enumerate(zip(speeds, directions)):
            if u == 0.0:
                continue
            spec = spectrum_from_wind(spectrum, u, cfg.spectrum, g, amplitude)
            omega_p = spec.peak_frequency
            self.check_peak(size, resolution, u, wavenumber(omega_p, cfg.dispersion))
            density = (
                spec.wavenumber_density(k_live, cfg.dispersion)
                * spread(
                    wrap_angle(heading - direction),
                    omega_live / omega_p,
                    u * omega_p / g,
                    cfg.spreading,
                )
                / k_live
                * np.exp(-((k_live * cutoff) ** 2))
            )  # eq. 2.24 on the k-grid, Tessendorf's suppression
            if amplitude is None:
                self._check_band(
                    sea,
                    u,
                    4.0 * math.sqrt(density.sum() * dk2),
                    spec.significant_wave_height(),
                    cfg.hs_tolerance,
                )
            rng = np.random.default_rng([seed, sea])
            xi = rng.standard_normal((2, k_live.size))
            # E|h0|² = Ψ Δk² / 2: the pair (k, -k) then carries the variance Ψ Δk² (eq. 2.21).
            h0[sea][live] = (xi[0] + 1j * xi[1]) * np.sqrt(density * dk2 / 2.0) / math.sqrt(2.0)

        self.wind_speeds = speeds
        self.wind_directions = directions
        self.spectrum = spectrum
        self.spreading = spreading
        self.seed = seed
        self._build(size, h0, cfg)

    @classmethod
    def from_amplitudes(
        cls, size: float, h0: np.ndarray, config: OceanConfig | None = None
    ) -> "SeaStates":
        """Sea states of given mode amplitudes h0 (G, N, N) complex, FFT order, indexed [ix, iy].

        The elevation is η(x, t) = Σ_k [h0(k) e^{-iωt} + conj(h0(-k)) e^{iωt}] e^{ik·x}; the mean
        and Nyquist modes are dropped. No calibration and no peak check.
        """
        h0 = np.asarray(h0, dtype=np.complex128)
        if h0.ndim != 3 or h0.shape[1] != h0.shape[2]:
            raise ValueError(f"h0 must have shape (G, N, N), got {h0.shape}")
        _validate_grid(size, h0.shape[1])
        if not np.all(np.isfinite(h0)):
            raise ValueError("h0 must be finite")
        n = h0.shape[1]
        h0 = h0.copy()
        h0[:, 0, 0] = 0.0
        h0[:, n // 2, :] = 0.0
        h0[:, :, n // 2] = 0.0
        self = cls.__new__(cls)
        self.wind_speeds = np.full(h0.shape[0], np.nan)
        self.wind_directions = np.full(h0.shape[0], np.nan)
        self.spectrum = self.spreading = "custom"
        self.seed = None
        self._build(size, h0, config or OceanConfig())
        return self

    @staticmethod
    def check_peak(size: float, resolution: int, wind_speed: float, k_peak: float) -> None:
        """Raise ValueError, naming the sizes, where a ``size`` m tile of ``resolution`` points
        cannot hold or resolve the peak wavenumber ``k_peak`` (rad/m) of a ``wind_speed`` sea."""
        peak_wavelength = TWO_PI / float(k_peak)
        if peak_wavelength > size:
            raise ValueError(
                f"a {size:g} m grid cannot hold the {peak_wavelength:.1f} m peak wavelength of a "
                f"{wind_speed:g} m/s wind: use size >= {peak_wavelength:.0f} m (several times it "
                f"for a calibrated Hs)"
            )
        if peak_wavelength < MIN_POINTS_PER_PEAK_WAVE * size / resolution:
            raise ValueError(
                f"grid spacing {size / resolution:.3g} m cannot resolve the {peak_wavelength:.3g} m "
                f"peak wavelength of a {wind_speed:g} m/s wind: raise resolution or lower size"
            )

    @staticmethod
    def _check_band(
        sea: int, wind_speed: float, hs_grid: float, hs_target: float, tolerance: float
    ) -> None:
        if abs(hs_grid / hs_target - 1.0) > tolerance:
            warnings.warn(
                f"sea state {sea} ({wind_speed:g} m/s): the grid holds Hs = {hs_grid:.3f} m of the "
                f"spectrum's {hs_target:.3f} m ({100 * (hs_grid / hs_target - 1):+.0f} %); widen "
                f"the grid (size) or refine it (resolution) for a calibrated sea",
                RuntimeWarning,
                stacklevel=3,
            )

    def _build(self, size: float, h0: np.ndarray, cfg: OceanConfig) -> None:
        """Allocate the device state for modes h0 (G, N, N) and tabulate ω on the grid."""
        runtime.ensure_init()
        self.config = cfg
        self.size = float(size)
        self.n = int(h0.shape[1])
        self.num_seas = int(h0.shape[0])
        self.dx = self.size / self.n
        self.grid_per_metre = 1.0 / self.dx
        """Grid coordinates (node units) per metre, for ``grid_point`` / ``height_near`` (1/m)."""
        self.choppiness = float(cfg.choppiness)
        self.height_iterations = int(cfg.height_iterations)
        self.time = 0.0
        self.h0 = h0
        kx, ky = mode_wavenumbers(self.size, self.n)
        self.omega = angular_frequency(np.hypot(kx, ky), cfg.dispersion)
        # Time-averaged variance of each realised sea: Σ_k |h0(k)|² + |h0(-k)|².
        variance = 2.0 * np.sum(np.abs(h0) ** 2, axis=(1, 2))
        self._hs = 4.0 * np.sqrt(variance)

        self._h0 = ti.Vector.field(2, ti.f32, shape=h0.shape)
        self._h0.from_numpy(np.stack([h0.real, h0.imag], axis=-1).astype(np.float32))
        self._omega = ti.field(ti.f64, shape=(self.n, self.n))
        self._omega.from_numpy(self.omega)
        k_safe = np.where(np.hypot(kx, ky) > 0, np.hypot(kx, ky), 1.0)  # k = 0: kx = ky = 0
        chop = self.choppiness * np.stack([kx / k_safe, ky / k_safe], axis=-1)
        self._chop = ti.Vector.field(2, ti.f32, shape=(self.n, self.n))
        """λ k/|k| per mode (eq. 3.23)."""
        self._chop.from_numpy(chop.astype(np.float32))
        self._phase = ti.Vector.field(2, ti.f32, shape=(self.n, self.n))
        """e^{-iωt} per mode at the time of the last update."""
        self._amplitude = ti.field(ti.f32, shape=self.num_seas)
        self._amplitude.from_numpy((self._hs / 2.0).astype(np.float32))
        self.fft = _fft_workspace((3 * self.num_seas + 1) // 2, self.n)
        """Transform workspace (shared by sea states of one shape): packed (η, Dx, Dy) pairs."""
        self.surface = ti.Vector.field(3, ti.f32, shape=(self.num_seas, self.n, self.n))
        """(η, Dx, Dy) in m of the water particle whose rest position is node (ix·dx, iy·dx)."""
        self.elevation = ti.field(ti.f32, shape=(self.num_seas, self.n, self.n))
        """Elevation (m) of the displaced surface above node (ix·dx, iy·dx)."""
        self.cells = ti.Vector.field(4, ti.f32, shape=(self.num_seas, self.n, self.n))
        """Per cell, the elevations of its four corners (i, j), (i, j+1), (i+1, j), (i+1, j+1)
        (periodic): what ``height_at`` reads, one contiguous load per sample instead of four."""
        self.update(0.0)

    def update(self, t: float) -> None:
        """Advance every sea state to time ``t`` (s): evolve, one batched inverse FFT, finalize."""
        if not math.isfinite(t):
            raise ValueError(f"time must be finite seconds, got {t}")
        self._evolve(float(t))
        self.fft.execute(inverse=True, normalize=False)
        self._finalize()
        self.time = float(t)

    @ti.func
    def _spectrum_of(self, sea, ix, iy, jx, jy, e):
        """H(k, t) of one sea at mode (ix, iy), whose -k partner is (jx, jy); e = e^{-iωt}."""
        return _cmul(self._h0[sea, ix, iy], e) + _cmul(self._h0[sea, jx, jy], e) * ti.Vector(
            [1.0, -1.0]
        )  # + conj(h0(-k) e^{-iωt})

    @ti.func
    def _pack_row(self, p, ix, single: ti.template()):
        """Fill the transform slots of row ix for the pair of seas (2p, 2p+1), or the last sea."""
        n = ti.static(self.n)
        jx = (n - ix) & (n - 1)
        for iy in range(n):
            jy = (n - iy) & (n - 1)
            e = self._phase[ix, iy]
            c = self._chop[ix, iy]
            ha = self._spectrum_of(2 * p, ix, iy, jx, jy, e)
            iha = ti.Vector([-ha.y, ha.x])
            self.fft.data[3 * p, ix, iy] = _pack(ha, c.x * iha)  # η + i Dx  (eq. 3.23)
            if ti.static(single):
                self.fft.data[3 * p + 1, ix, iy] = c.y * iha  # Dy + i 0
            else:
                hb = self._spectrum_of(2 * p + 1, ix, iy, jx, jy, e)
                ihb = ti.Vector([-hb.y, hb.x])
                self.fft.data[3 * p + 1, ix, iy] = _pack(c.y * iha, hb)
                self.fft.data[3 * p + 2, ix, iy] = _pack(c.x * ihb, c.y * ihb)

    @ti.kernel
    def _evolve(self, t: ti.f64):
        n = ti.static(self.n)
        pairs = ti.static(self.num_seas // 2)
        for ix in range(n):  # e^{-iωt} of every mode, shared by all seas
            for iy in range(n):
                phase = self._omega[ix, iy] * t
                phase -= TWO_PI * ti.floor(
                    phase / TWO_PI
                )  # in f64: f32 phases stay exact for long t
                ph = ti.cast(phase, ti.f32)
                self._phase[ix, iy] = ti.Vector([ti.cos(ph), -ti.sin(ph)])
        if ti.static(pairs > 0):
            for p, ix in ti.ndrange(pairs, n):  # one row of one pair of seas per iteration
                self._pack_row(p, ix, False)
        if ti.static(self.num_seas % 2 == 1):
            for ix in range(n):
                self._pack_row(pairs, ix, True)

    @ti.func
    def _unpack_row(self, p, ix, single: ti.template()):
        """Store row ix of (η, Dx, Dy) for the pair of seas (2p, 2p+1), or the last sea."""
        for iy in range(ti.static(self.n)):
            z0 = self.fft.data[3 * p, ix, iy]
            z1 = self.fft.data[3 * p + 1, ix, iy]
            self.surface[2 * p, ix, iy] = ti.Vector([z0.x, z0.y, z1.x])
            if ti.static(not single):
                z2 = self.fft.data[3 * p + 2, ix, iy]
                self.surface[2 * p + 1, ix, iy] = ti.Vector([z1.y, z2.x, z2.y])

    @ti.kernel
    def _finalize(self):
        n = ti.static(self.n)
        pairs = ti.static(self.num_seas // 2)
        if ti.static(pairs > 0):
            for p, ix in ti.ndrange(pairs, n):
                self._unpack_row(p, ix, False)
        if ti.static(self.num_seas % 2 == 1):
            for ix in range(n):
                self._unpack_row(pairs, ix, True)
        for sea, ix in ti.ndrange(self.num_seas, n):  # the displaced surface above each node
            for iy in range(n):
                px = ti.cast(ix, ti.f32) * self.dx
                py = ti.cast(iy, ti.f32) * self.dx
                node = self.surface[sea, ix, iy]
                qx = px - node[1]  # first step x0 <- p - D(x0) from x0 = p: exact at a node
                qy = py - node[2]
                for _ in ti.static(range(self.height_iterations - 1)):
                    s = self._bilinear(self.surface, sea, qx, qy)
                    qx = px - s[1]
                    qy = py - s[2]
                self.elevation[sea, ix, iy] = self._bilinear(self.surface, sea, qx, qy)[0]
        for sea, ix in ti.ndrange(self.num_seas, n):
            ix1 = (ix + 1) & (n - 1)
            for iy in range(n):
                iy1 = (iy + 1) & (n - 1)
                self.cells[sea, ix, iy] = ti.Vector(
                    [
                        self.elevation[sea, ix, iy],
                        self.elevation[sea, ix, iy1],
                        self.elevation[sea, ix1, iy],
                        self.elevation[sea, ix1, iy1],
                    ]
                )

    @ti.func
    def _bilinear(self, grid: ti.template(), sea, x, y):
        """``grid[sea]`` interpolated between the four nodes around (x, y) in m (periodic)."""
        return self._bilinear_grid(
            grid, sea, x * ti.static(1.0 / self.dx), y * ti.static(1.0 / self.dx)
        )

    @ti.func
    def _cell_of(self, u, v):
        """Lower node (i0, j0) of the cell holding grid coordinates (u, v) (node units, periodic)
        and the fractions (tx, ty) inside it: one floor per axis, the wrap is the integer mask."""
        n = ti.static(self.n)
        fu = ti.floor(u)
        fv = ti.floor(v)
        return ti.cast(fu, ti.i32) & (n - 1), ti.cast(fv, ti.i32) & (n - 1), u - fu, v - fv

    @ti.func
    def _bilinear_grid(self, grid: ti.template(), sea, u, v):
        """``grid[sea]`` interpolated at grid coordinates (u, v) (node units, periodic)."""
        n = ti.static(self.n)
        i0, j0, tx, ty = self._cell_of(u, v)
        i1 = (i0 + 1) & (n - 1)
        j1 = (j0 + 1) & (n - 1)
        return _lerp2(
            grid[sea, i0, j0], grid[sea, i0, j1], grid[sea, i1, j0], grid[sea, i1, j1], tx, ty
        )

    @ti.func
    def height_at(self, sea: ti.i32, x: ti.f32, y: ti.f32) -> ti.f32:
        """Elevation (m) of the displaced surface of ``sea`` above world (x, y) in m."""
        g = self.grid_point(x, y)
        return self.height_near(sea, g[0], g[1])

    @ti.func
    def grid_point(self, x: ti.f32, y: ti.f32) -> ti.math.vec2:
        """World (x, y) in m as grid coordinates (node units), wrapped into [0, N) first so that
        f32 keeps its precision far from the origin."""
        size = ti.static(self.size)
        px = x - size * ti.floor(x * ti.static(1.0 / self.size))
        py = y - size * ti.floor(y * ti.static(1.0 / self.size))
        return ti.math.vec2(px * ti.static(1.0 / self.dx), py * ti.static(1.0 / self.dx))

    @ti.func
    def height_near(self, sea: ti.i32, u: ti.f32, v: ti.f32) -> ti.f32:
        """Elevation (m) at grid coordinates (u, v) (node units) within a few tiles of [0, N):
        a hull's vertices are ``grid_point(origin)`` plus their body offset times
        ``grid_per_metre``, so a boat wraps once and its vertices need no wrap of their own."""
        i0, j0, tx, ty = self._cell_of(u, v)
        c = self.cells[sea, i0, j0]
        return _lerp2(c[0], c[1], c[2], c[3], tx, ty)

    @ti.func
    def amplitude_of(self, sea: ti.i32) -> ti.f32:
        """Wave amplitude A of eq. 3.11 for ``sea``: Hs/2 (m)."""
        return self._amplitude[sea]

    def significant_wave_height(self, sea: int = 0) -> float:
        """Hs = 4 sqrt(m0) of sea state ``sea`` as realised on the grid (m).

        m0 is the time-averaged variance of the elevation of this realisation,
        Σ_k |h0(k)|² + |h0(-k)|²: it does not change with t.
        """
        self._check_sea(sea)
        return float(self._hs[sea])

    def surface_grid(self) -> np.ndarray:
        """(G, N, N, 3) array of (η, Dx, Dy) in m at the undisplaced nodes, after the last update."""
        return self.surface.to_numpy()

    def random_offsets(self, num_boats: int, seed: int) -> np.ndarray:
        """(num_boats, 2) float32 offsets (m), uniform over the tile, one per boat, from ``seed``.

        Boats of one sea state add their offset to their position when sampling, so they see
        independent stretches of the same sea (translation invariance, eq. 3.22).
        """
        if num_boats < 0:
            raise ValueError(f"num_boats must be >= 0, got {num_boats}")
        rng = np.random.default_rng(seed)
        return rng.uniform(0.0, self.size, size=(num_boats, 2)).astype(np.float32)


@ti.data_oriented
class Ocean(SeaStates):
    """One sea state: the G = 1 convenience over :class:`SeaStates`."""

    def __init__(
        self,
        size: float,
        resolution: int,
        wind_speed: float,
        wind_direction: float,
        spectrum: str = "tessendorf",
        spreading: str = "cos2",
        seed: int = 0,
        *,
        amplitude: float | None = None,
        config: OceanConfig | None = None,
    ):
        """``size`` (m), ``resolution`` (points per side), ``wind_speed`` (m/s at 19.5 m),
        ``wind_direction`` (rad, toward which the wind blows, counter-clockwise from +x): see
        :class:`SeaStates`."""
        super().__init__(
            size,
            resolution,
            [wind_speed],
            [wind_direction],
            spectrum,
            spreading,
            seed,
            amplitude=amplitude,
            config=config,
        )
