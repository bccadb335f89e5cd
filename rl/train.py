"""The training driver of ``ap train``: rsl_rl's OnPolicyRunner (PPO) over :class:`rl.env.AllocatorEnv`.

A run directory holds everything a run produces::

    DIR/
      model_<it>.pt          rsl_rl checkpoints (every ``[runner] save_interval`` iterations + last)
      events.out.tfevents.*  TensorBoard logs (rsl_rl's writer: losses, reward terms, lessons, fps)
      train.toml, env.toml   the configuration the run used (copied, for reproduction)
      policy/                the exported allocator (rl.export: weights, ONNX, metadata)
      training_summary.json  steps, wall time, machine, final lessons, last reward and length

A fresh run first clones the ``[pretrain]`` teacher allocator into the actor (:mod:`rl.pretrain`,
``Pretrain/*`` in TensorBoard, ``pretrain`` in the summary); PPO then continues from those weights.
A fresh residual run (``[action] mode = "residual"``) instead zeroes the actor's output layer, so
that its mean action is zero and the policy drives as the teacher it corrects
(:func:`start_as_teacher`).
``--resume DIR`` continues from the newest checkpoint of DIR through the weights-only loader
(:func:`rl.checkpoint.load_runner`), restoring the decay schedule's and the curriculum's progress.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import re
import shutil
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from rl import checkpoint, distributed
from rl.config import (
    DEFAULT_CONFIG_PATH,
    TrainConfig,
    load_train_config,
    num_iterations,
    runner_config,
)
from rl.env import DEFAULT_CONFIG_PATH as DEFAULT_ENV_CONFIG_PATH
from rl.env import AllocatorEnv, load_env_config, training_regulator
from rl.export import export_policy, policy_metadata
from rl.pretrain import pretrain
from rl.schedule import SCHEDULE_STEPS_KEY
from vessel.sim_config import load_sim_config

SUMMARY_FILE = "training_summary.json"
POLICY_DIR = "policy"
_CHECKPOINT = re.compile(r"model_(\d+)\.pt$")


@dataclass(frozen=True)
class TrainOptions:
    """What one ``ap train`` invocation asks for."""

    num_envs: int
    """Environments (boats) stepped together; a multiple of the PPO mini-batch count."""
    iterations: int | None
    """PPO iterations to run; ``None``: enough for ``[ppo] max_env_steps``."""
    seed: int
    """Seeds torch (network init, action sampling) and the environment."""
    out_dir: Path
    """Run directory (created; must not hold a previous run unless it is the resume directory)."""
    config_path: Path | None = None
    """Training TOML (default ``rl/train.toml``)."""
    env_config_path: Path | None = None
    """Environment TOML (default ``rl/env.toml``)."""
    resume_dir: Path | None = None
    """Continue from the newest checkpoint of this run directory."""
    torch_threads: int = 1
    """Torch CPU threads of the rollout, beside Taichi's pool (one: OpenMP threads competing with
    Taichi slow both down, DEVELOPERS.md)."""
    update_threads: int | None = None
    """Torch CPU threads of the PPO update, while Taichi is idle; ``None``: every core. On a machine
    that other jobs keep busy, 1 avoids OpenMP's stalls when a thread is descheduled."""
    progress: bool = True
    """Show the tqdm progress bar (stderr)."""
    pretrain: bool = True
    """Run the ``[pretrain]`` behaviour cloning (if enabled there) at the start of a fresh run."""
    on_iteration: Callable[[int, dict[str, float]], None] | None = None
    """Called after every PPO iteration with its number (0-based, counting resumed ones) and the
    figures of the progress bar (``reward``, ``episode_length``, lessons, ``steps_per_s``): how
    ``ap sweep`` reports the training reward to Ray Tune."""


def latest_checkpoint(run_dir: Path) -> Path:
    """The ``model_<it>.pt`` with the highest iteration in ``run_dir``."""
    found = [
        (int(m.group(1)), p)
        for p in Path(run_dir).glob("model_*.pt")
        if (m := _CHECKPOINT.search(p.name))
    ]
    if not found:
        raise FileNotFoundError(f"{run_dir}: no checkpoint (model_<iteration>.pt) to resume from")
    return max(found)[1]


def _machine() -> dict[str, Any]:
    from importlib.metadata import version

    def ver(name: str) -> str:
        try:
            return version(name)
        except Exception:  # noqa: BLE001 - a missing distribution is just "unknown"
            return "unknown"

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or "unknown",
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "taichi": ver("taichi"),
        "rsl_rl": ver("rsl-rl-lib"),
    }


class _Progress:
    """tqdm bar over iterations, fed by the rsl_rl logger (whose console block is silenced)."""

    def __init__(
        self,
        runner,
        env: AllocatorEnv,
        total: int,
        enabled: bool,
        on_iteration: Callable[[int, dict[str, float]], None] | None = None,
    ) -> None:
        from tqdm import tqdm

        self.env = env
        self.on_iteration = on_iteration
        self.logger = runner.logger
        self.bar = tqdm(
            total=total, unit="it", desc="ap train", disable=not enabled, dynamic_ncols=True
        )
        self.last: dict[str, float] = {}
        original = self.logger.log

        def log(*args: Any, **kwargs: Any) -> None:
            with contextlib.redirect_stdout(io.StringIO()):
                original(*args, **kwargs)
            self._update(kwargs["collect_time"] + kwargs["learn_time"])
            if self.on_iteration is not None:
                self.on_iteration(int(kwargs["it"]), dict(self.last))

        self.logger.log = log

    def _update(self, iteration_s: float) -> None:
        logger, env = self.logger, self.env
        rollout = env.num_envs * logger.cfg["num_steps_per_env"]
        self.last = {
            "reward": statistics.mean(logger.rewbuffer) if logger.rewbuffer else float("nan"),
            "episode_length": statistics.mean(logger.lenbuffer)
            if logger.lenbuffer
            else float("nan"),
            "wind_lesson": int(env.curriculum.wind_lesson.max()),
            "angle_lesson": int(env.curriculum.angle_lesson.max()),
            "steps_per_s": rollout / max(iteration_s, 1e-9),
        }
        self.bar.set_postfix(
            rew=f"{self.last['reward']:.3f}",
            len=f"{self.last['episode_length']:.0f}",
            lesson=f"{self.last['wind_lesson']}/{self.last['angle_lesson']}",
            sps=f"{self.last['steps_per_s']:.0f}",
            refresh=False,
        )
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def train(options: TrainOptions) -> dict[str, Any]:
    """Run PPO training and export the policy; returns the training summary (also in the run dir).

    Raises:
        FileExistsError: ``out_dir`` already holds checkpoints of another run.
        rl.checkpoint.CheckpointError: a resume checkpoint that is corrupt, tampered or foreign.
        ValueError: a bad number of environments or iterations.

    Under ``torchrun`` (``WORLD_SIZE`` > 1, :mod:`rl.distributed`) every rank runs this with the same
    options: rank r simulates its own ``num_envs`` boats from seed ``seed + r``, the PPO update
    averages the gradients over the ranks, and only rank 0 writes the run directory (it alone
    clones the teacher; learning starts from its weights on every rank).
    """
    started = time.perf_counter()
    where = distributed.ranks()
    out = Path(options.out_dir)
    if options.iterations is not None and options.iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {options.iterations}")
    resume = None
    if options.resume_dir is not None:
        resume = latest_checkpoint(Path(options.resume_dir))
    if any(out.glob("model_*.pt")) and (
        options.resume_dir is None or out.resolve() != Path(options.resume_dir).resolve()
    ):
        raise FileExistsError(
            f"{out} already holds a training run; pick a new --out or --resume it"
        )
    train_cfg = load_train_config(options.config_path)
    env_cfg = load_env_config(options.env_config_path)

    # The decision period is the closed loop's control period, one simulator step (rl.env):
    # checked against the env below, known here so bad requests fail before the simulator builds.
    update_threads = options.update_threads or os.cpu_count() or 1
    cfg = runner_config(
        train_cfg, load_sim_config().step_s, options.num_envs, update_threads=update_threads
    )
    torch.set_num_threads(options.torch_threads)
    seed = options.seed + where.rank  # each rank its own boats, tracks and action noise
    torch.manual_seed(seed)
    env = AllocatorEnv(options.num_envs, seed=seed, train_config=train_cfg, env_config=env_cfg)
    env.world_size = where.world_size
    if env.step_dt != load_sim_config().step_s:
        raise RuntimeError(
            f"the environment decides every {env.step_dt} s, the runner config "
            f"assumed {load_sim_config().step_s} s"
        )
    if where.main:
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(options.config_path or DEFAULT_CONFIG_PATH, out / "train.toml")
        shutil.copyfile(options.env_config_path or DEFAULT_ENV_CONFIG_PATH, out / "env.toml")
    log_dir = str(out) if where.main else None  # rsl_rl logs and saves on rank 0 only
    runner = distributed.Runner(env, cfg, log_dir=log_dir, device=str(env.device))
    try:
        return _train(
            options, runner, env, train_cfg, env_cfg, resume, update_threads, where, started
        )
    finally:
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def _train(
    options: TrainOptions,
    runner,
    env: AllocatorEnv,
    train_cfg: TrainConfig,
    env_cfg,
    resume: Path | None,
    update_threads: int,
    where: distributed.Ranks,
    started_s: float,
) -> dict[str, Any]:
    out = Path(options.out_dir)
    start_steps = 0
    if resume is not None:
        checkpoint.load_runner(runner, resume)
        runner.current_learning_iteration += 1  # the saved iteration is complete
        start_steps = int(runner.alg.env_steps)
        env.total_env_steps = start_steps
    cloned = None
    if resume is None and options.pretrain and train_cfg.pretrain.enabled and where.main:
        cloned = _behaviour_clone(runner, env, train_cfg, options.seed, out, update_threads)
    if resume is None and train_cfg.action.residual:
        start_as_teacher(runner.alg.actor)
    iterations = options.iterations or max(
        1,
        num_iterations(train_cfg, env.num_envs * where.world_size)
        - runner.current_learning_iteration,
    )

    progress = _Progress(
        runner, env, iterations, options.progress and where.main, options.on_iteration
    )
    started = time.perf_counter()
    earlier = _earlier_cost(resume)
    try:
        runner.learn(
            num_learning_iterations=iterations,
            init_at_random_ep_len=train_cfg.runner.random_episode_start,
        )
    finally:
        progress.close()
    wall_s = time.perf_counter() - started
    steps = int(runner.alg.env_steps)
    summary_ranks = {
        "world_size": where.world_size,
        "rank": where.rank,
        "seeds": [options.seed + r for r in range(where.world_size)],
    }
    if not where.main:
        return {"env_steps": steps, "distributed": summary_ranks}

    # Everything the policy cost from scratch: PPO's steps, the cloning's, and every run before a
    # resume; wall time from this process's start (simulator build and kernel compiles included).
    cloning_steps = int(cloned["env_steps"]) if cloned else 0
    cost = {
        "env_steps_total": steps + cloning_steps + earlier["cloning_env_steps"],
        "cloning_env_steps": cloning_steps + earlier["cloning_env_steps"],
        "wall_time_from_scratch_s": round(
            earlier["wall_time_from_scratch_s"] + time.perf_counter() - started_s, 1
        ),
    }
    meta = policy_metadata(
        train_cfg,
        env.limits.n_drives,
        env.step_dt,
        env.boat.name,
        {"seed": options.seed, "env_steps": int(runner.alg.env_steps), **cost},
        scales=env_cfg.observation,
        regulator=env.autopilot_config.pid,
    )
    export_policy(runner.alg.get_policy().state_dict(), meta, out / POLICY_DIR)
    summary = {
        "env_steps": steps,
        "env_steps_this_run": steps - start_steps,
        "iterations": runner.current_learning_iteration + 1,
        "num_envs": env.num_envs,
        "seed": options.seed,
        "distributed": summary_ranks,
        "wall_time_s": round(wall_s, 1),
        **cost,
        "env_steps_per_s": round((steps - start_steps) / max(wall_s, 1e-9), 1),
        "peak_rss_mib": _peak_rss_mib(),
        "torch_threads": {"rollout": options.torch_threads, "update": update_threads},
        "resumed_from": str(resume) if resume is not None else None,
        "pretrain": cloned,
        "decision_period_s": env.step_dt,
        "final_lesson": {
            "wind": train_cfg.curriculum.max_wind_speed_kn.names[
                int(env.curriculum.wind_lesson.max())
            ],
            "angle": train_cfg.curriculum.spawn_angle_span_deg.names[
                int(env.curriculum.angle_lesson.max())
            ],
        },
        "last_iteration": progress.last,
        "machine": _machine(),
        "config_sha256": _input_hashes(options),
    }
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary


def _earlier_cost(resume: Path | None) -> dict[str, float]:
    """The cloning steps and wall time from scratch of the run a resume continues (its
    ``training_summary.json``; zeros for a fresh run or a run that wrote none)."""
    cost = {"cloning_env_steps": 0, "wall_time_from_scratch_s": 0.0}
    if resume is None:
        return cost
    summary = Path(resume).parent / SUMMARY_FILE
    if summary.is_file():
        saved = json.loads(summary.read_text())
        for key in cost:
            cost[key] = type(cost[key])(saved.get(key, cost[key]))
    return cost


def start_as_teacher(actor: torch.nn.Module) -> None:
    """Zero the weights and bias of the actor's output layer (the last ``Linear`` of its MLP):
    its mean action is then exactly 0 for every input, which a residual policy maps to its
    teacher's command. The layers before it keep their random initialisation, so the first
    gradients reach them through the output layer as it grows."""
    layers = [m for m in actor.mlp.modules() if isinstance(m, torch.nn.Linear)]
    if not layers:
        raise ValueError("the actor has no linear output layer to zero")
    with torch.no_grad():
        layers[-1].weight.zero_()
        layers[-1].bias.zero_()


def _behaviour_clone(
    runner, env: AllocatorEnv, train_cfg: TrainConfig, seed: int, out: Path, fit_threads: int
) -> dict[str, Any]:
    """Clone ``[pretrain] teacher`` into the runner's actor (rl.pretrain); losses per epoch go to
    TensorBoard (``Pretrain/*``), one line to stderr, and the summary is returned."""
    from torch.utils.tensorboard import SummaryWriter

    cfg = train_cfg.pretrain
    writer = SummaryWriter(log_dir=str(out)) if train_cfg.runner.logger == "tensorboard" else None

    def on_epoch(epoch: int, actor_loss: float, critic_loss: float | None) -> None:
        if writer is not None:
            writer.add_scalar("Pretrain/actor_loss", actor_loss, epoch)
            if critic_loss is not None:
                writer.add_scalar("Pretrain/critic_loss", critic_loss, epoch)

    try:
        summary = pretrain(
            env,
            runner.alg.actor,
            runner.alg.critic,
            cfg,
            train_cfg.ppo.gamma,
            seed,
            fit_threads=fit_threads,
            on_epoch=on_epoch,
        )
    finally:
        if writer is not None:
            writer.close()
    critic = summary["critic_loss"]
    print(
        f"ap train: behaviour cloning of {cfg.teacher!r} on {summary['env_steps']} env-steps "
        f"({summary['collect_s']} s collecting, {summary['fit_s']} s fitting): actor loss "
        f"{summary['actor_loss_first_epoch']:.4g} -> {summary['actor_loss']:.4g}"
        + (f", critic loss {critic:.4g}" if critic is not None else ""),
        file=sys.stderr,
    )
    return summary


def export_checkpoint(
    path: str | Path,
    out_dir: str | Path,
    config_path: Path | None = None,
    seed: int | None = None,
    env_config_path: Path | None = None,
) -> dict[str, Path]:
    """Export the actor of an rsl_rl checkpoint (read weights-only, validated) to ``out_dir``.

    For a run stopped before its end: ``ap train`` exports the final policy itself. The observation
    scales come from ``env_config_path``, by default the ``env.toml`` the run copied beside its
    checkpoints (the shipped one if there is none).
    """
    from autopilot.config import load_autopilot_config
    from vessel.config import load_boat_config

    data = checkpoint.read_checkpoint(path, require=(checkpoint.ACTOR,))
    boat = load_boat_config()
    extra = {"env_steps": int(data.get(SCHEDULE_STEPS_KEY, 0)), "checkpoint": Path(path).name}
    if seed is not None:
        extra["seed"] = seed
    if env_config_path is None and (Path(path).parent / "env.toml").is_file():
        env_config_path = Path(path).parent / "env.toml"
    train_cfg = load_train_config(config_path)
    regulator = training_regulator(train_cfg, boat, load_autopilot_config()).pid
    meta = policy_metadata(
        train_cfg,
        len(boat.drives),
        load_sim_config().step_s,
        boat.name,
        extra,
        scales=load_env_config(env_config_path).observation,
        regulator=regulator,
    )
    return export_policy(data[checkpoint.ACTOR], meta, out_dir)


def _input_hashes(options: TrainOptions) -> dict[str, str]:
    """sha256 of every configuration the run read, parsed (:func:`taichi_ocean.config.config_sha256`:
    comments do not count): the plant is part of what was trained, and so are the allocators (the
    cloning teacher's constants)."""
    from autopilot.config import DEFAULT_CONFIG_PATH as AUTOPILOT_TOML
    from autopilot.control.allocator import DEFAULT_CONFIG_PATH as ALLOCATORS_TOML
    from taichi_ocean.config import config_sha256
    from vessel.config import DEFAULT_BOAT_TOML
    from vessel.sim_config import DEFAULT_SIM_TOML

    files = {
        "train": options.config_path or DEFAULT_CONFIG_PATH,
        "env": options.env_config_path or DEFAULT_ENV_CONFIG_PATH,
        "boat": DEFAULT_BOAT_TOML,
        "sim": DEFAULT_SIM_TOML,
        "autopilot": AUTOPILOT_TOML,
        "allocators": ALLOCATORS_TOML,
    }
    return {name: config_sha256(path) for name, path in files.items()}


def _peak_rss_mib() -> float:
    """Peak resident memory of this process, MiB (Linux ru_maxrss is in KiB)."""
    import resource

    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)
