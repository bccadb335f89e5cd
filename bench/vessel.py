"""`ap bench vessel`: throughput of the parallel vessel simulator, and the NumPy reference in the same run.

For each boat count B, one :class:`vessel.sim.VesselSim` of the Test boat runs on one shared FFT sea
state (``SeaStates``, G = 1, re-evaluated once per ``step()`` call as the simulator does) with wind
and the drives at a fixed throttle. A ``step()`` call is ``SimConfig.substeps`` physics steps in one
fused kernel; the figures count physics steps:

* boat-steps/s = B x substeps / (median wall time of one ``step()``, ocean update included),
* triangle evaluations/s = boat-steps/s x hull triangles (every triangle's loads are evaluated each
  step: its air or water load, whether it was classified one by one or found in a dry or wet run),
* process CPU time per ``step()`` (all threads), to read wall times taken on a busy machine,
* kernel launches per ``step()``, counted by wrapping Taichi's kernel entry point while stepping
  (the simulator's own and the ocean's, including the FFT's),
* memory: the simulator's per-boat device allocations (state tensors, hull scratch, wind state) and
  the process's peak resident set after the run.

The NumPy reference (:mod:`vessel.reference`, float64, vectorised over boats and triangles) runs one
physics step of ``numpy_boats`` boats on calm water with wind; the Taichi step of the same boats on
calm water is timed beside it, and the ratio is numpy / Taichi per physics step.
"""

import contextlib
import dataclasses
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from bench.ocean import median_ms
from taichi_ocean import runtime
from taichi_ocean.config import load_toml


@dataclass(frozen=True)
class VesselBenchConfig:
    """What `ap bench vessel` measures; a TOML file can override any field."""

    boats: tuple[int, ...] = (1, 64, 1024, 4096)
    """Boat counts B to time (count)."""
    calls: int = 3
    """``step()`` calls per timed sample (count)."""
    repeats: int = 5
    """Timed samples per median (count)."""
    numpy_boats: int = 64
    """Boats of the NumPy reference comparison (count)."""
    numpy_repeats: int = 3
    """Timed NumPy reference steps per median (count)."""
    throttle: float = 0.7
    """Commanded rpm as a fraction of max rpm, drives straight (-)."""
    ocean_size_m: float = 200.0
    """Side of the shared sea-state tile (m)."""
    ocean_n: int = 256
    """Ocean grid points per side (count)."""
    wind_speed_ms: float = 10.0
    """Wind of the sea state (m/s at 19.5 m): Hs ~ 2.1 m."""
    seed: int = 0
    """Seed of the ocean phases, boat offsets and wind."""

    def __post_init__(self) -> None:
        if not self.boats or min(self.boats) < 1:
            raise ValueError(f"boats: need at least one count >= 1, got {self.boats}")
        for name in ("calls", "repeats", "numpy_boats", "numpy_repeats"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.throttle <= 1.0:
            raise ValueError(f"throttle must lie in [0, 1], got {self.throttle}")


def load_config(path: str | Path | None = None) -> VesselBenchConfig:
    """Defaults, or a TOML file overriding some fields."""
    return VesselBenchConfig() if path is None else load_toml(VesselBenchConfig, path)


@dataclass(frozen=True)
class VesselTiming:
    """One boat count."""

    boats: int
    step_ms: float
    """Median wall time of one ``step()`` call, ocean update included (ms)."""
    cpu_ms: float
    """Process CPU time (all threads) per ``step()`` call, mean over the timed calls (ms): on a
    shared machine wall time overstates the cost; on an idle one wall ~ cpu / threads."""
    substeps: int
    """Physics steps per call."""
    boat_steps_per_s: float
    triangles_per_s: float
    """Triangle evaluations per second."""
    launches_per_step: float
    """Kernel launches per ``step()`` call (all of them: simulator and ocean)."""
    launches_per_physics_step: float
    bytes_per_boat: int
    """Device memory the simulator allocates per boat (B)."""


@dataclass(frozen=True)
class VesselBenchReport:
    """Everything `ap bench vessel` measured."""

    arch: str
    triangles: int
    """Triangles of the hull mesh."""
    dt_s: float
    substeps: int
    ocean: str
    timings: list[VesselTiming] = field(default_factory=list)
    numpy_boats: int = 0
    numpy_ms_per_physics_step: float = 0.0
    taichi_calm_ms_per_physics_step: float = 0.0
    numpy_over_taichi: float = 0.0
    peak_rss_bytes: int = 0

    def to_dict(self) -> dict:
        """Plain data for JSON."""
        return dataclasses.asdict(self)


@contextlib.contextmanager
def count_launches():
    """Count every Taichi kernel launch (compiled-kernel calls) while the block runs; yields a list
    whose single element is the running count."""
    from taichi.lang import kernel_impl

    counter = [0]
    original = kernel_impl.Kernel.__call__

    def counted(self, *args, **kwargs):
        counter[0] += 1
        return original(self, *args, **kwargs)

    kernel_impl.Kernel.__call__ = counted
    try:
        yield counter
    finally:
        kernel_impl.Kernel.__call__ = original


def _throttle(sim, fraction: float) -> None:
    sim.commands[..., 0] = torch.tensor(
        [fraction * d.max_rpm for d in sim.boat.drives], device=sim.device
    )
    sim.commands[..., 1] = 0.0


def bench_boats(num_boats: int, config: VesselBenchConfig, water) -> VesselTiming:
    """Time ``step()`` of ``num_boats`` Test boats on ``water``."""
    from taichi_ocean.runtime import ti
    from vessel.sim import VesselSim

    sim = VesselSim(num_boats, water=water, seed=config.seed)
    _throttle(sim, config.throttle)
    sim.step()  # compile
    ti.sync()

    def calls():
        for _ in range(config.calls):
            sim.step()

    with count_launches() as launches:
        calls()
        ti.sync()
    cpu = time.process_time()
    step_ms = median_ms(calls, config.repeats, ti.sync) / config.calls
    cpu_ms = 1e3 * (time.process_time() - cpu) / (config.calls * config.repeats)
    sub = sim.config.substeps
    boat_steps = num_boats * sub / (step_ms * 1e-3)
    per_call = launches[0] / config.calls
    return VesselTiming(
        num_boats,
        step_ms,
        cpu_ms,
        sub,
        boat_steps,
        boat_steps * sim.hull.num_faces,
        per_call,
        per_call / sub,
        sim.bytes_per_boat,
    )


def bench_numpy(config: VesselBenchConfig) -> tuple[float, float]:
    """(NumPy reference ms, Taichi ms) per physics step of ``numpy_boats`` boats on calm water."""
    from taichi_ocean.runtime import ti
    from vessel import reference
    from vessel.sim import VesselSim

    sim = VesselSim(config.numpy_boats, seed=config.seed)
    _throttle(sim, config.throttle)
    sim.step()
    ti.sync()
    taichi_ms = median_ms(sim.step, config.repeats, ti.sync) / sim.config.substeps
    ref = reference.reference_from_sim(sim)
    state = reference.state_from_sim(sim)
    cmd = sim.commands.cpu().numpy().astype(np.float64)
    cap = sim.capability.cpu().numpy().astype(np.float64)
    wind = (sim.wind.speed_ms(), sim.wind.direction_rad())
    numpy_ms = median_ms(
        lambda: reference.reference_step(ref, state, cmd, cap, wind=wind),
        config.numpy_repeats,
        lambda: None,
    )
    return numpy_ms, taichi_ms


def run(config: VesselBenchConfig) -> VesselBenchReport:
    """Measure every boat count and the NumPy comparison."""
    info = runtime.ensure_init()
    from taichi_ocean.ocean import SeaStates
    from vessel.sim_config import load_sim_config

    sim_cfg = load_sim_config()
    water = SeaStates(
        config.ocean_size_m, config.ocean_n, [config.wind_speed_ms], [0.0], seed=config.seed
    )
    timings = [bench_boats(b, config, water) for b in config.boats]
    numpy_ms, taichi_ms = bench_numpy(config)
    from vessel.hull import default_hull

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rss_bytes = rss if sys.platform == "darwin" else rss * 1024
    return VesselBenchReport(
        arch=info.arch,
        triangles=len(default_hull().faces),
        dt_s=sim_cfg.dt_s,
        substeps=sim_cfg.substeps,
        ocean=f"1 shared sea state, {config.ocean_n}^2 over {config.ocean_size_m:g} m, "
        f"U = {config.wind_speed_ms:g} m/s, updated once per step() call",
        timings=timings,
        numpy_boats=config.numpy_boats,
        numpy_ms_per_physics_step=numpy_ms,
        taichi_calm_ms_per_physics_step=taichi_ms,
        numpy_over_taichi=numpy_ms / taichi_ms,
        peak_rss_bytes=int(rss_bytes),
    )


def format_report(report: VesselBenchReport) -> str:
    """A readable table."""
    lines = [
        f"ap bench vessel ({report.arch}): Test boat, {report.triangles} triangles, "
        f"dt = {report.dt_s:g} s, {report.substeps} physics steps per step() call",
        f"ocean: {report.ocean}",
        "",
        f"{'boats':>6} {'ms/step()':>10} {'cpu ms':>8} {'boat-steps/s':>13} {'M tri/s':>8} "
        f"{'launches/step()':>16} {'/physics step':>14} {'bytes/boat':>11}",
    ]
    for t in report.timings:
        lines.append(
            f"{t.boats:>6} {t.step_ms:>10.2f} {t.cpu_ms:>8.2f} {t.boat_steps_per_s:>13.0f} "
            f"{t.triangles_per_s / 1e6:>8.1f} {t.launches_per_step:>16.1f} "
            f"{t.launches_per_physics_step:>14.2f} {t.bytes_per_boat:>11d}"
        )
    lines += [
        "",
        f"NumPy float64 reference, {report.numpy_boats} boats, calm water, one physics "
        f"step: {report.numpy_ms_per_physics_step:.1f} ms vs Taichi "
        f"{report.taichi_calm_ms_per_physics_step:.3f} ms: "
        f"Taichi {report.numpy_over_taichi:.0f}x faster",
        f"peak resident memory of this process: {report.peak_rss_bytes / 2**20:.0f} MiB",
    ]
    return "\n".join(lines)
