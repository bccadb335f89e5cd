"""The Taichi FFT ocean against direct (non-FFT) float64 sums, Gerstner waves, dispersion and
Pierson-Moskowitz, plus the device sampling contract the vessel kernels use."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy import optimize

from taichi_ocean import FlatWater, Ocean, OceanConfig, SeaStates
from taichi_ocean.dispersion import DispersionConfig
from taichi_ocean.ocean import DEFAULT_CONFIG_PATH
from taichi_ocean.runtime import ti

G = 9.81
PM_HS = 0.21  # Hs = 0.21 U²/g (Pierson-Moskowitz, U at 19.5 m)
PM_PEAK = 0.877  # ω_p = 0.877 g/U


# ---------------------------------------------------------------- direct sums (NumPy, float64)


def _modes(size, n):
    k1 = 2 * np.pi * np.fft.fftfreq(n, d=size / n)
    kx, ky = np.meshgrid(k1, k1, indexing="ij")
    return kx.ravel(), ky.ravel()


class DirectSea:
    """η, D and their bounds from the explicit sum over all modes of one sea state (eq. 2.19)."""

    def __init__(self, sea: SeaStates, index: int, t: float, omega=None):
        n = sea.n
        self.kx, self.ky = _modes(sea.size, n)
        k = np.hypot(self.kx, self.ky)
        w = np.sqrt(G * k) if omega is None else omega(k)
        h0 = sea.h0[index].ravel()
        neg = (-np.arange(n)) % n
        h0m = sea.h0[index][neg][:, neg].ravel()  # h0(-k)
        self.h = h0 * np.exp(-1j * w * t) + np.conj(h0m) * np.exp(1j * w * t)
        with np.errstate(invalid="ignore", divide="ignore"):
            ux = np.where(k > 0, self.kx / k, 0.0)
            uy = np.where(k > 0, self.ky / k, 0.0)
        lam = sea.choppiness
        self.dx_hat = 1j * lam * ux * self.h
        self.dy_hat = 1j * lam * uy * self.h
        live = self.h != 0  # empty modes add nothing: drop them to keep the sums small
        self.kx, self.ky, self.h = self.kx[live], self.ky[live], self.h[live]
        self.dx_hat, self.dy_hat = self.dx_hat[live], self.dy_hat[live]

    def _sum(self, coeff, x, y):
        phase = np.exp(1j * (np.outer(x, self.kx) + np.outer(y, self.ky)))
        return phase @ coeff

    def eta(self, x, y):
        return self._sum(self.h, np.atleast_1d(x), np.atleast_1d(y))

    def disp(self, x, y):
        x, y = np.atleast_1d(x), np.atleast_1d(y)
        return self._sum(self.dx_hat, x, y), self._sum(self.dy_hat, x, y)

    def undisplaced(self, p):
        """x0 with x0 + D(x0) = p, by a root finder on the exact sums."""

        def residual(q):
            dx, dy = self.disp(q[0], q[1])
            return [q[0] + dx[0].real - p[0], q[1] + dy[0].real - p[1]]

        sol = optimize.root(residual, p, tol=1e-13)
        assert sol.success
        return sol.x

    def bounds(self):
        """Triangle-inequality bounds: max|f|, Lipschitz constants, max second derivatives."""
        a = np.abs(self.h)
        d = np.abs(self.dx_hat) + np.abs(self.dy_hat)  # bounds |D| of the vector, per mode
        k = np.hypot(self.kx, self.ky)
        return {
            "eta_grad": (k * a).sum(),
            "eta_curv": (k**2 * a).sum(),
            "disp_lip": (k * d).sum(),
            "disp_curv": (k**2 * d).sum(),
            "disp_max": d.sum(),
        }


def _cfg(**kw):
    return dataclasses.replace(OceanConfig(), **kw)


# ---------------------------------------------------------------- grid vs direct sum


def test_fft_grid_equals_direct_sum_of_all_components():
    sea = SeaStates(
        40.0,
        32,
        [3.0, 4.0, 3.5],
        [0.4, 2.0, -1.0],
        seed=5,
        spreading="mitsuyasu",
        config=_cfg(hs_tolerance=1.0),
    )
    t = 7.3
    sea.update(t)
    grid = sea.surface_grid()
    x1 = np.arange(sea.n) * sea.dx
    xx, yy = np.meshgrid(x1, x1, indexing="ij")
    for index in range(3):
        ref = DirectSea(sea, index, t)
        eta = ref.eta(xx.ravel(), yy.ravel())
        dx, dy = ref.disp(xx.ravel(), yy.ravel())
        # The direct sums of a Hermitian-paired spectrum are real.
        assert np.abs(eta.imag).max() < 1e-12 * np.abs(eta.real).max()
        scale = np.abs(eta.real).max()
        np.testing.assert_allclose(grid[index, ..., 0].ravel(), eta.real, atol=2e-5 * scale)
        np.testing.assert_allclose(grid[index, ..., 1].ravel(), dx.real, atol=2e-5 * scale)
        np.testing.assert_allclose(grid[index, ..., 2].ravel(), dy.real, atol=2e-5 * scale)


def test_heights_at_arbitrary_points_match_direct_sum_within_interpolation_bound():
    # Few long modes: the bilinear errors are small and bounded from the exact sums.
    n, size, iterations = 128, 100.0, 8
    rng = np.random.default_rng(11)
    h0 = np.zeros((1, n, n), complex)
    low = [(i, j) for i in range(-2, 3) for j in range(-2, 3) if (i, j) != (0, 0)]
    for i, j in low:
        h0[0, i % n, j % n] = 0.05 * (rng.standard_normal() + 1j * rng.standard_normal())
    sea = SeaStates.from_amplitudes(
        size, h0, config=_cfg(choppiness=1.0, height_iterations=iterations)
    )
    t = 2.0
    sea.update(t)
    ref = DirectSea(sea, 0, t)
    b = ref.bounds()
    lip = b["disp_lip"]
    assert lip < 0.5  # contraction: the fixed-point iteration converges
    h = sea.dx
    # The ocean solves x0 + D(x0) = p at every node with bilinear D, takes the bilinear η there,
    # and interpolates those node values bilinearly. Bound each step from the exact sums:
    e_root = (h**2 / 8 * b["disp_curv"] + lip**iterations * b["disp_max"]) / (1 - lip)
    e_node = h**2 / 8 * b["eta_curv"] + b["eta_grad"] * e_root
    # Second derivatives of the surface above p, η(x0(p)), with |dx0/dp| <= 1/(1 - lip):
    curv = b["eta_curv"] / (1 - lip) ** 2 + b["eta_grad"] * b["disp_curv"] / (1 - lip) ** 3
    tol = e_node + h**2 / 4 * curv + 1e-5  # + float32 rounding
    points = rng.uniform(-size, 2 * size, size=(30, 2))
    got = sea.heights(points)
    expected = np.array([ref.eta(*ref.undisplaced(p))[0].real for p in points])
    err = np.abs(got - expected).max()
    assert err < tol, (err, tol)
    # The elevation of the undisplaced node grid would be wrong by far more: the correction matters.
    naive = np.array([ref.eta(p[0], p[1])[0].real for p in points])
    assert np.abs(naive - expected).max() > 10 * err


def test_heights_of_a_calibrated_sea_match_direct_sum():
    # Strong small-wave suppression (l = one grid spacing): every mode left spans several nodes.
    sea = Ocean(
        40.0,
        64,
        4.0,
        0.7,
        seed=2,
        config=_cfg(height_iterations=4, hs_tolerance=1.0, small_wave_cutoff=1.0),
    )
    t = 3.1
    sea.update(t)
    ref = DirectSea(sea, 0, t)
    points = np.random.default_rng(0).uniform(0, 40.0, size=(60, 2))
    expected = np.array([ref.eta(*ref.undisplaced(p))[0].real for p in points])
    err = sea.heights(points) - expected
    hs = sea.significant_wave_height()
    # Bilinear interpolation between nodes is the error left (measured: ~1 % rms, 3 % max of Hs).
    assert np.sqrt(np.mean(err**2)) < 0.02 * hs
    assert np.abs(err).max() < 0.06 * hs


# ---------------------------------------------------------------- single waves


def _single_wave(size, n, m, amplitude, choppiness, dispersion=DispersionConfig()):
    h0 = np.zeros((1, n, n), complex)
    h0[0, m % n, 0] = amplitude / 2  # η = a cos(k x - ω t)
    return SeaStates.from_amplitudes(
        size, h0, config=_cfg(choppiness=choppiness, dispersion=dispersion)
    )


def _phase(sea, m):
    row = sea.surface_grid()[0, :, 0, 0].astype(np.float64)
    return np.angle(np.fft.fft(row)[m % sea.n])


@pytest.mark.parametrize("depth", [None, 4.0])
def test_single_component_moves_at_the_phase_speed(depth):
    size, n, m = 64.0, 32, 3
    k = 2 * np.pi * m / size
    c_ref = math.sqrt(G / k * (1.0 if depth is None else math.tanh(k * depth)))
    sea = _single_wave(size, n, m, 0.5, 0.0, DispersionConfig(depth=depth))
    t1, t2 = 1.0, 1.4
    sea.update(t1)
    p1 = _phase(sea, m)
    sea.update(t2)
    p2 = _phase(sea, m)
    # η = a cos(k x - ω t): the phase of the k-th Fourier coefficient falls by ω Δt.
    omega = ((p1 - p2) % (2 * np.pi)) / (t2 - t1)
    assert omega / k == pytest.approx(c_ref, rel=1e-4)


def test_choppy_wave_is_gerstner_and_travels_downwind_through_heights():
    size, n, m, a = 64.0, 64, 2, 0.8
    k = 2 * np.pi * m / size
    sea = _single_wave(size, n, m, a, 1.0)
    t = 0.9
    sea.update(t)
    x0 = np.arange(n) * sea.dx
    phi = k * x0 - math.sqrt(G * k) * t
    grid = sea.surface_grid()[0, :, 0]
    # Gerstner (Tessendorf 2001, eq. 6): x = x0 - A sin(k x0 - ωt), z = A cos(k x0 - ωt).
    np.testing.assert_allclose(grid[:, 0], a * np.cos(phi), atol=2e-6)
    np.testing.assert_allclose(grid[:, 1], -a * np.sin(phi), atol=2e-6)
    np.testing.assert_allclose(grid[:, 2], 0.0, atol=2e-6)
    # Displaced nodes crowd at the crest (x spacing (1 - a k cos φ) dx) and spread in the trough.
    spacing = np.diff(x0 + grid[:, 1])
    crest, trough = np.argmax(grid[:-1, 0]), np.argmin(grid[:-1, 0])
    assert spacing[crest] < sea.dx < spacing[trough]
    # The Eulerian profile sampled by heights() moves by c Δt toward +x (the wave's k).
    points = np.stack([np.linspace(0, size, 50), np.full(50, 3.0)], axis=1)
    before = sea.heights(points)
    dt = 0.5
    sea.update(t + dt)
    after = sea.heights(points + [math.sqrt(G / k) * dt, 0.0])
    np.testing.assert_allclose(after, before, atol=0.02 * a)


# ---------------------------------------------------------------- statistics vs Pierson-Moskowitz


def _binned_peak(sea, times):
    """ω at the maximum of the realised frequency spectrum S(ω), from NumPy FFTs of the surface.

    Per ω = sqrt(g k) bin: the mean power |c|² of the modes in it, divided by Δk², is the k-space
    density Ψ; S(ω) = 2π k Ψ dk/dω. Averaging per mode (not summing) keeps the irregular count of
    lattice points per ring out of the estimate.
    """
    kx, ky = _modes(sea.size, sea.n)
    w = np.sqrt(G * np.hypot(kx, ky))
    width = 0.05 * G / sea.wind_speeds[0]
    bins = np.arange(0.0, w.max() + width, width)
    count = np.histogram(w, bins)[0]
    power = np.zeros(len(bins) - 1)
    for t in times:
        sea.update(t)
        for eta in sea.surface_grid()[..., 0]:
            c = np.fft.fft2(eta.astype(np.float64)) / sea.n**2
            power += np.histogram(w, bins, weights=np.abs(c.ravel()) ** 2)[0]
    centre = 0.5 * (bins[1:] + bins[:-1])
    k = centre**2 / G
    density = power / np.maximum(count, 1) / (2 * np.pi / sea.size) ** 2
    spectrum = 2 * np.pi * k * density * (2 * centre / G)
    return centre[np.argmax(spectrum)]


@pytest.mark.parametrize("u, size", [(8.0, 600.0), (12.0, 1200.0)])
def test_calibrated_hs_and_peak_period_match_pierson_moskowitz(u, size):
    seas = SeaStates(size, 256, [u] * 4, [0.3] * 4, seed=21)
    times = [0.0, 13.0, 29.0]
    variances = []
    for t in times:
        seas.update(t)
        variances.append(seas.surface_grid()[..., 0].astype(np.float64).var(axis=(1, 2)))
    realised_hs = 4 * np.sqrt(np.mean(variances, axis=0))
    assert realised_hs.mean() == pytest.approx(PM_HS * u**2 / G, rel=0.10)
    reported = np.array([seas.significant_wave_height(i) for i in range(4)])
    np.testing.assert_allclose(reported, realised_hs, rtol=0.10)
    peak_period = 2 * np.pi / _binned_peak(seas, times)
    assert peak_period == pytest.approx(2 * np.pi / (PM_PEAK * G / u), rel=0.10)


def test_free_tessendorf_amplitude_scales_hs_as_its_square_root():
    # Hs ∝ sqrt(A) (variance ∝ A); the calibrated A is α/2 = 4.05e-3.
    calibrated = Ocean(300.0, 64, 8.0, 0.0, seed=6)
    free = Ocean(300.0, 64, 8.0, 0.0, seed=6, amplitude=4 * 8.1e-3 / 2)
    assert free.significant_wave_height() == pytest.approx(
        2 * calibrated.significant_wave_height(), rel=1e-6
    )


def test_grid_that_cannot_hold_the_peak_raises_and_a_lossy_one_warns():
    with pytest.raises(ValueError, match="cannot hold the .* peak wavelength"):
        Ocean(100.0, 64, 12.0, 0.0)  # λ_p ≈ 120 m
    with pytest.raises(ValueError, match="cannot resolve"):
        Ocean(4096.0, 16, 3.0, 0.0)
    with pytest.warns(RuntimeWarning, match="grid holds Hs"):
        Ocean(1000.0, 32, 12.0, 0.0)  # 31 m spacing loses the short waves


# ---------------------------------------------------------------- realness, seeds, periodicity


@pytest.mark.parametrize("num_seas", [1, 3])
def test_discarded_imaginary_part_is_zero(num_seas):
    # With an odd number of real fields, the last transform holds Dy + i·0: its imaginary part is
    # discarded and must vanish for a real surface.
    seas = SeaStates(200.0, 64, [6.0] * num_seas, [0.5] * num_seas, seed=4)
    seas.update(5.0)
    last = seas.fft.data.to_numpy()[-1]
    assert np.abs(last[..., 1]).max() < 1e-5 * np.abs(last[..., 0]).max()


def test_seeds_reproduce_and_differ():
    a = Ocean(200.0, 64, 6.0, 0.5, seed=9)
    b = Ocean(200.0, 64, 6.0, 0.5, seed=9)
    c = Ocean(200.0, 64, 6.0, 0.5, seed=10)
    for o in (a, b, c):
        o.update(4.0)
    np.testing.assert_array_equal(a.surface_grid(), b.surface_grid())
    assert np.abs(a.surface_grid() - c.surface_grid()).max() > 0.1 * np.abs(a.surface_grid()).max()
    # Sea state g of a batch is the same sea whatever the batch size.
    batch = SeaStates(200.0, 64, [6.0, 7.0], [0.5, 0.1], seed=9)
    batch.update(4.0)
    np.testing.assert_allclose(batch.surface_grid()[0], a.surface_grid()[0], atol=1e-6)


def test_tiles_periodically_and_offsets_are_seeded():
    ocean = Ocean(200.0, 64, 6.0, 0.5, seed=1)
    ocean.update(2.5)
    p = np.random.default_rng(3).uniform(0, 200, size=(20, 2))
    base = ocean.heights(p)
    np.testing.assert_allclose(ocean.heights(p + [400.0, -200.0]), base, atol=1e-4)
    off = ocean.random_offsets(100, seed=7)
    np.testing.assert_array_equal(off, ocean.random_offsets(100, seed=7))
    assert off.shape == (100, 2) and off.min() >= 0 and off.max() < 200.0
    assert not np.array_equal(off, ocean.random_offsets(100, seed=8))


def test_energy_travels_with_the_wind_for_one_sided_spreading():
    direction = 2.2
    ocean = Ocean(300.0, 64, 7.0, direction, spreading="mitsuyasu", seed=3)
    kx, ky = _modes(ocean.size, ocean.n)
    power = np.abs(ocean.h0[0].ravel()) ** 2
    mean = np.arctan2(
        (power * ky / np.maximum(np.hypot(kx, ky), 1e-12)).sum(),
        (power * kx / np.maximum(np.hypot(kx, ky), 1e-12)).sum(),
    )
    assert abs((mean - direction + np.pi) % (2 * np.pi) - np.pi) < 0.1


# ---------------------------------------------------------------- device sampling contract


@ti.data_oriented
class _Probe:
    """A stand-in for a vessel kernel: samples any water model through its ti.func API."""

    def __init__(self, water):
        self.water = water

    @ti.kernel
    def run(
        self,
        pts: ti.types.ndarray(dtype=ti.f32, ndim=2),
        seas: ti.types.ndarray(dtype=ti.i32, ndim=1),
        out: ti.types.ndarray(dtype=ti.f32, ndim=2),
    ):
        for p in range(pts.shape[0]):
            out[p, 0] = self.water.height_at(seas[p], pts[p, 0], pts[p, 1])
            out[p, 1] = self.water.amplitude_of(seas[p])


def test_height_at_inside_foreign_kernels_and_sample_heights_on_torch_tensors():
    seas = SeaStates(100.0, 64, [5.0, 7.0], [0.0, 1.0], seed=2)
    seas.update(1.5)
    pts = torch.rand(64, 2, dtype=torch.float32) * 300 - 100
    idx = torch.randint(0, 2, (64,), dtype=torch.int32)
    out = torch.zeros(64, 2, dtype=torch.float32)
    _Probe(seas).run(pts, idx, out)
    ref = np.where(idx.numpy() == 0, seas.heights(pts.numpy(), 0), seas.heights(pts.numpy(), 1))
    np.testing.assert_allclose(out[:, 0].numpy(), ref, atol=1e-6)
    amps = [seas.significant_wave_height(i) / 2 for i in range(2)]
    np.testing.assert_allclose(out[:, 1].numpy(), np.take(amps, idx.numpy()), rtol=1e-6)
    direct = torch.zeros(64, dtype=torch.float32)
    seas.sample_heights(pts, idx, direct)
    np.testing.assert_allclose(direct.numpy(), ref, atol=1e-6)

    flat = FlatWater(level=0.25, num_seas=2)
    _Probe(flat).run(pts, idx, out)
    assert torch.all(out[:, 0] == 0.25) and torch.all(out[:, 1] == 0.0)


def test_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match="valid options: tessendorf, pierson-moskowitz, jonswap"):
        Ocean(200.0, 64, 6.0, 0.0, spectrum="harris")
    with pytest.raises(ValueError, match="valid options: cos2, mitsuyasu"):
        Ocean(200.0, 64, 6.0, 0.0, spreading="cos")
    with pytest.raises(ValueError, match="power of two"):
        Ocean(200.0, 48, 6.0, 0.0)
    with pytest.raises(ValueError, match="one wind direction per wind speed"):
        SeaStates(200.0, 64, [6.0, 7.0], [0.0], seed=0)
    with pytest.raises(ValueError, match="wind speeds"):
        Ocean(200.0, 64, -1.0, 0.0)
    with pytest.raises(ValueError, match="Tessendorf A only"):
        Ocean(200.0, 64, 6.0, 0.0, spectrum="jonswap", amplitude=1.0)
    ocean = Ocean(200.0, 64, 6.0, 0.0)
    with pytest.raises(ValueError, match=r"shape \(P, 2\)"):
        ocean.heights(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="sea must be"):
        ocean.significant_wave_height(1)


def test_default_toml_equals_dataclass_defaults():
    assert OceanConfig.load(DEFAULT_CONFIG_PATH) == OceanConfig()
