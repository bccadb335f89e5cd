"""Review of an MCAP run log (written by :mod:`autopilot.logs.mcap_log`): per-run metrics and plots.

Everything comes from the log alone: CTE and speed from ``/run/<id>/state``, the trajectory from
``/run/<id>/pose``, the target speed and waypoints from ``/run/<id>/info``, the end condition from
``/run/<id>/end``. Metrics follow Table 4.1: mean and max of |CTE| (plain means over the logged
samples, as the thesis takes them "from the graphs"), velocity as a percentage of the target speed.

The file is read in one forward pass with mcap's stream reader, not the seeking reader, because a
log whose writer was killed has no summary section and the seeking reader fails on it
(tests/certify/test_review.py kills a writer and reads its log).
Records are taken up to the last complete chunk; the rest is reported as truncation.
"""

from __future__ import annotations

import itertools
import json
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader

PLOT_SIZE_IN = (7.0, 5.0)
"""Figure size of the review plots, inches."""
PLOT_DPI = 120
"""Resolution of the review plots, dots per inch."""


class LogError(ValueError):
    """The log is missing, unreadable, or not an MCAP file."""


@dataclass
class RunRecord:
    """What the log holds about one run."""

    run_id: str
    info: dict[str, Any] = field(default_factory=dict)
    state_t: list[float] = field(default_factory=list)
    """Times of the state messages, s."""
    cte_m: list[float] = field(default_factory=list)
    speed_ms: list[float] = field(default_factory=list)
    waypoints_passed: list[int] = field(default_factory=list)
    pose_t: list[float] = field(default_factory=list)
    pose_xy: list[tuple[float, float]] = field(default_factory=list)
    """Boat positions, world ENU m."""
    end: dict[str, Any] | None = None
    events: list[tuple[float, int, str]] = field(default_factory=list)
    """(time s, foxglove.LogLevel, message)."""


@dataclass
class LogContents:
    """A log read up to its last complete chunk."""

    path: Path
    runs: dict[str, RunRecord]
    metadata: dict[str, dict[str, str]]
    messages: int
    """Messages read."""
    skipped: int
    """Messages on run topics that lacked a field or were not JSON."""
    truncated: bool
    """True when the file ends without its footer (killed writer, copy cut short, corruption)."""
    problem: str | None = None
    """What stopped the reader early, if anything."""


@dataclass(frozen=True)
class RunMetrics:
    """Table 4.1 style metrics of one run."""

    run_id: str
    samples: int
    """State messages (CTE samples)."""
    duration_s: float
    cte_mean_m: float | None
    """Mean |CTE|, m (None without samples)."""
    cte_max_m: float | None
    """Max |CTE|, m."""
    velocity_pct: float | None
    """Mean speed as % of the run's target speed (None without a target or samples)."""
    waypoints_passed: int
    end_condition: str


def _seconds(message: dict[str, Any], fallback_ns: int) -> float:
    stamp = message.get("timestamp")
    if isinstance(stamp, dict) and "sec" in stamp and "nsec" in stamp:
        return stamp["sec"] + stamp["nsec"] * 1e-9
    return fallback_ns * 1e-9


def _run_key(run_id: str) -> tuple[int, int | str]:
    return (0, int(run_id)) if run_id.isdigit() else (1, run_id)


def _add_message(runs: dict[str, RunRecord], topic: str, log_time: int, data: bytes) -> None:
    parts = topic.strip("/").split("/")
    if len(parts) != 3 or parts[0] != "run":
        return
    run_id, leaf = parts[1], parts[2]
    run = runs.setdefault(run_id, RunRecord(run_id))
    msg = json.loads(data)
    t = _seconds(msg, log_time)
    if leaf == "state":  # parse every field before appending any
        cte, speed, passed = (
            float(msg["cte_m"]),
            float(msg["speed_ms"]),
            int(msg["waypoints_passed"]),
        )
        run.state_t.append(t)
        run.cte_m.append(cte)
        run.speed_ms.append(speed)
        run.waypoints_passed.append(passed)
    elif leaf == "pose":
        xy = (float(msg["translation"]["x"]), float(msg["translation"]["y"]))
        run.pose_t.append(t)
        run.pose_xy.append(xy)
    elif leaf == "info":
        run.info = msg
    elif leaf == "end":
        run.end = msg
    elif leaf == "log":
        run.events.append((t, int(msg.get("level", 0)), str(msg.get("message", ""))))


def read_log(path: str | Path) -> LogContents:
    """Read a run log in one forward pass, tolerating a truncated tail.

    Raises:
        LogError: the file is missing, unreadable, empty or not an MCAP file.
    """
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such log file")
    runs: dict[str, RunRecord] = {}
    metadata: dict[str, dict[str, str]] = {}
    channels: dict[int, Channel] = {}
    messages, skipped, footer, problem = 0, 0, False, None
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None
    with stream:
        records = StreamReader(stream, validate_crcs=True).records
        try:
            first = next(records, None)
        except (InvalidMagic, struct.error):  # struct.error: shorter than the magic bytes
            raise LogError(f"{path}: not an MCAP file (bad magic bytes)") from None
        except EndOfFile:
            raise LogError(f"{path}: empty, or cut short before its first record") from None
        try:
            for record in itertools.chain([first] if first is not None else [], records):
                if isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is not None and channel.message_encoding == "json":
                        try:
                            _add_message(runs, channel.topic, record.log_time, record.data)
                            messages += 1
                        except (KeyError, TypeError, ValueError):  # one malformed message
                            skipped += 1
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    footer = True
        # Past the first record, a record that fails to decode (cut short, a chunk that fails its
        # CRC or does not decompress) leaves the rest of the stream unusable.
        except Exception as exc:  # noqa: BLE001
            problem = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    ordered = {k: runs[k] for k in sorted(runs, key=_run_key)}
    return LogContents(
        path=path,
        runs=ordered,
        metadata=metadata,
        messages=messages,
        skipped=skipped,
        truncated=not footer,
        problem=problem,
    )


def run_metrics(run: RunRecord, truncated: bool = False) -> RunMetrics:
    """Metrics of one run; ``truncated`` names the end condition of a run the log cuts off."""
    n = len(run.cte_m)
    abs_cte = [abs(c) for c in run.cte_m]
    target = run.info.get("target_speed_ms")
    velocity = None
    if n and isinstance(target, (int, float)) and target > 0:
        velocity = 100.0 * (sum(run.speed_ms) / n) / target
    times = run.state_t or run.pose_t
    if run.end is not None:
        end = str(run.end.get("end_condition", "unknown"))
        passed = int(run.end.get("waypoints_passed", max(run.waypoints_passed, default=0)))
    else:
        end = "log truncated" if truncated else "not recorded"
        passed = max(run.waypoints_passed, default=0)
    return RunMetrics(
        run_id=run.run_id,
        samples=n,
        duration_s=(max(times) - min(times)) if times else 0.0,
        cte_mean_m=sum(abs_cte) / n if n else None,
        cte_max_m=max(abs_cte) if n else None,
        velocity_pct=velocity,
        waypoints_passed=passed,
        end_condition=end,
    )


def _waypoints(run: RunRecord) -> list[tuple[float, float]]:
    raw = run.info.get("waypoints_xy") or []
    return [(float(p[0]), float(p[1])) for p in raw]


def plot_run(run: RunRecord, out_dir: Path) -> list[Path]:
    """Trajectory (with the track) and CTE-over-time PNGs of one run; returns their paths."""
    # The object-oriented Agg canvas: no pyplot state and no GUI backend, safe in any process.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    written = []
    fig = Figure(figsize=PLOT_SIZE_IN)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    track = _waypoints(run)
    if track:
        ax.plot(*zip(*track), "o--", color="tab:orange", markersize=3, label="track")
    if run.pose_xy:
        ax.plot(*zip(*run.pose_xy), color="tab:blue", label="boat")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east x [m]")
    ax.set_ylabel("north y [m]")
    ax.set_title(f"run {run.run_id}: trajectory")
    if track or run.pose_xy:
        ax.legend(loc="best")
    path = out_dir / f"trajectory_{run.run_id}.png"
    fig.savefig(path, dpi=PLOT_DPI)
    written.append(path)

    fig = Figure(figsize=PLOT_SIZE_IN)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    t0 = run.state_t[0] if run.state_t else 0.0
    ax.plot([t - t0 for t in run.state_t], run.cte_m, color="tab:blue")
    ax.axhline(0.0, color="gray", linewidth=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("CTE [m] (+ port)")
    ax.set_title(f"run {run.run_id}: cross-track error")
    path = out_dir / f"cte_{run.run_id}.png"
    fig.savefig(path, dpi=PLOT_DPI)
    written.append(path)
    return written


@dataclass
class Review:
    """Result of :func:`review`."""

    log: LogContents
    metrics: list[RunMetrics]
    plots: list[Path]
    metrics_path: Path


def default_out_dir(log_path: Path) -> Path:
    """``<log dir>/<log stem>_review``."""
    return log_path.with_name(f"{log_path.stem}_review")


def review(path: str | Path, out_dir: str | Path | None = None, plots: bool = True) -> Review:
    """Read ``path``, compute per-run metrics, write ``metrics.json`` and the plots to ``out_dir``.

    Raises:
        LogError: for a missing or non-MCAP file, or a log with no runs in it.
    """
    log = read_log(path)
    if not log.runs:
        detail = f" (reading stopped: {log.problem})" if log.problem else ""
        raise LogError(f"{log.path}: no runs in this log{detail}")
    out = Path(out_dir) if out_dir is not None else default_out_dir(log.path)
    out.mkdir(parents=True, exist_ok=True)
    metrics = [run_metrics(run, log.truncated) for run in log.runs.values()]
    written = [p for run in log.runs.values() for p in plot_run(run, out)] if plots else []
    metrics_path = out / "metrics.json"
    metrics_path.write_text(
        json.dumps(
            {
                "log": str(log.path),
                "truncated": log.truncated,
                "problem": log.problem,
                "messages": log.messages,
                "skipped": log.skipped,
                "runs": [asdict(m) for m in metrics],
            },
            indent=2,
            allow_nan=False,
        )
    )
    return Review(log=log, metrics=metrics, plots=written, metrics_path=metrics_path)
