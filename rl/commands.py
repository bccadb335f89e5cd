"""``ap train``: train the control allocator with PPO on the parallel simulator (rl.train)."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.command("train")
@click.option(
    "--envs",
    "num_envs",
    type=click.IntRange(min=1),
    default=480,
    show_default=True,
    help="Environments (boats) simulated together; a multiple of the PPO mini-batch "
    "count (40 with rl/train.toml).",
)
@click.option(
    "--iterations",
    type=click.IntRange(min=1),
    default=None,
    help="PPO iterations [default: enough for [ppo] max_env_steps].",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Training TOML [default: rl/train.toml].",
)
@click.option(
    "--env-config",
    "env_config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Environment TOML [default: rl/env.toml].",
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Seed of network initialisation, action sampling and the environments.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/train"),
    show_default=True,
    help="Run directory.",
)
@click.option(
    "--resume",
    "resume_dir",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    help="Continue the run in this directory from its newest checkpoint "
    "(loaded weights-only); --out defaults to it.",
)
@click.option(
    "--arch",
    type=click.Choice(["auto", "cpu", "cuda", "vulkan"], case_sensitive=False),
    default=None,
    help="Taichi backend [default: ap's --arch].",
)
@click.option(
    "--torch-threads",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Torch CPU threads of the rollout, beside Taichi's (those come from --threads).",
)
@click.option(
    "--update-threads",
    type=click.IntRange(min=1),
    default=None,
    help="Torch CPU threads of the PPO update, while Taichi is idle [default: every "
    "core]; 1 on a machine other jobs keep busy.",
)
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@click.option(
    "--no-pretrain",
    is_flag=True,
    help="Skip the [pretrain] behaviour cloning of a fresh run (PPO from scratch).",
)
@click.pass_context
def train(
    ctx: click.Context,
    num_envs: int,
    iterations: int | None,
    config_path: Path | None,
    env_config_path: Path | None,
    seed: int,
    out_dir: Path,
    resume_dir: Path | None,
    arch: str | None,
    torch_threads: int,
    update_threads: int | None,
    no_progress: bool,
    no_pretrain: bool,
) -> None:
    """Train the control allocator with PPO (thesis section 3.5), export it to DIR/policy.

    Under torchrun (WORLD_SIZE > 1) each process is one rank of rsl_rl's data-parallel training:
    its own boats from seed SEED + rank, gradients averaged over the ranks (Gloo on the CPU, NCCL
    on one GPU per rank), and rank 0 alone writes DIR."""
    from rl import distributed
    from rl.checkpoint import CheckpointError
    from rl.train import TrainOptions
    from rl.train import train as run_training
    from taichi_ocean.config import ConfigError

    if arch is not None:
        ctx.obj.arch = arch.lower()
    try:
        where = distributed.ranks()
        if where.distributed and ctx.obj.arch != "cpu":
            distributed.pin_gpu(where.local_rank)  # before Taichi and torch open CUDA
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    ctx.obj.init_runtime()
    if resume_dir is not None and ctx.get_parameter_source("out_dir").name == "DEFAULT":
        out_dir = resume_dir
    options = TrainOptions(
        num_envs=num_envs,
        iterations=iterations,
        seed=seed,
        out_dir=out_dir,
        config_path=config_path,
        env_config_path=env_config_path,
        resume_dir=resume_dir,
        torch_threads=torch_threads,
        update_threads=update_threads,
        progress=not no_progress,
        pretrain=not no_pretrain,
    )
    try:
        summary = run_training(options)
    except (CheckpointError, ConfigError, FileExistsError, FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    if not where.main:
        return
    click.echo(
        json.dumps(
            {
                k: summary[k]
                for k in ("env_steps", "wall_time_s", "env_steps_per_s", "final_lesson")
            },
            sort_keys=True,
        )
    )
    click.echo(f"policy exported to {out_dir / 'policy'}")
