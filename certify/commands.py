"""``ap review`` (metrics and plots of an MCAP run log) and ``ap certify`` (the certification)."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import click


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


@click.command()
@click.argument("log", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Directory for metrics.json and the PNG plots [default: <LOG stem>_review "
    "beside the log].",
)
@click.option("--no-plots", is_flag=True, help="Metrics only.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON.")
def review(log: Path, out: Path | None, no_plots: bool, as_json: bool) -> None:
    """Per-run metrics (mean/max |CTE|, velocity %, waypoints passed, end condition) and the
    trajectory and CTE plots of LOG, from the log alone. A truncated log (killed writer) is read
    up to its last complete chunk, with a warning."""
    from certify.review import LogError
    from certify.review import review as run_review

    try:
        result = run_review(log, out, plots=not no_plots)
    except LogError as exc:
        raise click.ClickException(str(exc)) from None
    if result.log.truncated:
        reason = f" ({result.log.problem})" if result.log.problem else ""
        click.echo(
            f"warning: {log} is truncated{reason}; read {result.log.messages} messages up "
            f"to the last complete chunk",
            err=True,
        )
    damage = result.log.damage_record()
    if damage["regions"]:
        lost = damage["lost_messages"]
        click.echo(
            f"warning: {log} is damaged: skipped {len(damage['regions'])} region(s), "
            f"{damage['skipped_bytes']} of {damage['file_bytes']} bytes "
            f"({100 * damage['skipped_bytes'] / damage['file_bytes']:.2f} %); "
            + (f"{lost} messages lost" if lost is not None else "messages lost: unknown")
            + f"; read {result.log.messages} messages",
            err=True,
        )
    if result.log.unknown_channel:
        click.echo(
            f"warning: {result.log.unknown_channel} messages of channels whose definition was "
            "lost with a damaged chunk",
            err=True,
        )
    if result.log.skipped:
        click.echo(f"warning: skipped {result.log.skipped} malformed messages", err=True)
    if as_json:
        click.echo(json.dumps([asdict(m) for m in result.metrics], indent=2, allow_nan=False))
    else:
        click.echo(
            f"{'run':>6} {'samples':>8} {'time s':>8} {'mean|CTE| m':>12} "
            f"{'max|CTE| m':>11} {'velocity %':>11} {'wp passed':>10}  end"
        )
        for m in result.metrics:
            click.echo(
                f"{m.run_id:>6} {m.samples:>8} {m.duration_s:>8.1f} "
                f"{_fmt(m.cte_mean_m, '.3f'):>12} {_fmt(m.cte_max_m, '.2f'):>11} "
                f"{_fmt(m.velocity_pct, '.2f'):>11} {m.waypoints_passed:>10}  "
                f"{m.end_condition}"
            )
        click.echo(f"metrics: {result.metrics_path}")
        if result.plots:
            click.echo(f"plots: {len(result.plots)} PNG files in {result.metrics_path.parent}")


def _replace_dir(tmp: Path, out: Path) -> None:
    """Move the finished ``tmp`` directory to ``out``, replacing an old one."""
    import shutil

    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old)


@click.command()
@click.option(
    "--runs",
    type=click.IntRange(min=1),
    default=None,
    help="Random tracks of the reliability test [default: certify.toml, 12000].",
)
@click.option(
    "--allocator",
    default="pid",
    show_default=True,
    help="Control allocator: pid, pseudoinverse, damped, nn, or the path of a trained policy.",
)
@click.option(
    "--target-speed",
    "target_speed_kn",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="v_target in knots [default: the boat's top speed].",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random draw.")
@click.option(
    "--arch",
    type=click.Choice(["auto", "cpu", "cuda", "vulkan"], case_sensitive=False),
    default=None,
    help="Taichi backend [default: ap's --arch].",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("out/certify"),
    show_default=True,
    help="Output directory DIR.",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Scenario TOML [default: certify/certify.toml].",
)
@click.option("--force", is_flag=True, help="Replace DIR if it exists.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@click.option(
    "--ray",
    "ray_address",
    is_flag=False,
    flag_value="",
    default=None,
    metavar="[ADDRESS]",
    help="Run the plan in shards on a Ray cluster: host:port, auto (the cluster of this machine), "
    "or none: $AP_RAY_ADDRESS, $RAY_ADDRESS, else a new local cluster.",
)
@click.option(
    "--shards",
    type=click.IntRange(min=1),
    default=None,
    help="Shards of lanes with --ray [default: as many as workers fit in the cluster].",
)
@click.option(
    "--matrix",
    "matrix_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="A matrix TOML (allocators x boats x target speeds x seeds, certify/matrix.py): one "
    "combined table; its allocators, seeds, speeds and runs replace those options.",
)
@click.option(
    "--compare",
    "compare",
    default=None,
    metavar="A,B[,C...]",
    help="Certify these allocators on the same plans over --seeds seeds (a matrix, "
    "certify/matrix.py): one table, with McNemar's paired test of their reliability.",
)
@click.option(
    "--seeds",
    "num_seeds",
    type=click.IntRange(min=1),
    default=None,
    help="With --compare: the seeds --seed, --seed + 1, ... [default: 1].",
)
@click.pass_context
def certify(
    ctx: click.Context,
    runs: int | None,
    allocator: str,
    target_speed_kn: float | None,
    seed: int,
    arch: str | None,
    out: Path,
    config_path: Path | None,
    force: bool,
    no_progress: bool,
    ray_address: str | None,
    shards: int | None,
    matrix_path: Path | None,
    compare: str | None,
    num_seeds: int | None,
) -> None:
    """Certify an allocator as thesis chapter 4 and sec. 5.4 do: path driving on three test tracks
    (Table 4.1), capability losses L1-L5 (Table 4.5), reliability on random tracks (sec. 4.3),
    score and tier. Writes report.json, report.md, PNG plots and an MCAP log of the test runs to
    DIR (atomically: a failed run leaves no DIR behind). With --ray the runs are simulated in
    shards on Ray actors and merged into the same report."""
    import resource
    import shutil
    import sys
    import time

    import numpy as np
    from tqdm import tqdm

    from autopilot.config import load_autopilot_config
    from autopilot.control.allocator import make_allocator
    from autopilot.logs.mcap_log import software_versions
    from certify import report as rep
    from certify.distributed import ShardError
    from certify.scenarios import build_plan, load_certify_config
    from taichi_ocean.config import ConfigError
    from taichi_ocean.units import knots_to_ms
    from vessel.config import load_boat_config

    matrix = _comparison(ctx, compare, num_seeds, matrix_path, seed, runs, target_speed_kn)
    try:
        config = load_certify_config(config_path)
        boat = load_boat_config()
        end_config = load_autopilot_config().end
        if matrix_path is not None or matrix is not None:
            from certify.matrix import load_matrix

            matrix = matrix or load_matrix(matrix_path)
            boats = [load_boat_config(b) for b in matrix.boats] or [boat]
            for b in boats:
                for name in matrix.allocators:
                    make_allocator(name, b, device="cpu", num_boats=1)
        else:
            make_allocator(allocator, boat, device="cpu", num_boats=1)
    except (ConfigError, ValueError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    target = knots_to_ms(target_speed_kn) if target_speed_kn is not None else boat.top_speed_ms
    if out.exists() and not out.is_dir():
        raise click.ClickException(f"--out {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise click.ClickException(
            f"--out {out} exists and is not empty; pass --force to replace it"
        )
    tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
    try:
        tmp.mkdir(parents=True)
    except OSError as exc:
        raise click.ClickException(
            f"cannot write the report to {out}: {exc.strerror or exc}"
        ) from None

    if matrix is not None:
        try:
            if arch is not None:
                ctx.obj.arch = arch.lower()
            text = _matrix(
                ctx, matrix, boats, config, end_config, tmp, ray_address, shards, no_progress
            )
            _replace_dir(tmp, out)
        except BaseException as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(exc, (ConfigError, ValueError, ShardError)):
                raise click.ClickException(str(exc)) from None
            raise
        click.echo(text)
        click.echo(f"matrix: {out / 'matrix.json'}")
        return
    try:
        if arch is not None:
            ctx.obj.arch = arch.lower()
        plan = build_plan(config, seed, target, len(boat.drives), runs=runs)
        bar = tqdm(
            total=plan.num_runs, unit="run", file=sys.stderr, disable=no_progress, desc="certify"
        )
        with bar:
            if ray_address is None:
                results, run_arch, threads, shard_records = _local(
                    ctx, plan, config, allocator, end_config, boat, bar
                )
                code = "in place"
            else:
                results, run_arch, threads, shard_records, code = _sharded(
                    ctx, ray_address, shards, plan, config, allocator, end_config, boat, bar
                )
        for note in results.notes:
            click.echo(f"note: {note}", err=True)
        report = rep.build_report(
            plan,
            results,
            config,
            allocator=allocator,
            seed=seed,
            arch=run_arch,
            versions=software_versions(),
            execution=rep.execution_record(shard_records, code),
        )
        hull = (results.hull.vertices - np.asarray(boat.cg_m), results.hull.faces)
        rep.write_outputs(tmp, report, plan, results, config, seed=seed, hull=hull)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: kB
        timing = {
            "wall_s": results.wall_s,
            "runs": plan.num_runs,
            "batch_size": results.batch_size,
            "control_steps": results.control_steps,
            "boat_steps_per_s": results.batch_size * results.control_steps / results.wall_s,
            "run_steps_per_s": results.run_steps / results.wall_s,
            "peak_rss_bytes": peak,
            "arch": run_arch,
            "threads": threads,
            "shards": len(shard_records),
            "started_unix_s": time.time() - results.wall_s,
        }
        (tmp / "timing.json").write_text(json.dumps(timing, indent=2, sort_keys=True) + "\n")
        _replace_dir(tmp, out)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, (ConfigError, ValueError, ShardError)):
            raise click.ClickException(str(exc)) from None
        raise
    click.echo(rep.format_tables(report))
    click.echo(
        f"simulated {plan.num_runs} runs in {results.wall_s:.1f} s: "
        f"{timing['boat_steps_per_s']:.0f} boat-steps/s of {results.batch_size} boats "
        f"({timing['run_steps_per_s']:.0f} in runs), peak memory {peak / 2**30:.2f} GiB"
    )
    click.echo(f"report: {out / rep.REPORT_JSON}")


def _local(ctx, plan, config, allocator, end_config, boat, bar, info=None):
    """The plan in this process: (results, arch, threads, one shard record)."""
    import platform

    from certify.runner import simulate

    info = info or ctx.obj.init_runtime()
    if info.arch == "cpu":
        import torch

        # Taichi's thread pool does the parallel work; torch's OpenMP threads spinning beside
        # it make the small per-step torch ops ~20x and the fused step 1.4x slower (4021 boats).
        torch.set_num_threads(1)
    results = simulate(plan, config, allocator, end_config, boat=boat, progress=bar)
    shard = {
        "lanes": [0, results.lanes - 1],
        "runs": plan.num_runs,
        "node": platform.node(),
        "ip": "",
        "host": platform.node(),
        "arch": info.arch,
        "batch_size": results.batch_size,
        "control_steps": results.control_steps,
        "attempts": 1,
    }
    return results, info.arch, info.threads, [shard]


def _sharded(ctx, address, shards, plan, config, allocator, end_config, boat, bar):
    """The plan in shards on a Ray cluster: (results, arch, threads per worker, shard records,
    how the workers got the code)."""
    import time

    from certify.distributed import connect, resolve_address, run_sharded

    address = resolve_address(address or None)
    threads = ctx.obj.threads or 1
    start = time.perf_counter()
    with connect(address) as shipped:
        results, records = run_sharded(
            plan,
            config,
            allocator,
            end_config,
            boat=boat,
            arch=ctx.obj.arch,
            threads=threads,
            shards=shards,
            setup=getattr(ctx.obj, "worker_setup", ()),
            progress=bar,
        )
    results.wall_s = time.perf_counter() - start
    archs = sorted({r["arch"] for r in records})
    return results, "+".join(archs), threads, records, "shipped" if shipped else "in place"


def _comparison(ctx, compare, num_seeds, matrix_path, seed, runs, target_speed_kn):
    """The matrix of ``--compare A,B --seeds N`` (None without --compare); a click error for
    options that do not go with it."""
    from click.core import ParameterSource

    from certify.matrix import MatrixConfig

    if compare is None:
        if num_seeds is not None:
            raise click.UsageError("--seeds goes with --compare A,B (the allocators to compare)")
        return None
    if matrix_path is not None:
        raise click.UsageError(
            "--compare and --matrix exclude each other: a matrix file names "
            "its own allocators and seeds"
        )
    if ctx.get_parameter_source("allocator") is not ParameterSource.DEFAULT:
        raise click.UsageError("--compare names the allocators; leave out --allocator")
    names = tuple(name.strip() for name in compare.split(","))
    if len(names) < 2 or not all(names) or len(set(names)) != len(names):
        raise click.UsageError(
            f"--compare needs two or more different allocators separated by commas, got {compare!r}"
        )
    try:
        return MatrixConfig(
            allocators=names,
            seeds=tuple(range(seed, seed + (num_seeds or 1))),
            target_speeds_kn=() if target_speed_kn is None else (target_speed_kn,),
            runs=runs,
        )
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None


def _matrix(ctx, matrix, boats, config, end_config, tmp, ray_address, shards, no_progress):
    """Every cell of ``matrix`` into ``tmp`` (cells/*/report.json, matrix.json, matrix.md)."""
    import contextlib
    import re
    import sys

    from tqdm import tqdm

    from autopilot.logs.mcap_log import software_versions
    from autopilot.sim.end_conditions import EndReason
    from certify import report as rep
    from certify.matrix import (
        MATRIX_JSON,
        MATRIX_MD,
        format_matrix,
        format_paired,
        paired,
        summarise,
    )
    from certify.scenarios import KIND_RELIABILITY, build_plan
    from taichi_ocean.units import knots_to_ms, ms_to_knots

    plans = []
    for boat in boats:
        speeds = [knots_to_ms(v) for v in matrix.target_speeds_kn] or [boat.top_speed_ms]
        for speed in speeds:
            for seed in matrix.seeds:
                plan = build_plan(config, seed, speed, len(boat.drives), runs=matrix.runs)
                plans.append((boat, seed, plan))
    total = sum(p.num_runs for _, _, p in plans) * len(matrix.allocators)
    cells = []
    shipped: dict = {}
    with contextlib.ExitStack() as stack:
        bar = stack.enter_context(
            tqdm(total=total, unit="run", file=sys.stderr, disable=no_progress, desc="matrix")
        )
        if ray_address is not None:
            from certify.distributed import connect, resolve_address, run_sharded

            shipped = stack.enter_context(connect(resolve_address(ray_address or None)))
        else:
            info = ctx.obj.init_runtime()
            if info.arch == "cpu":
                import torch

                torch.set_num_threads(1)  # beside Taichi's pool, as a single certification
        for boat, seed, plan in plans:
            for allocator in matrix.allocators:
                if ray_address is not None:
                    results, records = run_sharded(
                        plan,
                        config,
                        allocator,
                        end_config,
                        boat=boat,
                        arch=ctx.obj.arch,
                        threads=ctx.obj.threads or 1,
                        shards=shards,
                        setup=getattr(ctx.obj, "worker_setup", ()),
                        progress=bar,
                    )
                    run_arch = "+".join(sorted({r["arch"] for r in records}))
                else:
                    results, run_arch, _, records = _local(
                        ctx, plan, config, allocator, end_config, boat, bar, info=info
                    )
                report = rep.build_report(
                    plan,
                    results,
                    config,
                    allocator=allocator,
                    seed=seed,
                    arch=run_arch,
                    versions=software_versions(),
                    execution=rep.execution_record(
                        records, "shipped" if ray_address is not None and shipped else "in place"
                    ),
                )
                speed_kn = round(ms_to_knots(plan.target_speed_ms), 3)
                name = re.sub(
                    r"[^A-Za-z0-9.-]+", "_", f"{boat.name}_{speed_kn:g}kn_{allocator}_seed{seed}"
                )
                cell_dir = tmp / "cells" / name
                cell_dir.mkdir(parents=True)
                rep.write_json(report, cell_dir / rep.REPORT_JSON)
                cells.append(
                    {
                        "boat": boat.source or boat.name,
                        "target_speed_kn": speed_kn,
                        "allocator": allocator,
                        "seed": seed,
                        "report": report,
                        "cell": f"cells/{name}",
                        "finished_runs": results.reason[plan.indices(KIND_RELIABILITY)]
                        == int(EndReason.FINISHED),
                    }
                )
    rows = summarise(cells)
    pairs = paired(cells)
    summary = {
        "rows": rows,
        "paired": pairs,
        "cells": [
            {k: v for k, v in c.items() if k not in ("report", "finished_runs")} for c in cells
        ],
    }
    (tmp / MATRIX_JSON).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    text = format_matrix(rows) + ("\n" + format_paired(pairs) if pairs else "")
    (tmp / MATRIX_MD).write_text(text)
    return text
