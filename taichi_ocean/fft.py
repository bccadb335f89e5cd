"""Batched radix-2 FFT of square complex grids as Taichi kernels (thesis sec. 2.4.8, Fig. 2.8).

The transform is the in-place decimation-in-time algorithm of Fig. 2.8: the input of each 1D line is
put in bit-reversed order, then ``log2 n`` butterfly stages combine pairs. Two consecutive radix-2
stages are fused into one radix-4 pass (a leading radix-2 stage when ``log2 n`` is odd), so each
element is loaded and stored ``ceil(log2 n / 2)`` times per line instead of ``log2 n`` times.

One kernel launch transforms every line of one axis: a parallel iteration owns a chunk of adjacent
lines of one grid and runs all stages serially over it. For axis 1 (columns) the chunk is a band of
adjacent columns, so the innermost loop walks contiguous memory; for axis 2 (rows) the band is a
stack of rows that stays in L1. A 2D transform is therefore two launches and no host copies.

Sign conventions follow numpy.fft: forward ``X_k = sum_j x_j e^{-2 pi i jk/n}``, inverse with
``e^{+2 pi i jk/n}`` (the thesis's W_N of eq. 2.33) and, when normalised, divided by the number of
points transformed.
"""

from collections import OrderedDict

import numpy as np

from taichi_ocean import runtime
from taichi_ocean.runtime import ti

LINE_CHUNK = 16
"""Adjacent lines per parallel iteration on the CPU: 16 complex64 = 128 bytes, two cache lines, of
contiguous memory per column-pass load, and a band that stays in L1 for n <= 256."""

GPU_LINE_CHUNK = 1
"""On CUDA/Vulkan one line per thread: neighbouring threads then read neighbouring columns
(coalesced) and there are ``batch * n`` threads instead of ``batch * n / 16``."""

_FFT2_CACHE_SIZE = 4
"""How many FFT2 plans :func:`fft2` keeps allocated between calls (each holds one grid batch)."""


def _is_power_of_two(n: int) -> bool:
    return n >= 1 and (n & (n - 1)) == 0


def _bit_reverse_table(n: int) -> np.ndarray:
    """rev[j] = j with its log2(n) bits reversed (the input order of Fig. 2.8)."""
    bits = n.bit_length() - 1
    idx = np.arange(n)
    rev = np.zeros(n, dtype=np.int64)
    for b in range(bits):
        rev |= ((idx >> b) & 1) << (bits - 1 - b)
    return rev


@ti.func
def _cmul(a, b):
    """Complex product of two (re, im) vectors."""
    return ti.Vector([a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x])


@ti.data_oriented
class FFT2:
    """In-place batched 2D FFT of ``batch`` complex grids of ``n`` x ``n`` points (n a power of two).

    ``data`` is a ``ti.Vector.field(2, ti.f32, shape=(batch, n, n))`` of (re, im): fill it from
    kernels or ``from_numpy``, call :meth:`execute`, read the result back from ``data``.

    Args:
        batch: number of grids (>= 1).
        n: points per side, a power of two >= 2.
        chunk: adjacent lines per parallel iteration; ``None`` picks :data:`LINE_CHUNK` on the CPU
            and :data:`GPU_LINE_CHUNK` on CUDA/Vulkan. Must be a power of two.
    """

    def __init__(self, batch: int, n: int, chunk: int | None = None):
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ValueError(f"FFT2 batch must be an integer >= 1, got {batch!r}")
        if (
            isinstance(n, bool)
            or not isinstance(n, (int, np.integer))
            or n < 2
            or not _is_power_of_two(int(n))
        ):
            raise ValueError(f"FFT2 grid size n must be a power of two >= 2, got {n!r}")
        info = runtime.ensure_init()
        if chunk is None:
            chunk = LINE_CHUNK if info.arch == "cpu" else GPU_LINE_CHUNK
        if (
            isinstance(chunk, bool)
            or not isinstance(chunk, (int, np.integer))
            or not _is_power_of_two(int(chunk))
        ):
            raise ValueError(f"FFT2 chunk must be a power of two >= 1, got {chunk!r}")
        self.batch = int(batch)
        self.n = int(n)
        self._log2n = self.n.bit_length() - 1
        self._chunk = min(int(chunk), self.n)

        builder = ti.FieldsBuilder()
        self.data = ti.Vector.field(2, ti.f32)
        builder.dense(ti.ijk, (self.batch, self.n, self.n)).place(self.data)
        self._twiddle = ti.Vector.field(2, ti.f32)
        builder.dense(ti.i, self.n // 2).place(self._twiddle)
        self._bitrev = ti.field(ti.i32)
        builder.dense(ti.i, self.n).place(self._bitrev)
        self._tree = builder.finalize()

        # Twiddles e^{-2 pi i k/n}, k < n/2, evaluated in float64 and rounded once to float32.
        w = np.exp(-2j * np.pi * np.arange(self.n // 2) / self.n)
        self._twiddle.from_numpy(np.stack([w.real, w.imag], axis=-1).astype(np.float32))
        self._bitrev.from_numpy(_bit_reverse_table(self.n).astype(np.int32))

    @ti.func
    def _get(self, axis: ti.template(), b, line, pos):
        """Element ``pos`` of 1D line ``line`` of grid ``b`` along ``axis`` (1: columns, 2: rows)."""
        value = ti.Vector([0.0, 0.0])
        if ti.static(axis == 2):
            value = self.data[b, line, pos]
        else:
            value = self.data[b, pos, line]
        return value

    @ti.func
    def _put(self, axis: ti.template(), b, line, pos, value):
        if ti.static(axis == 2):
            self.data[b, line, pos] = value
        else:
            self.data[b, pos, line] = value

    @ti.kernel
    def _transform(self, axis: ti.template(), conj: ti.f32, scale: ti.f32):
        """All stages of every line along ``axis``; ``conj`` = +1 forward, -1 inverse (conjugate
        twiddles); the last stage multiplies its outputs by ``scale``."""
        n = ti.static(self.n)
        m = ti.static(self._log2n)
        lines = ti.static(self._chunk)
        for b, chunk in ti.ndrange(self.batch, n // lines):
            l0 = chunk * lines
            # Bit-reversed input order (Fig. 2.8): swap each pair once.
            for i in range(n):
                r = self._bitrev[i]
                if i < r:
                    for j in range(lines):
                        t = self._get(axis, b, l0 + j, i)
                        self._put(axis, b, l0 + j, i, self._get(axis, b, l0 + j, r))
                        self._put(axis, b, l0 + j, r, t)
            # Odd log2 n: a first radix-2 stage, whose twiddles are all W^0 = 1.
            if ti.static(m % 2 == 1):
                for g in range(n // 2):
                    for j in range(lines):
                        u = self._get(axis, b, l0 + j, 2 * g)
                        v = self._get(axis, b, l0 + j, 2 * g + 1)
                        if ti.static(m == 1):
                            u *= scale
                            v *= scale
                        self._put(axis, b, l0 + j, 2 * g, u + v)
                        self._put(axis, b, l0 + j, 2 * g + 1, u - v)
            # Radix-4 passes: radix-2 stages s (span h) and s+1 (span 2h) of Fig. 2.8 at once.
            for q in ti.static(range(m // 2)):
                s = ti.static(m % 2 + 2 * q)
                h = ti.static(1 << s)
                for g in range(n // (4 * h)):
                    for p in range(h):
                        a = g * 4 * h + p
                        w1 = self._twiddle[p * (n // (2 * h))]  # W_{2h}^p, stage s
                        w2 = self._twiddle[p * (n // (4 * h))]  # W_{4h}^p, stage s+1
                        w1.y *= conj
                        w2.y *= conj
                        for j in range(lines):
                            x0 = self._get(axis, b, l0 + j, a)
                            x1 = self._get(axis, b, l0 + j, a + h)
                            x2 = self._get(axis, b, l0 + j, a + 2 * h)
                            x3 = self._get(axis, b, l0 + j, a + 3 * h)
                            if ti.static(h > 1):  # for h = 1 both twiddles are 1
                                x1 = _cmul(x1, w1)
                                x3 = _cmul(x3, w1)
                            t0 = x0 + x1
                            t1 = x0 - x1
                            t2 = x2 + x3
                            t3 = x2 - x3
                            if ti.static(h > 1):
                                t2 = _cmul(t2, w2)
                                t3 = _cmul(t3, w2)
                            # W_{4h}^{p+h} = W_{4h}^p * W_4: times -i forward, +i inverse.
                            t3 = ti.Vector([conj * t3.y, -conj * t3.x])
                            y0 = t0 + t2
                            y1 = t1 + t3
                            y2 = t0 - t2
                            y3 = t1 - t3
                            if ti.static(s + 2 == m):
                                y0 *= scale
                                y1 *= scale
                                y2 *= scale
                                y3 *= scale
                            self._put(axis, b, l0 + j, a, y0)
                            self._put(axis, b, l0 + j, a + h, y1)
                            self._put(axis, b, l0 + j, a + 2 * h, y2)
                            self._put(axis, b, l0 + j, a + 3 * h, y3)

    def execute(self, inverse: bool = False, normalize: bool = True) -> None:
        """Transform ``data`` in place over its last two axes (rows, then columns).

        Forward sums ``x e^{-i...}`` unscaled; inverse sums ``X e^{+i...}`` and divides by n² only if
        ``normalize`` (the ocean passes ``normalize=False``). Asynchronous like any Taichi kernel.
        """
        conj = -1.0 if inverse else 1.0
        scale = 1.0 / (self.n * self.n) if (inverse and normalize) else 1.0
        self._transform(2, conj, 1.0)
        self._transform(1, conj, scale)

    def execute_axis(self, axis: int, inverse: bool = False, normalize: bool = True) -> None:
        """1D transform in place along ``axis`` of ``data``: 1 (down columns) or 2 (along rows).

        The inverse is divided by n when ``normalize``.
        """
        if axis not in (1, 2) or isinstance(axis, bool):
            raise ValueError(
                f"FFT2.execute_axis: axis must be 1 or 2 of data shape "
                f"{self.data.shape}, got {axis!r}"
            )
        conj = -1.0 if inverse else 1.0
        scale = 1.0 / self.n if (inverse and normalize) else 1.0
        self._transform(int(axis), conj, scale)

    def destroy(self) -> None:
        """Free the Taichi fields of this plan; it must not be used afterwards."""
        self._tree.destroy()


_plans: OrderedDict[tuple[int, int], FFT2] = OrderedDict()
_plans_runtime: runtime.RuntimeInfo | None = None


def _plan(batch: int, n: int) -> FFT2:
    """A cached FFT2 for this shape; the cache is dropped when Taichi was re-initialised."""
    global _plans_runtime
    info = runtime.ensure_init()
    if info is not _plans_runtime:  # runtime.init re-ran ti.init: the old fields are gone
        _plans.clear()
        _plans_runtime = info
    key = (batch, n)
    if key in _plans:
        _plans.move_to_end(key)
        return _plans[key]
    while len(_plans) >= _FFT2_CACHE_SIZE:
        _plans.popitem(last=False)[1].destroy()
    _plans[key] = plan = FFT2(batch, n)
    return plan


def fft2(x: np.ndarray, inverse: bool = False) -> np.ndarray:
    """2D FFT over the last two axes of a square power-of-two grid or batch of grids, on Taichi.

    Equals ``numpy.fft.fft2(x)`` (forward, unscaled) or ``numpy.fft.ifft2(x)`` (inverse, divided by
    N²) to float32 precision (relative error ~1e-7).

    Args:
        x: numeric array of shape (N, N) or (B, N, N) with N a power of two; real input is promoted.
        inverse: inverse transform instead of forward.

    Returns:
        complex64 array of the shape of ``x``.

    Raises:
        ValueError: naming the shape for a non-numeric, wrong-rank, non-square or non-power-of-two
            input.
    """
    arr = np.asarray(x)
    if arr.dtype.kind not in "biufc":
        raise ValueError(f"fft2: input of shape {arr.shape} has non-numeric dtype {arr.dtype}")
    if arr.ndim not in (2, 3):
        raise ValueError(
            f"fft2: expected shape (N, N) or (B, N, N), got {arr.shape} (rank {arr.ndim})"
        )
    if arr.shape[-1] != arr.shape[-2]:
        raise ValueError(f"fft2: grids must be square, got shape {arr.shape}")
    n = arr.shape[-1]
    if not _is_power_of_two(n):
        raise ValueError(f"fft2: grid side must be a power of two, got shape {arr.shape}")
    grids = np.ascontiguousarray(arr.reshape((-1, n, n)), dtype=np.complex64)
    if grids.shape[0] == 0 or n == 1:  # nothing to combine: the 1-point DFT is the identity
        return grids.reshape(arr.shape).copy()
    plan = _plan(grids.shape[0], n)
    plan.data.from_numpy(grids.view(np.float32).reshape(grids.shape + (2,)))
    plan.execute(inverse=inverse, normalize=True)
    out = np.ascontiguousarray(plan.data.to_numpy()).view(np.complex64)[..., 0]
    return out.reshape(arr.shape)
