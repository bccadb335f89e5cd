"""Counter-based random numbers for Taichi kernels: a pure function of (seed, stream, counter, lane).

A stateless hash instead of Taichi's ``ti.random`` makes every draw reproducible regardless of the
backend, the thread count or the order in which boats are processed, and lets one parallel
iteration per boat draw its own numbers without shared state. Use ``stream`` for the boat index
and ``counter`` for that boat's step (or reset) count; ``lane`` separates draws within one call.

The mixing function is Chris Wellons' "lowbias32" integer hash (public domain), a bijection on
32-bit words; keys are chained through it one word at a time. :func:`uniform_np` is the same draw
in NumPy (broadcast over arrays of keys), for draws made on the host: certify's plan.
"""

import numpy as np

from taichi_ocean.runtime import ti

_M1 = 0x7FEB352D
_M2 = 0x846CA68B
_TWO_PI = 6.283185307179586
_INV_2_24 = 1.0 / 16777216.0  # 2^-24: the float32 grid the uniforms are drawn on


@ti.func
def hash_u32(x):
    """lowbias32 hash of a 32-bit word (returned as ti.u32)."""
    h = ti.cast(x, ti.u32)
    h ^= h >> ti.u32(16)
    h *= ti.u32(_M1)
    h ^= h >> ti.u32(15)
    h *= ti.u32(_M2)
    h ^= h >> ti.u32(16)
    return h


@ti.func
def key(seed, stream, counter, lane):
    """Mix (seed, stream, counter, lane) into one 32-bit word."""
    h = hash_u32(ti.cast(seed, ti.u32))
    h = hash_u32(h ^ ti.cast(stream, ti.u32))
    h = hash_u32(h ^ ti.cast(counter, ti.u32))
    return hash_u32(h ^ ti.cast(lane, ti.u32))


@ti.func
def uniform(seed, stream, counter, lane) -> ti.f32:
    """Uniform draw in the open interval (0, 1), on a 2^-24 grid offset by half a step."""
    bits = key(seed, stream, counter, lane) >> ti.u32(8)
    return (ti.cast(bits, ti.f32) + 0.5) * _INV_2_24


@ti.func
def normal(seed, stream, counter, lane) -> ti.f32:
    """Standard normal draw (Box-Muller on the uniforms of lanes 2*lane and 2*lane + 1)."""
    u1 = uniform(seed, stream, counter, 2 * lane)
    u2 = uniform(seed, stream, counter, 2 * lane + 1)
    return ti.sqrt(-2.0 * ti.log(u1)) * ti.cos(_TWO_PI * u2)


def _hash_np(x: np.ndarray) -> np.ndarray:
    """:func:`hash_u32` on uint32 arrays (wrapping arithmetic)."""
    h = x.astype(np.uint32)
    h ^= h >> np.uint32(16)
    h *= np.uint32(_M1)
    h ^= h >> np.uint32(15)
    h *= np.uint32(_M2)
    h ^= h >> np.uint32(16)
    return h


def uniform_np(seed, stream, counter, lane) -> np.ndarray:
    """:func:`uniform` on the host: float32 uniforms in (0, 1) keyed by (seed, stream, counter,
    lane), integers taken modulo 2^32 and broadcast against each other."""
    words = [np.asarray(v, dtype=np.int64) & 0xFFFFFFFF for v in (seed, stream, counter, lane)]
    seed_w, stream_w, counter_w, lane_w = np.broadcast_arrays(*words)
    with np.errstate(over="ignore"):
        h = _hash_np(seed_w.astype(np.uint32))
        for word in (stream_w, counter_w, lane_w):
            h = _hash_np(h ^ word.astype(np.uint32))
    bits = h >> np.uint32(8)
    return ((bits.astype(np.float32) + np.float32(0.5)) * np.float32(_INV_2_24)).astype(np.float32)
