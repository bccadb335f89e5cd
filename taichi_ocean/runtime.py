"""The one place where the Taichi backend is chosen and initialised.

Every module that needs Taichi imports it from here (``from taichi_ocean.runtime import ti``) so
that ``TI_SKIP_VERSION_CHECK`` is set before the first ``import taichi`` and so that the arch is
resolved by a single policy:

* ``auto``: CUDA, then Vulkan, then CPU. Never ``ti.gpu``, which probes OpenGL and can segfault on a
  machine without a GPU (Taichi 1.7.4: ``ti.init(arch=ti.gpu)`` exits with SIGSEGV there).
* ``cuda`` / ``vulkan``: that backend or a :class:`ArchUnavailableError`; never a silent fallback.
* ``cpu``: the host, with ``threads`` worker threads (default: every core).

The choice can also come from the ``AP_ARCH`` environment variable (the CLI's ``--arch`` default).
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
# Taichi treats a redirected stdout as a notebook and wraps every kernel call in a print otherwise.
os.environ.setdefault("TI_ENABLE_PYBUF", "0")

# Taichi prints its banners to stdout; stdout belongs to the commands' reports (``--json``).
with contextlib.redirect_stdout(sys.stderr):
    import taichi as ti  # noqa: E402  (must follow the environment variables above)

ARCH_CHOICES: tuple[str, ...] = ("auto", "cpu", "cuda", "vulkan")
"""Valid values of ``--arch`` / ``AP_ARCH``."""


class ArchUnavailableError(RuntimeError):
    """The requested Taichi backend does not exist on this machine."""


@dataclass(frozen=True)
class RuntimeInfo:
    """What :func:`init` settled on."""

    arch: str
    """The backend actually running: ``cpu``, ``cuda`` or ``vulkan``."""
    requested: str
    """What the caller asked for (may be ``auto``)."""
    threads: int
    """CPU worker threads (meaningful for ``cpu``)."""


_current: RuntimeInfo | None = None


def _arch_name(arch: object) -> str:
    name = getattr(arch, "name", str(arch))
    return {"x64": "cpu", "arm64": "cpu"}.get(name, name)


def _try_init(arch: object, threads: int, debug: bool) -> str:
    """Initialise Taichi on ``arch`` and return the backend it really runs on."""
    with contextlib.redirect_stdout(sys.stderr):
        ti.reset()
        ti.init(
            arch=arch,
            cpu_max_num_threads=threads,
            # Taichi's CPU backend otherwise cuts every parallel loop into chunks of at least 512
            # iterations (its make_cpu_multithreading_loop pass, and the adaptive block size):
            # a loop over fewer boats than 512 per thread ran on one core, 480 training boats
            # included. Without them a loop is cut into tasks of default_cpu_block_dim (32).
            cpu_block_dim_adaptive=False,
            make_cpu_multithreading_loop=False,
            default_fp=ti.f32,
            debug=debug,
            offline_cache=True,
            log_level=ti.ERROR,
        )
    return _arch_name(ti.lang.impl.current_cfg().arch)


def init(arch: str | None = None, threads: int | None = None, debug: bool = False) -> RuntimeInfo:
    """Initialise Taichi once for the process and return what was chosen.

    Args:
        arch: one of :data:`ARCH_CHOICES`; ``None`` reads ``AP_ARCH`` (default ``auto``).
        threads: CPU threads; ``None`` means every core.
        debug: Taichi's bounds-checking debug mode (slow; for tests of kernels).

    Calling it again with the same request is free; with a different request it re-initialises
    Taichi, which discards every field allocated so far.
    """
    global _current
    requested = (arch or os.environ.get("AP_ARCH") or "auto").lower()
    if requested not in ARCH_CHOICES:
        raise ValueError(f"unknown arch {requested!r}; valid options: {', '.join(ARCH_CHOICES)}")
    n_threads = int(threads) if threads else (os.cpu_count() or 1)
    if n_threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    if _current is not None and _current.requested == requested and _current.threads == n_threads:
        return _current

    if requested == "auto":
        got = "cpu"
        for candidate in (ti.cuda, ti.vulkan):
            got = _try_init(candidate, n_threads, debug)
            if got != "cpu":
                break
    elif requested == "cpu":
        got = _try_init(ti.cpu, n_threads, debug)
    else:
        got = _try_init(getattr(ti, requested), n_threads, debug)
        if got != requested:
            ti.reset()
            _current = None
            raise ArchUnavailableError(
                f"--arch {requested} was requested but no {requested.upper()} device is usable on "
                f"this machine (Taichi fell back to {got}); use --arch cpu or --arch auto"
            )
    _current = RuntimeInfo(arch=got, requested=requested, threads=n_threads)
    return _current


def ensure_init() -> RuntimeInfo:
    """Initialise on the default policy if nobody has yet (library use without the CLI)."""
    return _current if _current is not None else init()


def current() -> RuntimeInfo | None:
    """The settled runtime, or ``None`` before :func:`init`."""
    return _current


def torch_device() -> str:
    """The torch device that shares memory with the Taichi backend (``cuda`` or ``cpu``)."""
    info = ensure_init()
    return "cuda" if info.arch == "cuda" else "cpu"
