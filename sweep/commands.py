"""``ap sweep``: train seeds and hyperparameters with Ray Tune, rank by certification (sweep.run)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import click


@click.command("sweep")
@click.argument("sweep_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Sweep folder [default: runs/sweep/<FILE stem>].",
)
@click.option(
    "--ray",
    "address",
    default=lambda: os.environ.get("AP_RAY_ADDRESS") or None,
    show_default="a new local cluster, or $AP_RAY_ADDRESS",
    help="Ray cluster to join: auto (RAY_ADDRESS, else a `ray start` on this machine) "
    "or HOST:PORT of its head.",
)
@click.option("--resume", is_flag=True, help="Continue the sweep in --out after a crash.")
@click.option(
    "--arch",
    type=click.Choice(["auto", "cuda"], case_sensitive=False),
    default="auto",
    show_default=True,
    help="Taichi backend of trials given GPUs ([resources] gpus_per_trial > 0); without, the CPU.",
)
@click.option("--quiet", is_flag=True, help="No Ray Tune status output.")
def sweep(
    sweep_file: Path,
    out_dir: Path | None,
    address: str | None,
    resume: bool,
    arch: str,
    quiet: bool,
) -> None:
    """Train every combination of the seeds and hyperparameters of SWEEP_FILE as an `ap train` run
    (Ray Tune trials), certify each policy on the file's held-out seeds and write the trials ranked
    by certification score to sweep.json and sweep.md. Example: sweep/sweep.toml."""
    from sweep.run import SweepError, SweepRequest, run_sweep
    from taichi_ocean.config import ConfigError

    out = out_dir if out_dir is not None else Path("runs/sweep") / sweep_file.stem
    request = SweepRequest(
        sweep_file=sweep_file,
        out_dir=out,
        address=address,
        resume=resume,
        arch=arch.lower(),
        verbose=0 if quiet else 1,
    )
    try:
        table = run_sweep(request)
    except (ConfigError, SweepError) as exc:
        raise click.ClickException(str(exc)) from None
    best = table["trials"][0]
    click.echo((out / "sweep.md").read_text(), nl=False)
    click.echo(
        json.dumps(
            {"best": best["name"], "certify_score": best["certify_score"], "out": str(out)},
            sort_keys=True,
        )
    )
