"""``ap review``: metrics and plots of an MCAP run log (certification or drive loop)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import click


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


@click.command()
@click.argument("log", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Directory for metrics.json and the PNG plots [default: <LOG stem>_review "
                   "beside the log].")
@click.option("--no-plots", is_flag=True, help="Metrics only.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON.")
def review(log: Path, out: Path | None, no_plots: bool, as_json: bool) -> None:
    """Per-run metrics (mean/max |CTE|, velocity %, waypoints passed, end condition) and the
    trajectory and CTE plots of LOG, from the log alone. A truncated log (killed writer) is read
    up to its last complete chunk, with a warning."""
    from certify.review import LogError, review as run_review

    try:
        result = run_review(log, out, plots=not no_plots)
    except LogError as exc:
        raise click.ClickException(str(exc)) from None
    if result.log.truncated:
        reason = f" ({result.log.problem})" if result.log.problem else ""
        click.echo(f"warning: {log} is truncated{reason}; read {result.log.messages} messages up "
                   f"to the last complete chunk", err=True)
    if result.log.skipped:
        click.echo(f"warning: skipped {result.log.skipped} malformed messages", err=True)
    if as_json:
        click.echo(json.dumps([asdict(m) for m in result.metrics], indent=2))
    else:
        click.echo(f"{'run':>6} {'samples':>8} {'time s':>8} {'mean|CTE| m':>12} "
                   f"{'max|CTE| m':>11} {'velocity %':>11} {'wp passed':>10}  end")
        for m in result.metrics:
            click.echo(f"{m.run_id:>6} {m.samples:>8} {m.duration_s:>8.1f} "
                       f"{_fmt(m.cte_mean_m, '.3f'):>12} {_fmt(m.cte_max_m, '.2f'):>11} "
                       f"{_fmt(m.velocity_pct, '.2f'):>11} {m.waypoints_passed:>10}  "
                       f"{m.end_condition}")
        click.echo(f"metrics: {result.metrics_path}")
        if result.plots:
            click.echo(f"plots: {len(result.plots)} PNG files in {result.metrics_path.parent}")
