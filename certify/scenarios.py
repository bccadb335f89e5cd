"""The certification scenarios as data: reliability runs, test tracks, capability losses, seeds.

Thesis chapter 4 defines three kinds of runs, all on the random tracks of sec. 3.4.5:

* path driving (sec. 4.1, Table 4.1): three test tracks with angle spans 12, 38 and 52 deg (turns of
  +-6, +-19, +-26 deg), each at low and at high disturbance;
* capability losses (sec. 4.2, Table 4.5): L1-L5 on the same three tracks at medium disturbance;
* reliability (sec. 4.3): many random tracks with a 60 deg span at medium disturbance.

Disturbance levels (start of chapter 4): High V_w(t) <= 10 kn with V_w(0) = 10 kn; Medium
V_w(t) <= 10 kn with V_w(0) = 5 kn; Low V_w(t) <= 1 kn with V_w(0) = 1 kn. The waves come from the
same wind: every level with sea states gets ``sea_states`` calibrated wind seas on one shared
:class:`taichi_ocean.ocean.SeaStates`; boats sample them at their own random offsets.

:func:`build_plan` turns a :class:`CertifyConfig` and a seed into a :class:`RunPlan`: one row per
run (track, wind, sea state, capability block, time limit), test runs first. "The three test
tracks" are three fixed tracks drawn from the seed, one per angle span, shared by the path and the
capability rows (as in the thesis); the replicates of a row differ in wind direction, sea state and
wave offset. Every draw of a run (its track, V_w(0), sea state, wind direction in calm water, wave
offset, the drive that carries its loss) is keyed by (seed, run index, draw) through the counter
hash of :mod:`vessel.rng`, never drawn in sequence: run r is the same run in a plan of any size
(``runs``) and wherever it is simulated. The plan-level draws (the test tracks, the sea states'
wind directions) are keyed by (seed, track or sea index) the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from autopilot.config import TrackConfig
from autopilot.guidance.track import tracks_from_draws
from autopilot.sim.losses import CAPABILITY_CASES, HEALTHY, capability_block
from taichi_ocean.config import load_toml, require
from taichi_ocean.units import deg_to_rad, knots_to_ms
from vessel.rng import uniform_np

DEFAULT_CONFIG_PATH = Path(__file__).with_name("certify.toml")
"""The shipped certification defaults."""

KIND_PATH = "path"
"""Sec. 4.1 runs (Table 4.1)."""
KIND_CAPABILITY = "capability"
"""Sec. 4.2 runs (Table 4.5)."""
KIND_RELIABILITY = "reliability"
"""Sec. 4.3 runs."""
KINDS = (KIND_PATH, KIND_CAPABILITY, KIND_RELIABILITY)
LEVELS = ("low", "medium", "high")
"""Disturbance levels of chapter 4."""

PLAN_STREAM = 1 << 31
"""Hash streams of the plan-level draws start here, above every run index: test track k draws
from PLAN_STREAM + k, sea state g from SEA_STREAM + g."""
SEA_STREAM = PLAN_STREAM + (1 << 16)
# The draw counter of the hash says what a draw is for; its lane, the element within it.
DRAW_TURN, DRAW_DISTANCE, DRAW_WIND, DRAW_SEA, DRAW_DIRECTION, DRAW_OFFSET, DRAW_DRIVE = range(7)


@dataclass(frozen=True)
class KeyedDraws:
    """Uniform draws in (0, 1) keyed by (seed, stream, draw, lane) (:func:`vessel.rng.uniform_np`)."""

    seed: int
    """32-bit hash seed."""

    def __call__(self, streams, draw: int, lanes: int = 1) -> np.ndarray:
        """(len(streams), lanes) float64 uniforms of ``draw`` for each stream (a run index)."""
        streams = np.asarray(streams, dtype=np.int64).reshape(-1, 1)
        return uniform_np(self.seed, streams, draw, np.arange(lanes)[None, :]).astype(np.float64)


@dataclass(frozen=True)
class DisturbanceLevel:
    """One disturbance level of chapter 4: the wind, and the sea states built from it."""

    wind_initial_kn: float
    """V_w(0), kn."""
    wind_max_kn: float
    """Cap on V_w(t), kn."""
    wind_spread_kn: float
    """V_w(0) is drawn uniformly within +- this per run, kn (0: every run at V_w(0))."""
    sea_states: int
    """Wind seas of this level, count; 0: calm water."""

    def __post_init__(self) -> None:
        require(
            self.wind_initial_kn >= 0.0, f"wind_initial_kn must be >= 0, got {self.wind_initial_kn}"
        )
        require(
            0.0 <= self.wind_spread_kn <= self.wind_initial_kn,
            f"wind_spread_kn must be in [0, wind_initial_kn], got {self.wind_spread_kn}",
        )
        require(
            self.wind_max_kn >= self.wind_initial_kn + self.wind_spread_kn,
            f"wind_max_kn ({self.wind_max_kn}) must be >= the largest V_w(0) "
            f"({self.wind_initial_kn + self.wind_spread_kn})",
        )
        require(self.sea_states >= 0, f"sea_states must be >= 0, got {self.sea_states}")


@dataclass(frozen=True)
class DisturbanceLevels:
    """The three levels by name."""

    low: DisturbanceLevel
    medium: DisturbanceLevel
    high: DisturbanceLevel

    def __getitem__(self, name: str) -> DisturbanceLevel:
        require(name in LEVELS, f"unknown disturbance {name!r}; valid options: {', '.join(LEVELS)}")
        return getattr(self, name)


@dataclass(frozen=True)
class ReliabilityConfig:
    """Sec. 4.3."""

    angle_span_deg: float
    """Full span of the random turns, deg (60)."""
    disturbance: str
    """Level name (medium)."""


@dataclass(frozen=True)
class TestsConfig:
    """Secs. 4.1 and 4.2."""

    angle_spans_deg: tuple[float, ...]
    """Angle spans of the test tracks, deg (12, 38, 52)."""
    path_disturbances: tuple[str, ...]
    """Levels of the path-driving rows (low, high)."""
    capability_disturbance: str
    """Level of the capability-loss rows (medium)."""
    capability_cases: tuple[str, ...]
    """Cases of autopilot.sim.losses.CAPABILITY_CASES (L1-L5)."""
    replicates: int
    """Runs per row, count."""

    def __post_init__(self) -> None:
        require(
            len(self.angle_spans_deg) >= 1 and all(0.0 <= a < 360.0 for a in self.angle_spans_deg),
            f"angle_spans_deg must hold spans in [0, 360), got {self.angle_spans_deg}",
        )
        require(
            "high" in self.path_disturbances,
            f"path_disturbances must include 'high' (the score, sec. 5.4), got "
            f"{self.path_disturbances}",
        )
        for case in self.capability_cases:
            require(
                case in CAPABILITY_CASES and case != HEALTHY,
                f"unknown capability case {case!r}; valid options: "
                f"{', '.join(c for c in CAPABILITY_CASES if c != HEALTHY)}",
            )
        require(self.replicates >= 1, f"replicates must be >= 1, got {self.replicates}")


@dataclass(frozen=True)
class RunConfig:
    """Start and time limit of every run."""

    timeout_factor: float
    """A run times out after this multiple of (track length / target speed), dimensionless."""
    initial_rpm: float
    """Shaft speed of every drive at the start, rpm."""
    initial_speed_fraction: float
    """Initial surge speed as a fraction of the target speed, dimensionless."""

    def __post_init__(self) -> None:
        require(self.timeout_factor > 1.0, f"timeout_factor must be > 1, got {self.timeout_factor}")
        require(self.initial_rpm >= 0.0, f"initial_rpm must be >= 0, got {self.initial_rpm}")
        require(
            self.initial_speed_fraction >= 0.0,
            f"initial_speed_fraction must be >= 0, got {self.initial_speed_fraction}",
        )


@dataclass(frozen=True)
class SimulationConfig:
    """How the runs are batched and stepped."""

    control_period_s: float
    """Controller period = one simulator step, s (a multiple of the simulator's dt_s)."""
    ocean_every: int
    """Simulator steps per ocean update, count."""
    batch_size: int
    """Most boats simulated at once, count."""
    refill_every: int
    """Control steps between host checks that collect ended runs and start new ones, count."""

    def __post_init__(self) -> None:
        require(
            self.control_period_s > 0.0,
            f"control_period_s must be > 0, got {self.control_period_s}",
        )
        for name in ("ocean_every", "batch_size", "refill_every"):
            require(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class OceanSettings:
    """The shared sea-state grid."""

    size_m: float
    """Side of the periodic tile, m."""
    resolution: int
    """Grid points per side (power of two)."""
    spectrum: str
    """taichi_ocean.spectra name."""
    spreading: str
    """taichi_ocean.spreading name."""


@dataclass(frozen=True)
class ReportConfig:
    """What goes into the output directory."""

    float_decimals: int
    """Decimals of the floats in report.json, count."""
    unfinished_rows_score_zero: bool
    """A test-track row with a run that ended early scores 0."""
    log_hull: bool
    """Write the hull mesh into the MCAP log."""


@dataclass(frozen=True)
class CertifyConfig:
    """Everything ``ap certify`` reads from ``certify/certify.toml``."""

    runs: int
    """Reliability runs, count."""
    reliability: ReliabilityConfig
    tests: TestsConfig
    track: TrackConfig
    run: RunConfig
    simulation: SimulationConfig
    ocean: OceanSettings
    disturbance: DisturbanceLevels
    report: ReportConfig

    def __post_init__(self) -> None:
        require(self.runs >= 1, f"runs must be >= 1, got {self.runs}")
        for name in (
            self.reliability.disturbance,
            self.tests.capability_disturbance,
            *self.tests.path_disturbances,
        ):
            require(
                name in LEVELS, f"unknown disturbance {name!r}; valid options: {', '.join(LEVELS)}"
            )


def load_certify_config(path: str | Path | None = None) -> CertifyConfig:
    """Load :class:`CertifyConfig` (default: the shipped ``certify/certify.toml``).

    Raises:
        taichi_ocean.config.ConfigError: naming the file and the field.
    """
    return load_toml(CertifyConfig, DEFAULT_CONFIG_PATH if path is None else path)


@dataclass(frozen=True)
class RowSpec:
    """One row of Table 4.1 or 4.5."""

    kind: str
    """KIND_PATH or KIND_CAPABILITY."""
    angle_span_deg: float
    """Full angle span of the track, deg; the thesis's "Angle" column is half of it."""
    disturbance: str
    """Level name."""
    case: str
    """Capability case (``healthy`` for path rows)."""

    @property
    def angle_deg(self) -> float:
        """The turn angle of the tables, deg: half the span."""
        return 0.5 * self.angle_span_deg

    @property
    def label(self) -> str:
        """A short name, also usable as an MCAP run id / file name."""
        return f"{self.kind}_{self.case}_{self.angle_span_deg:g}deg_{self.disturbance}"


@dataclass
class SeaPlan:
    """The sea states every run shares: one ``SeaStates`` of G seas."""

    wind_speeds_ms: np.ndarray
    """(G,) wind of each sea, m/s (0: calm)."""
    wind_directions_rad: np.ndarray
    """(G,) direction toward which it blows, rad ENU."""
    levels: list[str]
    """(G,) disturbance level of each sea."""
    seed: int
    """Seed of the random wave phases."""


@dataclass
class RunPlan:
    """Every run of a certification, one row each (CPU arrays); test runs come first."""

    kind: np.ndarray
    """(R,) index into :data:`KINDS`."""
    row: np.ndarray
    """(R,) index into :attr:`rows`, -1 for reliability runs."""
    replicate: np.ndarray
    """(R,) replicate number within the row (reliability: run number)."""
    tracks: torch.Tensor
    """(R, N, 2) float32 waypoints, world ENU m."""
    wind_initial_ms: np.ndarray
    """(R,) V_w(0), m/s."""
    wind_max_ms: np.ndarray
    """(R,) cap on V_w(t), m/s."""
    wind_direction_rad: np.ndarray
    """(R,) direction toward which the wind blows, rad."""
    sea_index: np.ndarray
    """(R,) int32 sea state."""
    sea_offset: np.ndarray
    """(R, 2) float32 offset into the sea state, m."""
    capability: torch.Tensor
    """(R, n_drives, 2) capability blocks."""
    max_time_s: np.ndarray
    """(R,) time limit, s."""
    target_speed_ms: float
    """Speed to hold, m/s."""
    rows: list[RowSpec]
    seas: SeaPlan
    test_tracks: torch.Tensor
    """(len(angle_spans), N, 2) the test tracks, in ``angle_spans_deg`` order."""
    sim_seed: int
    """Seed of the simulator's wind processes."""
    run_labels: list[str] = field(default_factory=list)
    """(R,) a unique name per run (MCAP run id)."""

    @property
    def num_runs(self) -> int:
        """R."""
        return int(self.kind.shape[0])

    def indices(self, kind: str) -> np.ndarray:
        """Run indices of ``kind``."""
        return np.flatnonzero(self.kind == KINDS.index(kind))


def track_length_m(tracks: torch.Tensor, start_ahead_m: float) -> np.ndarray:
    """(R,) polyline length of each track plus the approach to its first waypoint, m."""
    seg = torch.linalg.vector_norm(torch.diff(tracks.double(), dim=1), dim=-1).sum(dim=1)
    return seg.numpy() + start_ahead_m


def _seas(
    config: CertifyConfig, draws: KeyedDraws, seed: int
) -> tuple[SeaPlan, dict[str, np.ndarray]]:
    """The sea states of every level in use, and each level's sea indices."""
    used = sorted(
        {
            config.reliability.disturbance,
            config.tests.capability_disturbance,
            *config.tests.path_disturbances,
        },
        key=LEVELS.index,
    )
    speeds: list[float] = []
    directions: list[float] = []
    levels: list[str] = []
    members: dict[str, np.ndarray] = {}
    calm: int | None = None
    for name in used:
        level = config.disturbance[name]
        if level.sea_states == 0:
            if calm is None:
                calm = len(speeds)
                speeds.append(0.0)
                directions.append(0.0)
                levels.append("calm")
            members[name] = np.array([calm])
            continue
        lo = level.wind_initial_kn - level.wind_spread_kn
        width = 2.0 * level.wind_spread_kn / level.sea_states
        centres = (
            lo + width * (np.arange(level.sea_states) + 0.5)
            if width > 0
            else np.full(level.sea_states, level.wind_initial_kn)
        )
        members[name] = np.arange(len(speeds), len(speeds) + level.sea_states)
        speeds.extend(knots_to_ms(float(c)) for c in centres)
        seas = SEA_STREAM + np.arange(len(directions), len(directions) + level.sea_states)
        directions.extend((2.0 * math.pi * draws(seas, DRAW_DIRECTION)[:, 0]).tolist())
        levels.extend([name] * level.sea_states)
    return SeaPlan(np.array(speeds), np.array(directions), levels, seed), members


def _winds(
    config: CertifyConfig,
    level_name: str,
    runs: np.ndarray,
    members: np.ndarray,
    seas: SeaPlan,
    draws: KeyedDraws,
) -> tuple[np.ndarray, ...]:
    """V_w(0), cap, direction and sea index of the runs ``runs`` (indices) at one level."""
    level = config.disturbance[level_name]
    count = runs.size
    v0_kn = level.wind_initial_kn + level.wind_spread_kn * (
        2.0 * draws(runs, DRAW_WIND)[:, 0] - 1.0
    )
    if level.sea_states > 0 and level.wind_spread_kn > 0:  # the sea of the run's V_w(0) bin
        frac = (v0_kn - (level.wind_initial_kn - level.wind_spread_kn)) / (2 * level.wind_spread_kn)
        sea = members[np.clip((frac * level.sea_states).astype(np.int64), 0, level.sea_states - 1)]
    else:
        pick = (draws(runs, DRAW_SEA)[:, 0] * members.size).astype(np.int64)
        sea = members[np.minimum(pick, members.size - 1)]
    # The wind blows the way its waves run; a calm sea has no direction of its own.
    direction = np.where(
        seas.wind_speeds_ms[sea] > 0,
        seas.wind_directions_rad[sea],
        2.0 * math.pi * draws(runs, DRAW_DIRECTION)[:, 0],
    )
    return (
        knots_to_ms(v0_kn),
        np.full(count, knots_to_ms(level.wind_max_kn)),
        direction,
        sea.astype(np.int32),
    )


def build_plan(
    config: CertifyConfig, seed: int, target_speed_ms: float, n_drives: int, runs: int | None = None
) -> RunPlan:
    """All runs of a certification, drawn from ``seed``.

    Args:
        config: the scenarios.
        seed: the certification seed (tracks, winds, seas, offsets, capability draws).
        target_speed_ms: v_target, m/s (> 0).
        n_drives: drives per boat (capability blocks).
        runs: reliability runs (default ``config.runs``), >= 1.
    """
    runs = config.runs if runs is None else int(runs)
    require(runs >= 1, f"runs must be >= 1, got {runs}")
    require(
        math.isfinite(target_speed_ms) and target_speed_ms > 0,
        f"target speed must be > 0 m/s, got {target_speed_ms}",
    )
    plan_seed, sim_seed = (int(w) for w in np.random.SeedSequence(int(seed)).generate_state(2))
    draws = KeyedDraws(plan_seed)
    seas, members = _seas(config, draws, plan_seed)

    tests = config.tests
    n_random = config.track.num_waypoints - 2
    spans = torch.tensor([deg_to_rad(a) for a in tests.angle_spans_deg], dtype=torch.float64)
    test_streams = PLAN_STREAM + np.arange(len(spans))
    test_tracks = tracks_from_draws(
        torch.from_numpy(draws(test_streams, DRAW_TURN, n_random)),
        torch.from_numpy(draws(test_streams, DRAW_DISTANCE, n_random)),
        config.track,
        angle_span_rad=spans,
    )
    rows = [
        RowSpec(KIND_PATH, span, level, HEALTHY)
        for span in tests.angle_spans_deg
        for level in tests.path_disturbances
    ]
    rows += [
        RowSpec(KIND_CAPABILITY, span, tests.capability_disturbance, case)
        for case in tests.capability_cases
        for span in tests.angle_spans_deg
    ]

    reps = tests.replicates
    kind, row, replicate, tracks, caps, winds = [], [], [], [], [], []
    for r, spec in enumerate(rows):
        span_index = tests.angle_spans_deg.index(spec.angle_span_deg)
        indices = np.arange(r * reps, (r + 1) * reps)
        kind += [KINDS.index(spec.kind)] * reps
        row += [r] * reps
        replicate += list(range(reps))
        tracks.append(test_tracks[span_index].expand(reps, -1, -1))
        if spec.case != HEALTHY:
            # thesis sec. 4.2: the loss is on one of the drives, drawn uniformly per run.
            drive = (draws(indices, DRAW_DRIVE)[:, 0] * n_drives).astype(np.int64)
            caps.append(capability_block(spec.case, torch.from_numpy(drive), n_drives))
        else:
            caps.append(torch.ones(reps, n_drives, 2))
        winds.append(
            _winds(config, spec.disturbance, indices, members[spec.disturbance], seas, draws)
        )
    rel = config.reliability
    rel_runs = np.arange(len(rows) * reps, len(rows) * reps + runs)
    kind += [KINDS.index(KIND_RELIABILITY)] * runs
    row += [-1] * runs
    replicate += list(range(runs))
    tracks.append(
        tracks_from_draws(
            torch.from_numpy(draws(rel_runs, DRAW_TURN, n_random)),
            torch.from_numpy(draws(rel_runs, DRAW_DISTANCE, n_random)),
            config.track,
            angle_span_rad=deg_to_rad(rel.angle_span_deg),
        )
    )
    caps.append(torch.ones(runs, n_drives, 2))
    winds.append(_winds(config, rel.disturbance, rel_runs, members[rel.disturbance], seas, draws))

    all_tracks = torch.cat(tracks).contiguous()
    total = all_tracks.shape[0]
    length = track_length_m(all_tracks, config.track.start_ahead_m[0])
    v0, cap, direction, sea = (np.concatenate(parts) for parts in zip(*winds))
    labels = [
        f"{rows[r].label}_{rep}" if r >= 0 else f"{KIND_RELIABILITY}_{rep}"
        for r, rep in zip(row, replicate)
    ]
    offset = config.ocean.size_m * draws(np.arange(total), DRAW_OFFSET, 2)
    return RunPlan(
        kind=np.array(kind, dtype=np.int64),
        row=np.array(row, dtype=np.int64),
        replicate=np.array(replicate, dtype=np.int64),
        tracks=all_tracks,
        wind_initial_ms=v0,
        wind_max_ms=cap,
        wind_direction_rad=direction,
        sea_index=sea,
        sea_offset=offset.astype(np.float32),
        capability=torch.cat(caps).float(),
        max_time_s=config.run.timeout_factor * length / target_speed_ms,
        target_speed_ms=float(target_speed_ms),
        rows=rows,
        seas=seas,
        test_tracks=test_tracks,
        sim_seed=sim_seed,
        run_labels=labels,
    )
