"""taichi_ocean.fft against numpy.fft and analytic transforms.

Error metric throughout: max-abs error divided by the max-abs of the reference (numpy, complex128).
"""

import re

import numpy as np
import pytest

import taichi_ocean
from taichi_ocean.fft import FFT2, fft2

REL_TOL = 1e-5
"""Spec bound on the relative error of the float32 transform."""


def _random_complex(shape: tuple[int, ...], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _rel_err(got: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(got - ref).max() / np.abs(ref).max())


def _load(plan: FFT2, x: np.ndarray) -> None:
    plan.data.from_numpy(np.stack([x.real, x.imag], axis=-1).astype(np.float32))


def _read(plan: FFT2) -> np.ndarray:
    y = plan.data.to_numpy().astype(np.float64)
    return y[..., 0] + 1j * y[..., 1]


@pytest.mark.parametrize(
    "shape", [(8, 8), (2, 16, 16), (3, 32, 32), (4, 64, 64), (2, 128, 128), (256, 256)]
)
@pytest.mark.parametrize("inverse", [False, True])
def test_fft2_matches_numpy(shape, inverse):
    x = _random_complex(shape, seed=sum(shape) + inverse)
    ref = np.fft.ifft2(x) if inverse else np.fft.fft2(x)
    got = fft2(x, inverse=inverse)
    assert got.shape == shape
    assert got.dtype == np.complex64
    assert _rel_err(got, ref) <= REL_TOL


def test_fft2_of_plane_wave_is_a_delta():
    # x[i, j] = exp(2 pi i (a i + b j) / N): the forward DFT is N² at (a, b) and zero elsewhere.
    n, a, b = 32, 5, 27
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = np.exp(2j * np.pi * (a * i + b * j) / n)
    ref = np.zeros((n, n), dtype=complex)
    ref[a, b] = n * n
    assert _rel_err(fft2(x), ref) <= REL_TOL


def test_fft2_promotes_real_input_and_round_trips():
    x = np.random.default_rng(7).standard_normal((3, 16, 16))
    spectrum = fft2(x)
    assert _rel_err(spectrum, np.fft.fft2(x)) <= REL_TOL
    assert _rel_err(fft2(spectrum, inverse=True), x) <= REL_TOL


def test_fft2_is_exported_from_the_package():
    assert taichi_ocean.fft2 is fft2
    assert taichi_ocean.FFT2 is FFT2


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((6, 6)),
        np.zeros((3, 12, 12)),
        np.zeros((8, 16)),
        np.zeros((2, 8, 4)),
        np.zeros(8),
        np.zeros((1, 2, 8, 8)),
        np.full((4, 4), "a"),
        np.empty((4, 4), dtype=object),
    ],
)
def test_fft2_rejects_bad_input_naming_the_shape(bad):
    with pytest.raises(ValueError, match=re.escape(str(bad.shape))):
        fft2(bad)


@pytest.mark.parametrize("axis", [1, 2])
@pytest.mark.parametrize("inverse", [False, True])
@pytest.mark.parametrize("chunk", [1, None])
def test_execute_axis_matches_numpy_1d(axis, inverse, chunk):
    x = _random_complex((3, 64, 64), seed=10 * axis + inverse)
    plan = FFT2(3, 64, chunk=chunk)
    _load(plan, x)
    plan.execute_axis(axis, inverse=inverse)
    ref = np.fft.ifft(x, axis=axis) if inverse else np.fft.fft(x, axis=axis)
    assert _rel_err(_read(plan), ref) <= REL_TOL


def test_execute_unnormalised_inverse_is_n2_times_ifft2():
    n = 32
    x = _random_complex((2, n, n), seed=3)
    plan = FFT2(2, n)
    _load(plan, x)
    plan.execute(inverse=True, normalize=False)
    assert _rel_err(_read(plan), n * n * np.fft.ifft2(x)) <= REL_TOL


def test_execute_axis_unnormalised_inverse_is_n_times_ifft():
    n = 16
    x = _random_complex((2, n, n), seed=4)
    plan = FFT2(2, n)
    _load(plan, x)
    plan.execute_axis(1, inverse=True, normalize=False)
    assert _rel_err(_read(plan), n * np.fft.ifft(x, axis=1)) <= REL_TOL


@pytest.mark.parametrize("chunk", [1, 4])
def test_execute_with_other_line_chunks(chunk):
    # chunk=1 is the CUDA/Vulkan decomposition; the result must not depend on it.
    x = _random_complex((2, 128, 128), seed=5)
    plan = FFT2(2, 128, chunk=chunk)
    _load(plan, x)
    plan.execute()
    assert _rel_err(_read(plan), np.fft.fft2(x)) <= REL_TOL


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"batch": 0, "n": 8}, "batch"),
        ({"batch": 1, "n": 12}, "power of two"),
        ({"batch": 1, "n": 1}, "power of two"),
        ({"batch": 1, "n": 8, "chunk": 3}, "chunk"),
    ],
)
def test_plan_rejects_bad_sizes(kwargs, word):
    with pytest.raises(ValueError, match=word):
        FFT2(**kwargs)


def test_execute_axis_rejects_axis_zero():
    with pytest.raises(ValueError, match="axis"):
        FFT2(1, 8).execute_axis(0)


@pytest.mark.slow
@pytest.mark.parametrize(
    "shape", [(64, 64, 64), (16, 128, 128), (4, 256, 256), (256, 128, 128), (1024, 64, 64)]
)
def test_fft2_benchmark_sizes_match_numpy(shape):
    # The sizes `ap bench ocean` times, forward and inverse.
    x = _random_complex(shape, seed=11)
    assert _rel_err(fft2(x), np.fft.fft2(x)) <= REL_TOL
    assert _rel_err(fft2(x, inverse=True), np.fft.ifft2(x)) <= REL_TOL
