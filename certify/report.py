"""The certification report: report.json, report.md, terminal tables, PNG plots, the MCAP log.

:func:`build_report` reduces the per-run results to the thesis's tables:

* ``tracks`` (Table 4.1) and ``capability_loss`` (Table 4.5): one row per track and disturbance
  (or loss case), over the row's replicates: velocity % = mean over runs of (distance / time) as a
  percentage of v_target, mean |CTE| = mean of the runs' means, max |CTE| = the largest of any run,
  ``finished`` = every replicate reached the last waypoint;
* ``score`` and ``tier`` (sec. 5.4): eq. 5.1 with the zero rules of eq. 5.2 on the high-disturbance
  rows of ``tracks``, summed, tier by Table 5.1;
* ``reliability`` (sec. 4.3): runs, finished, success rate with its 95 % Wilson interval, kilometres
  driven, and the failures by end condition (Table 3.1).

report.json holds no wall times or dates and is written with sorted keys and rounded floats, so the
same seed and arch give the same bytes, whatever the batch size or the shards, except its
``execution`` block: how the runs were laid out (shards of lanes, slots, control steps) and on
which nodes. Plots follow Figs. 4.1-4.9: trajectory and CTE of each test
track at each path-driving disturbance, and of each track under the capability losses.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.sim.end_conditions import EndReason
from certify.runner import RunResults, Trace
from certify.scenarios import (
    KIND_CAPABILITY,
    KIND_PATH,
    KIND_RELIABILITY,
    CertifyConfig,
    RowSpec,
    RunPlan,
)
from certify.score import tier, track_score
from certify.stats import wilson_interval
from taichi_ocean.units import ms_to_knots

REPORT_JSON = "report.json"
REPORT_MD = "report.md"
LOG_NAME = "certify.mcap"
PLOT_SIZE_IN = (11.0, 4.5)
"""Figure size of the plots, inches (trajectory and CTE side by side)."""
PLOT_DPI = 110
"""Resolution of the plots, dots per inch."""
FAILURES = tuple(r.name for r in EndReason if r not in (EndReason.NONE, EndReason.FINISHED))
"""Failure reasons of the reliability breakdown, in Table 3.1 order."""


def _round(value: Any, decimals: int) -> Any:
    """``value`` with every float rounded (recursively through lists and dicts)."""
    if isinstance(value, float):
        return round(value, decimals) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _round(v, decimals) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_round(v, decimals) for v in value]
    return value


def _row(spec: RowSpec, runs: np.ndarray, results: RunResults, target: float) -> dict[str, Any]:
    finished = results.reason[runs] == int(EndReason.FINISHED)
    return {
        "kind": spec.kind,
        "case": spec.case,
        "angle_deg": spec.angle_deg,
        "angle_span_deg": spec.angle_span_deg,
        "disturbance": spec.disturbance,
        "velocity_pct": 100.0 * float(results.speed_mean_ms[runs].mean()) / target,
        "cte_mean_m": float(results.cte_mean_m[runs].mean()),
        "cte_max_m": float(results.cte_max_m[runs].max()),
        "finished": bool(finished.all()),
        "runs": int(runs.size),
        "finished_runs": int(finished.sum()),
        "end_conditions": sorted({EndReason(int(r)).name for r in results.reason[runs]}),
    }


def build_report(
    plan: RunPlan,
    results: RunResults,
    config: CertifyConfig,
    *,
    allocator: str,
    seed: int,
    arch: str,
    versions: dict[str, str],
    execution: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The report as a JSON-ready dict (rounded, no wall times).

    ``execution`` (shard layout and nodes, :func:`execution_record`) goes in as it is.
    """
    target = plan.target_speed_ms
    rows = []
    for r, spec in enumerate(plan.rows):
        rows.append(_row(spec, np.flatnonzero(plan.row == r), results, target))
    tracks = [row for row in rows if row["kind"] == KIND_PATH]
    capability = [row for row in rows if row["kind"] == KIND_CAPABILITY]

    score_rows = []
    for row in tracks:
        if row["disturbance"] != "high":
            continue
        value = track_score(
            row["angle_deg"], row["velocity_pct"] / 100.0, row["cte_mean_m"], row["cte_max_m"]
        )  # eqs. 5.1, 5.2
        if config.report.unfinished_rows_score_zero and not row["finished"]:
            value = 0.0
        row["score"] = value
        score_rows.append(value)
    score = float(sum(score_rows))

    rel = plan.indices(KIND_RELIABILITY)
    reasons = results.reason[rel]
    finished = int((reasons == int(EndReason.FINISHED)).sum())
    low, high = wilson_interval(finished, int(rel.size))
    done = reasons == int(EndReason.FINISHED)
    reliability = {
        "runs": int(rel.size),
        "finished": finished,
        "success_rate": finished / rel.size,
        "ci95": [low, high],
        "km": float(results.distance_m[rel].sum()) / 1000.0,
        "km_finished": float(results.distance_m[rel][done].sum()) / 1000.0,
        "failures": {name: int((reasons == int(EndReason[name])).sum()) for name in FAILURES},
        "angle_span_deg": config.reliability.angle_span_deg,
        "disturbance": config.reliability.disturbance,
        "velocity_pct_mean": 100.0 * float(results.speed_mean_ms[rel].mean()) / target,
        "cte_mean_m": float(results.cte_mean_m[rel].mean()),
    }
    decimals = config.report.float_decimals
    report = {
        "score": score,
        "tier": tier(score),
        "allocator": allocator,
        "seed": int(seed),
        "arch": arch,
        "versions": dict(versions),
        "target_speed_ms": target,
        "target_speed_kn": ms_to_knots(target),
        "tracks": tracks,
        "capability_loss": capability,
        "sea_states": [
            {
                "level": level,
                "wind_speed_ms": float(u),
                "wind_direction_rad": float(d),
                "hs_m": float(hs),
            }
            for level, u, d, hs in zip(
                plan.seas.levels,
                plan.seas.wind_speeds_ms,
                plan.seas.wind_directions_rad,
                results.sea_hs_m,
            )
        ],
        "notes": list(results.notes),
        "batch": {"lanes": results.lanes, "run_steps": results.run_steps},
        "config": asdict(config),
        "regulator": asdict(results.regulator) if results.regulator is not None else None,
    }
    report = _round(report, decimals)
    # Rates and their interval need two more places than metres and percentages; rounding them
    # again with the rest would undo that.
    report["reliability"] = _round(reliability, decimals + 2)
    if execution is not None:
        report["execution"] = execution
    return report


def execution_record(shards: list[dict[str, Any]], code: str = "in place") -> dict[str, Any]:
    """report.json's ``execution`` block from one record per shard (``lanes`` [first, last],
    ``runs``, ``node`` (a Ray node id, or the host of a single process), ``ip``, ``host``,
    ``arch``, ``batch_size``, ``control_steps``, ``attempts``): the shards in lane order and the
    distinct nodes; ``code``: how the workers got the code ("in place" or "shipped")."""
    shards = sorted(shards, key=lambda s: s["lanes"][0])
    return {
        "code": code,
        "shards": shards,
        "nodes": sorted({s["node"] for s in shards}),
        "runs": sum(s["runs"] for s in shards),
    }


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """A Markdown pipe table with aligned columns (readable as plain text too)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def line(r: list[str]) -> str:
        return "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |"

    return [
        line(cells[0]),
        "|" + "|".join("-" * (w + 2) for w in widths) + "|",
        *(line(r) for r in cells[1:]),
    ]


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def format_tables(report: dict[str, Any]) -> str:
    """The tables of the report as Markdown (also what the terminal shows)."""
    rel = report["reliability"]
    out = [
        f"# Certification: allocator `{report['allocator']}`, seed {report['seed']}, "
        f"arch {report['arch']}",
        "",
        f"Target speed {report['target_speed_ms']:.2f} m/s ({report['target_speed_kn']:.1f} kn). "
        f"**Score {report['score']:.2f}, tier {report['tier']}** (sec. 5.4: eq. 5.1 over the "
        f"high-disturbance rows; the thesis AP scored 55.73, tier 2).",
        "",
    ]
    pid = report.get("regulator")
    if pid:
        schedule = (
            f" x {pid['schedule_speed_kn']:g} kn / U (at most x{pid['schedule_max_gain']:g})"
            if pid["schedule_speed_kn"] > 0
            else ""
        )
        out += [
            f"Regulator (the PID this allocator runs behind): Kp {pid['kp_deg_per_m']:g} deg/m, "
            f"Ki {pid['ki_deg_per_m_s']:g} deg/(m s), Kd {pid['kd_run_deg_s_per_m']:g} deg s/m"
            f"{schedule}.",
            "",
        ]
    out += ["## Path driving (Table 4.1)", ""]
    out += _table(
        ("Angle °", "Disturbance", "Velocity %", "Mean CTE m", "Max CTE m", "Finished", "Score"),
        [
            (
                f"{r['angle_deg']:g}",
                r["disturbance"],
                f"{r['velocity_pct']:.2f}",
                f"{r['cte_mean_m']:.3f}",
                f"{r['cte_max_m']:.2f}",
                f"{_yes(r['finished'])} ({r['finished_runs']}/{r['runs']})",
                f"{r['score']:.2f}" if "score" in r else "-",
            )
            for r in report["tracks"]
        ],
    )
    out += ["", "## Capability losses (Table 4.5)", ""]
    out += _table(
        ("Case", "Angle °", "Disturbance", "Velocity %", "Mean CTE m", "Max CTE m", "Finished"),
        [
            (
                r["case"],
                f"{r['angle_deg']:g}",
                r["disturbance"],
                f"{r['velocity_pct']:.2f}",
                f"{r['cte_mean_m']:.3f}",
                f"{r['cte_max_m']:.2f}",
                f"{_yes(r['finished'])} ({r['finished_runs']}/{r['runs']})",
            )
            for r in report["capability_loss"]
        ],
    )
    lo, hi = rel["ci95"]
    out += [
        "",
        "## Reliability (sec. 4.3)",
        "",
        f"{rel['finished']} of {rel['runs']} random tracks finished (angle span "
        f"{rel['angle_span_deg']:g}°, {rel['disturbance']} disturbance): success rate "
        f"{100 * rel['success_rate']:.2f} % (95 % Wilson interval {100 * lo:.2f}-{100 * hi:.2f} %), "
        f"{rel['km']:.1f} km driven ({rel['km_finished']:.1f} km on finished tracks).",
        "",
    ]
    out += _table(("End condition", "Runs"), [(k, v) for k, v in rel["failures"].items()])
    return "\n".join(out) + "\n"


def write_json(report: dict[str, Any], path: Path) -> None:
    """report.json: sorted keys, no NaN."""
    path.write_text(json.dumps(report, indent=2, sort_keys=True, allow_nan=False) + "\n")


# --- plots -----------------------------------------------------------------------------------


def _plot(path: Path, title: str, track: np.ndarray, curves: list[tuple[str, Trace]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_xy, ax_cte) = plt.subplots(1, 2, figsize=PLOT_SIZE_IN)
    ax_xy.plot(track[:, 0], track[:, 1], "k--", lw=1.0, label="path")
    ax_xy.plot(track[:, 0], track[:, 1], "k.", ms=3)
    for label, trace in curves:
        ax_xy.plot(trace.position[:, 0], trace.position[:, 1], lw=1.0, label=label)
        ax_cte.plot(trace.t_s, trace.cte, lw=1.0, label=label)
    ax_xy.set(xlabel="x east (m)", ylabel="y north (m)", title="(a) Trajectory", aspect="equal")
    ax_cte.set(xlabel="time (s)", ylabel="CTE (m, + to port)", title="(b) CTE")
    ax_cte.axhline(0.0, color="k", lw=0.5)
    for ax in (ax_xy, ax_cte):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=PLOT_DPI)
    plt.close(fig)


def write_plots(plan: RunPlan, results: RunResults, out_dir: Path) -> list[Path]:
    """Figs. 4.1-4.6 (path rows, every replicate) and 4.7-4.9 (losses per track, replicate 0)."""
    paths = []
    spans = sorted({spec.angle_span_deg for spec in plan.rows})
    for r, spec in enumerate(plan.rows):
        if spec.kind != KIND_PATH:
            continue
        runs = np.flatnonzero(plan.row == r)
        track = plan.tracks[runs[0]].numpy()
        path = out_dir / f"fig_track_{spec.angle_deg:g}deg_{spec.disturbance}.png"
        _plot(
            path,
            f"±{spec.angle_deg:g}° turns, {spec.disturbance} disturbance",
            track,
            [(f"run {plan.replicate[run]}", results.traces[int(run)]) for run in runs],
        )
        paths.append(path)
    for span in spans:
        rows = [
            r
            for r, s in enumerate(plan.rows)
            if s.kind == KIND_CAPABILITY and s.angle_span_deg == span
        ]
        if not rows:
            continue
        first = [int(np.flatnonzero(plan.row == r)[0]) for r in rows]
        spec = plan.rows[rows[0]]
        path = out_dir / f"fig_capability_{spec.angle_deg:g}deg.png"
        _plot(
            path,
            f"±{spec.angle_deg:g}° turns, {spec.disturbance} disturbance, capability losses",
            plan.tracks[first[0]].numpy(),
            [(plan.rows[r].case, results.traces[run]) for r, run in zip(rows, first)],
        )
        paths.append(path)
    return paths


# --- MCAP ------------------------------------------------------------------------------------


def write_log(
    path: Path,
    plan: RunPlan,
    results: RunResults,
    config: CertifyConfig,
    *,
    seed: int,
    hull: tuple[np.ndarray, np.ndarray] | None,
) -> None:
    """The test runs as an MCAP log (autopilot.logs.mcap_log layout), readable by ``ap review``."""
    from autopilot.logs.mcap_log import McapLogger

    with McapLogger(path, seed=seed, config={"certify": config}) as log:
        for run, trace in sorted(results.traces.items()):
            spec = plan.rows[int(plan.row[run])]
            log_run = log.run(plan.run_labels[run])
            waypoints = plan.tracks[run].numpy()
            log_run.info(
                0.0,
                target_speed_ms=plan.target_speed_ms,
                waypoints_xy=waypoints,
                kind=spec.kind,
                case=spec.case,
                angle_deg=spec.angle_deg,
                disturbance=spec.disturbance,
                replicate=int(plan.replicate[run]),
                wind_initial_ms=float(plan.wind_initial_ms[run]),
                wind_direction_rad=float(plan.wind_direction_rad[run]),
                capability=plan.capability[run].tolist(),
            )
            log_run.track(0.0, waypoints)
            if hull is not None:
                log_run.hull(0.0, *hull)
            for i, t in enumerate(trace.t_s):
                log_run.pose(float(t), trace.position[i], trace.quaternion[i])
                log_run.state(
                    float(t),
                    cte_m=trace.cte[i],
                    speed_ms=trace.speed[i],
                    waypoints_passed=int(trace.waypoints_passed[i]),
                    u_rad=trace.u[i],
                    drive_rpm=trace.drives[i, :, 0],
                    drive_angle_rad=trace.drives[i, :, 1],
                )
            reason = EndReason(int(results.reason[run]))
            end_t = float(trace.t_s[-1]) if trace.t_s.size else 0.0
            log_run.end(
                end_t,
                reason.name.lower(),
                int(results.waypoints_passed[run]),
                passed=reason == EndReason.FINISHED,
            )


def write_outputs(
    out_dir: Path,
    report: dict[str, Any],
    plan: RunPlan,
    results: RunResults,
    config: CertifyConfig,
    *,
    seed: int,
    hull: tuple[np.ndarray, np.ndarray] | None,
) -> list[Path]:
    """Everything into ``out_dir``: log, plots, report.md, and report.json last."""
    write_log(
        out_dir / LOG_NAME,
        plan,
        results,
        config,
        seed=seed,
        hull=hull if config.report.log_hull else None,
    )
    paths = write_plots(plan, results, out_dir)
    (out_dir / REPORT_MD).write_text(format_tables(report))
    write_json(report, out_dir / REPORT_JSON)
    return [out_dir / LOG_NAME, *paths, out_dir / REPORT_MD, out_dir / REPORT_JSON]
