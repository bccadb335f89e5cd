"""Batched evaluation of a :class:`certify.scenarios.RunPlan` on the parallel simulator.

Every run of a certification (test tracks, capability losses, reliability) goes through one
:class:`autopilot.sim.closed_loop.ClosedLoop` of ``B`` boats. The plan's runs are dealt to ``L``
lanes (:func:`lane_count`: the configured ``batch_size`` rounded down so that the runs fill whole
rounds; run r goes to lane r mod L). A lane is a timeline of its own: its runs follow one another
on one boat slot, each starting at the first host check after the one before it ended, on a sea
whose clock starts at 0 with the lane. A batch simulates up to ``B`` lanes at once (``B = L`` by
default: every lane at once, the tail at most about one run long); with fewer slots it simulates
the lanes in groups, restarting the clock for each group. A shard of a distributed certification
(:mod:`certify.distributed`) is a set of lanes.

The step loop stays on the device: the host looks at the batch only every ``refill_every`` control
steps, to collect the metrics of ended runs, copy the traces of the test runs and start the next run
of each free lane. What a run draws does not depend on where it runs: the plan's draws are made
once from the seed (:func:`certify.scenarios.build_plan`), the wind and gust noise is keyed by
(seed, run index, draw counter). A run's start time in its lane, and so its sea, depend only on
the lane's earlier runs. So a run's metrics are the same whatever
the batch size, the order of the lanes and the process that simulates them, for one arch: the
per-boat kernels never mix boats (docs/certification.md says what holds across archs).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import torch

from autopilot.config import AutopilotConfig, EndConditionConfig, PidConfig, load_autopilot_config
from autopilot.sim.closed_loop import ClosedLoop
from certify.scenarios import KIND_RELIABILITY, KINDS, CertifyConfig, RunPlan
from vessel.config import BoatConfig
from vessel.panelling import simulation_hull
from vessel.sim_config import SimConfig, load_sim_config

if TYPE_CHECKING:
    from vessel.hull import HullMesh

TRACE_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz", "cte", "speed", "waypoints_passed", "u")
"""Columns of a trace before the per-drive (rpm, angle) pairs."""
RUN_METRICS = (
    "time_s",
    "distance_m",
    "speed_mean_ms",
    "cte_mean_m",
    "cte_max_m",
    "waypoints_passed",
    "reason",
)
"""The per-run fields of :class:`RunResults` taken from the closed loop's metrics."""


@dataclass
class Trace:
    """One test run, sampled after every control step (host arrays, SI)."""

    t_s: np.ndarray
    """(T,) time since the start of the run, s."""
    position: np.ndarray
    """(T, 3) CG position, world ENU m."""
    quaternion: np.ndarray
    """(T, 4) attitude (w, x, y, z)."""
    cte: np.ndarray
    """(T,) signed CTE, m (positive to port)."""
    speed: np.ndarray
    """(T,) speed over ground, m/s."""
    waypoints_passed: np.ndarray
    """(T,) int."""
    u: np.ndarray
    """(T,) regulator output, rad."""
    drives: np.ndarray
    """(T, n_drives, 2) actual (rpm, angle rad)."""


@dataclass
class RunResults:
    """Per-run outcome of every run of a plan (host arrays, index = run) and batch statistics."""

    time_s: np.ndarray
    distance_m: np.ndarray
    speed_mean_ms: np.ndarray
    cte_mean_m: np.ndarray
    cte_max_m: np.ndarray
    waypoints_passed: np.ndarray
    reason: np.ndarray
    """(R,) int64 :class:`autopilot.sim.end_conditions.EndReason`."""
    traces: dict[int, Trace]
    """Run index -> trace, for every test run (path driving and capability losses)."""
    sea_hs_m: list[float]
    """Significant wave height of each sea state as realised on the grid, m."""
    notes: list[str]
    """Warnings raised while setting up (e.g. a sea whose grid holds less than its Hs)."""
    hull: HullMesh
    """The hull mesh that was simulated."""
    lanes: int
    """L: the lanes of the plan (:func:`lane_count`), the same for every batch and shard."""
    runs: np.ndarray
    """(K,) sorted indices of the runs simulated here (every run unless given lanes)."""
    batch_size: int
    """Boat slots simulated at once, count."""
    control_steps: int
    """Control steps of the batch (each steps every slot), summed over its lane groups."""
    run_steps: int
    """Control steps summed over the simulated runs (the useful share of batch_size *
    control_steps)."""
    regulator: PidConfig | None = field(default=None)
    """The PID gains the allocator ran behind (:meth:`autopilot.control.allocator.Allocator.regulator`)."""
    wall_s: float = field(default=0.0)
    """Wall time of the simulation, s (not part of the report: it varies)."""


def batch_size_for(total_runs: int, max_batch: int) -> int:
    """The slot count that spreads ``total_runs`` over whole rounds of at most ``max_batch``."""
    rounds = math.ceil(total_runs / max_batch)
    return math.ceil(total_runs / rounds)


def lane_count(plan: RunPlan, config: CertifyConfig) -> int:
    """L, the lanes of ``plan``: ``batch_size`` spread over whole rounds of its runs."""
    return batch_size_for(plan.num_runs, config.simulation.batch_size)


def lane_runs(lanes: np.ndarray, num_lanes: int, total: int) -> np.ndarray:
    """Sorted run indices of ``lanes`` (run r belongs to lane r mod ``num_lanes``)."""
    lanes = np.asarray(lanes, dtype=np.int64)
    runs = np.arange(total)
    return runs[np.isin(runs % num_lanes, lanes)]


def certify_sim_config(config: CertifyConfig, base: SimConfig | None = None) -> SimConfig:
    """The simulator settings with the certification's control period and ocean rate."""
    base = base or load_sim_config()
    substeps = round(config.simulation.control_period_s / base.dt_s)
    if substeps < 1 or abs(substeps * base.dt_s - config.simulation.control_period_s) > 1e-9:
        raise ValueError(
            f"control_period_s ({config.simulation.control_period_s} s) must be a "
            f"multiple of the simulator's dt_s ({base.dt_s} s)"
        )
    return dataclasses.replace(base, substeps=substeps, ocean_every=config.simulation.ocean_every)


def build_seas(plan: RunPlan, config: CertifyConfig) -> tuple[object, list[str]]:
    """The shared :class:`taichi_ocean.ocean.SeaStates` of the plan, and its setup warnings."""
    from taichi_ocean.ocean import SeaStates

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        seas = SeaStates(
            config.ocean.size_m,
            config.ocean.resolution,
            plan.seas.wind_speeds_ms,
            plan.seas.wind_directions_rad,
            spectrum=config.ocean.spectrum,
            spreading=config.ocean.spreading,
            seed=plan.seas.seed,
        )
    return seas, sorted({str(w.message) for w in caught})


def simulate(
    plan: RunPlan,
    config: CertifyConfig,
    allocator: str,
    end_config: EndConditionConfig,
    *,
    boat: BoatConfig,
    autopilot_config: AutopilotConfig | None = None,
    progress=None,
    lanes=None,
    slots: int | None = None,
) -> RunResults:
    """Drive the runs of ``plan`` to their end and return the per-run metrics and test traces.

    Args:
        plan: the runs (:func:`certify.scenarios.build_plan`).
        config: batching and simulation settings.
        allocator: registry name or policy path (:func:`autopilot.control.allocator.make_allocator`).
        end_config: Table 3.1 thresholds; ``finished_n`` is set to the tracks' waypoint count.
        boat: the boat type.
        autopilot_config: follower and PID settings (default: the shipped TOML); its track table
            is replaced by ``config.track``.
        progress: a tqdm-like object with ``update(n)`` (counts ended runs), or None.
        lanes: indices in [0, L) of the lanes to simulate (default: all); the arrays of the result
            hold the plan's every run, filled for those lanes' runs only (``runs``).
        slots: most lanes simulated at once (default L); fewer slots give the same metrics.
    """
    start_wall = time.perf_counter()
    total = plan.num_runs
    num_lanes = lane_count(plan, config)
    lanes = np.arange(num_lanes) if lanes is None else np.unique(np.asarray(lanes, np.int64))
    if lanes.size == 0 or lanes.min() < 0 or lanes.max() >= num_lanes:
        raise ValueError(f"lanes must be a non-empty subset of [0, {num_lanes})")
    b = min(int(slots) if slots is not None else num_lanes, lanes.size)
    if b < 1:
        raise ValueError(f"slots must be >= 1, got {slots}")
    seas, notes = build_seas(plan, config)
    sim_config = certify_sim_config(config)
    hull, hull_note = simulation_hull(boat, sim_config.panelling)
    notes += [hull_note] if hull_note else []
    end_config = dataclasses.replace(end_config, finished_n=int(plan.tracks.shape[1]))
    # The plan's tracks come from the certification's track settings (start_ahead_m included).
    regulator = dataclasses.replace(autopilot_config or load_autopilot_config(), track=config.track)
    loop = ClosedLoop(
        b,
        end_config,
        boat=boat,
        sim_config=sim_config,
        hull=hull,
        water=seas,
        allocator=allocator,
        autopilot_config=regulator,
        pid_phase="run",
        seed=plan.sim_seed,
    )
    dev, nd = loop.device, loop.sim.num_drives
    init_speed = config.run.initial_speed_fraction * plan.target_speed_ms
    traced = plan.kind != KINDS.index(KIND_RELIABILITY)
    my_runs = lane_runs(lanes, num_lanes, total)

    results = {
        name: np.zeros(total)
        for name in ("time_s", "distance_m", "speed_mean_ms", "cte_mean_m", "cte_max_m")
    }
    results["waypoints_passed"] = np.zeros(total, dtype=np.int64)
    results["reason"] = np.zeros(total, dtype=np.int64)
    chunks: dict[int, list[np.ndarray]] = {int(r): [] for r in my_runs[traced[my_runs]]}
    every = config.simulation.refill_every
    width = len(TRACE_FIELDS) + 2 * nd
    buffer = torch.zeros(every, b, width, device=dev)
    control_steps = 0

    def start(slots_: np.ndarray, runs: np.ndarray) -> None:
        slot_run[slots_] = runs
        mask = torch.zeros(b, dtype=torch.bool)
        mask[torch.from_numpy(slots_)] = True
        loop.reset(
            mask.to(dev),
            plan.tracks[runs],
            target_speed_ms=plan.target_speed_ms,
            max_time_s=torch.from_numpy(plan.max_time_s[runs]),
            capability=plan.capability[runs],
            initial_speed_ms=init_speed,
            initial_rpm=config.run.initial_rpm,
            wind_initial_ms=torch.from_numpy(plan.wind_initial_ms[runs]),
            wind_max_ms=torch.from_numpy(plan.wind_max_ms[runs]),
            wind_direction_rad=torch.from_numpy(plan.wind_direction_rad[runs]),
            sea_index=plan.sea_index[runs],
            sea_offset=plan.sea_offset[runs],
            run_keys=torch.from_numpy(runs),
        )

    for first in range(0, lanes.size, b):
        group = lanes[first : first + b]
        # Slot j runs lane group[j]: its runs in order, on a clock that starts at 0.
        next_run = group.copy()
        slot_run = np.full(b, -1, dtype=np.int64)
        loop.sim.restart_clock()
        start(np.arange(group.size), next_run.copy())
        next_run += num_lanes
        while True:
            traced_slots = np.flatnonzero((slot_run >= 0) & traced[np.maximum(slot_run, 0)])
            index = torch.from_numpy(traced_slots).to(dev)
            for k in range(every):
                loop.step()
                if traced_slots.size:
                    state = loop.sim.state
                    buffer[k, : traced_slots.size] = torch.cat(
                        (
                            state.buffer[index, :7],
                            loop.cte[index, None],
                            state.speed_over_ground[index, None],
                            loop.follower.waypoints_passed[index, None].float(),
                            loop.u[index, None],
                            state.drives[index].flatten(1),
                        ),
                        dim=1,
                    )
            control_steps += every
            if traced_slots.size:
                # A copy: on the CPU, .cpu().numpy() would alias the buffer the next round
                # overwrites.
                host = buffer[:, : traced_slots.size].cpu().numpy().copy()
                for j, slot in enumerate(traced_slots):
                    chunks[int(slot_run[slot])].append(host[:, j])
            active = loop.active.cpu().numpy()
            ended = np.flatnonzero((slot_run >= 0) & ~active)
            if ended.size:
                m = loop.metrics()
                rows = torch.from_numpy(ended).to(dev)
                runs = slot_run[ended]
                for name in RUN_METRICS:
                    results[name][runs] = getattr(m, name)[rows].cpu().numpy()
                slot_run[ended] = -1
                if progress is not None:
                    progress.update(int(ended.size))
            free = np.flatnonzero((slot_run < 0)[: group.size] & (next_run < total))
            if free.size:
                start(free, next_run[free].copy())
                next_run[free] += num_lanes
            if not (slot_run >= 0).any():
                break

    traces = {
        run: _trace(np.concatenate(parts), results["time_s"][run], loop.dt, nd)
        for run, parts in chunks.items()
    }
    return RunResults(
        **results,
        traces=traces,
        sea_hs_m=[seas.significant_wave_height(g) for g in range(seas.num_seas)],
        notes=notes,
        hull=hull,
        lanes=num_lanes,
        runs=my_runs,
        batch_size=b,
        control_steps=control_steps,
        run_steps=int(round(float(results["time_s"][my_runs].sum()) / loop.dt)),
        regulator=loop.pid_config,
        wall_s=time.perf_counter() - start_wall,
    )


def merge(parts: list[RunResults], total: int) -> RunResults:
    """One :class:`RunResults` of the whole plan from parts that simulated disjoint runs.

    The per-run arrays take each run's values from the part that simulated it; the set-up
    (seas, notes, hull, regulator) is the first part's (every part builds the same); the batch
    statistics are summed and the wall time is the longest part's.

    Raises:
        ValueError: when the parts overlap or miss runs (naming the missing ones).
    """
    if not parts:
        raise ValueError("no results to merge")
    owner = np.full(total, -1, dtype=np.int64)
    for i, part in enumerate(parts):
        if (owner[part.runs] >= 0).any():
            raise ValueError("two shards simulated the same run")
        owner[part.runs] = i
    missing = np.flatnonzero(owner < 0)
    if missing.size:
        raise ValueError(f"no results for {missing.size} runs ({run_ranges(missing)})")
    first = parts[0]
    arrays = {}
    for name in RUN_METRICS:
        out = np.zeros_like(getattr(first, name))
        for part in parts:
            out[part.runs] = getattr(part, name)[part.runs]
        arrays[name] = out
    traces = {run: t for part in parts for run, t in part.traces.items()}
    return RunResults(
        **arrays,
        traces=dict(sorted(traces.items())),
        sea_hs_m=first.sea_hs_m,
        notes=first.notes,
        hull=first.hull,
        lanes=first.lanes,
        runs=np.arange(total),
        batch_size=max(p.batch_size for p in parts),
        control_steps=sum(p.control_steps for p in parts),
        run_steps=sum(p.run_steps for p in parts),
        regulator=first.regulator,
        wall_s=max(p.wall_s for p in parts),
    )


def run_ranges(runs: np.ndarray, most: int = 4) -> str:
    """``runs`` (sorted ints) as "a-b, c, ..." ranges, at most ``most`` of them."""
    spans: list[str] = []
    lo = prev = int(runs[0])
    for r in [*map(int, runs[1:]), None]:
        if r is not None and r == prev + 1:
            prev = r
            continue
        spans.append(f"{lo}-{prev}" if prev > lo else f"{lo}")
        if r is not None:
            lo = prev = r
    more = f", ... ({len(spans) - most} more)" if len(spans) > most else ""
    return "runs " + ", ".join(spans[:most]) + more


def _trace(samples: np.ndarray, time_s: float, dt: float, n_drives: int) -> Trace:
    """A run's samples, cut at its end (the slot went on coasting afterwards)."""
    steps = int(round(time_s / dt))
    s = samples[:steps].astype(np.float64)
    base = len(TRACE_FIELDS)
    return Trace(
        t_s=dt * np.arange(1, steps + 1),
        position=s[:, 0:3],
        quaternion=s[:, 3:7],
        cte=s[:, 7],
        speed=s[:, 8],
        waypoints_passed=s[:, 9].round().astype(np.int64),
        u=s[:, 10],
        drives=s[:, base : base + 2 * n_drives].reshape(-1, n_drives, 2),
    )
