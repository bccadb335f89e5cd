"""The counter-based hash RNG: bit-exact against a NumPy lowbias32, and its distributions."""

import numpy as np
import pytest
from scipy import stats

from taichi_ocean import runtime
from taichi_ocean.runtime import ti
from vessel import rng

N = 1 << 16


def _lowbias32(x: np.ndarray) -> np.ndarray:
    """Chris Wellons' lowbias32, written from its published definition."""
    x = x.astype(np.uint32)
    x ^= x >> np.uint32(16)
    x *= np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x846CA68B)
    x ^= x >> np.uint32(16)
    return x


@pytest.fixture(scope="module")
def draws():
    runtime.ensure_init()
    hashes = ti.ndarray(ti.u32, N)
    keys = ti.ndarray(ti.u32, N)
    uniforms = ti.ndarray(ti.f32, N)
    normals = ti.ndarray(ti.f32, N)

    @ti.kernel
    def fill(
        seed: ti.i32,
        h: ti.types.ndarray(),
        k: ti.types.ndarray(),
        u: ti.types.ndarray(),
        z: ti.types.ndarray(),
    ):
        for i in range(N):
            h[i] = rng.hash_u32(ti.cast(i, ti.u32) * ti.u32(2654435761))  # use all 32 input bits
            k[i] = rng.key(seed, i % 97, i // 97, 3)
            u[i] = rng.uniform(seed, i, 7, 0)
            z[i] = rng.normal(seed, i, 7, 1)

    seed = -123456789  # a seed whose bit pattern is above 2^31
    fill(seed, hashes, keys, uniforms, normals)
    return seed, hashes.to_numpy(), keys.to_numpy(), uniforms.to_numpy(), normals.to_numpy()


def test_hash_and_key_are_bit_exact_lowbias32(draws):
    seed, hashes, keys, _, _ = draws
    i = np.arange(N, dtype=np.uint64)
    np.testing.assert_array_equal(hashes, _lowbias32((i * 2654435761) & 0xFFFFFFFF))
    h = _lowbias32(np.full(N, seed & 0xFFFFFFFF, dtype=np.uint64))
    h = _lowbias32(h ^ (i % 97).astype(np.uint32))
    h = _lowbias32(h ^ (i // 97).astype(np.uint32))
    np.testing.assert_array_equal(keys, _lowbias32(h ^ np.uint32(3)))


def test_uniforms_are_uniform_on_the_open_interval(draws):
    _, _, _, u, _ = draws
    assert u.min() > 0.0 and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3


def test_normals_are_standard_normal(draws):
    _, _, _, _, z = draws
    assert abs(z.mean()) < 4 / np.sqrt(N) * 1.5
    assert z.std() == pytest.approx(1.0, abs=0.02)
    assert stats.kstest(z, "norm").pvalue > 1e-3


def test_the_numpy_uniform_is_the_kernels_bit_for_bit(draws):
    """``uniform_np`` (certify's plan draws on the host) against the kernels' ``uniform``."""
    seed, _, _, u, _ = draws
    np.testing.assert_array_equal(rng.uniform_np(seed, np.arange(N), 7, 0), u)
    # Keys are taken modulo 2^32 like the kernels' casts: -1 and 2^32 - 1 are one stream.
    np.testing.assert_array_equal(
        rng.uniform_np(seed, -1, np.arange(8), 2), rng.uniform_np(seed, 2**32 - 1, np.arange(8), 2)
    )
