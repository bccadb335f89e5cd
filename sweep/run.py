"""The driver of ``ap sweep``: check everything, join or start a Ray cluster, run the trials with Ray
Tune, rank them by certification score.

The sweep folder::

    DIR/
      sweep.toml       the sweep file (a resume must name the same content)
      trials/<name>/   one folder per trial (sweep.trial): train.toml, train/, certify/, result.json
      tune/            Ray Tune's experiment state (what ``Tuner.restore`` resumes) and its logs
      sweep.json       the ranked table, best certification score first (written at the end)
      sweep.md         the same as a Markdown table

Every check (the sweep file, each trial's training configuration, the certification TOML, the
folder, the cluster address) runs before DIR is created, so a bad request writes nothing.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sweep.config import SweepFile, Trial, load_sweep_config, plan_trials
from sweep.trial import METRIC, RESULT_FILE, run_trial

SWEEP_FILE = "sweep.toml"
TRIALS_DIR = "trials"
TUNE_DIR = "tune"
TABLE_JSON = "sweep.json"
TABLE_MD = "sweep.md"
LOCAL = "local"
"""``ray.init`` address that starts a new local cluster whatever ``RAY_ADDRESS`` says."""


class SweepError(Exception):
    """A request ``ap sweep`` refuses, or a sweep whose trials failed: one line for the user."""


@dataclass(frozen=True)
class SweepRequest:
    """What one ``ap sweep`` invocation asks for."""

    sweep_file: Path
    out_dir: Path
    address: str | None = None
    """``None``: start a local cluster; ``auto``: Ray's own discovery (``RAY_ADDRESS``, then a
    ``ray start`` on this machine); ``host:port``: that cluster."""
    resume: bool = False
    """Continue the sweep in ``out_dir`` (Ray Tune's ``Tuner.restore``)."""
    arch: str = "auto"
    """Taichi backend of trials with GPUs (``auto`` or ``cuda``); without GPUs
    (``gpus_per_trial = 0``) trials run on the CPU."""
    verbose: int = 1
    """Ray Tune's console output (0: none)."""


def check_address(address: str | None, timeout_s: float) -> None:
    """Refuse an explicit cluster address nothing answers at within ``timeout_s``.

    ``None`` (a local cluster) passes; ``auto`` is checked at ``RAY_ADDRESS`` if that is set
    (otherwise Ray's discovery of a ``ray start`` on this machine fails fast by itself).
    """
    if address == "auto":
        address = os.environ.get("RAY_ADDRESS") or None
        if address == "auto":
            return
    if address is None:
        return
    target = address.removeprefix("ray://")  # a Ray Client address is a TCP address too
    host, sep, port = target.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise SweepError(f"--ray {address!r}: expected auto or HOST:PORT")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise SweepError(
            f"--ray {address}: no Ray cluster reachable there ({reason} within {timeout_s:g} s)"
        ) from None


def trial_spec(sweep: SweepFile, trial: Trial, out_dir: Path, arch: str) -> dict[str, Any]:
    """The plain-data description of one trial that Ray Tune passes to :func:`run_trial`."""
    cfg = sweep.config
    gpus = cfg.resources.gpus_per_trial
    return {
        "name": trial.name,
        "seed": trial.seed,
        "overrides": trial.overrides,
        "train_toml": trial.train_toml,
        "header": (
            f"Training configuration of {trial.name} of the sweep {sweep.path}, written by ap "
            f"sweep:\n{sweep.train_config} with {json.dumps(trial.overrides)}"
        ),
        "out": str(out_dir / TRIALS_DIR / trial.name),
        "envs": cfg.train.envs,
        "iterations": cfg.train.iterations,
        "pretrain": cfg.train.pretrain,
        "env_config": str(sweep.env_config),
        "certify_config": str(sweep.certify_config),
        "certify_seeds": list(cfg.certify.seeds),
        "certify_runs": cfg.certify.runs,
        "cpus": cfg.resources.cpus_per_trial,
        # Ray hides the GPUs a trial did not ask for; without one Taichi and torch run on the CPU.
        "arch": arch if gpus > 0 else "cpu",
    }


def _check_out(out: Path, sweep: SweepFile, resume: bool) -> None:
    from taichi_ocean.config import config_sha256

    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out} exists and is not a directory")
    held = out / SWEEP_FILE
    if not resume:
        if out.is_dir() and any(out.iterdir()):
            hint = "; pass --resume to continue it" if held.is_file() else ""
            raise SweepError(f"--out {out} exists and is not empty{hint}")
        return
    if not held.is_file() or not (out / TUNE_DIR).is_dir():
        raise SweepError(f"--resume: {out} holds no sweep to resume")
    if config_sha256(held) != config_sha256(sweep.path):
        raise SweepError(
            f"--resume: {sweep.path} is not the sweep file {out} was started with ({held})"
        )


def run_sweep(request: SweepRequest) -> dict[str, Any]:
    """Run (or resume) the sweep and write the ranked table; returns the table.

    Raises:
        SweepError: a refused request, or trials that failed (the table of the others is written).
        taichi_ocean.config.ConfigError: a bad sweep file or trial configuration.
    """
    sweep = load_sweep_config(request.sweep_file)
    trials = plan_trials(sweep)
    out = Path(request.out_dir).resolve()
    _check_out(out, sweep, request.resume)
    check_address(request.address, sweep.config.ray.connect_timeout_s)

    import ray

    try:
        ray.init(
            address=request.address or LOCAL,
            include_dashboard=False,
            log_to_driver=request.verbose > 0,
            configure_logging=request.verbose > 0,
        )
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = request.address or "(a local cluster)"
        raise SweepError(f"--ray {where}: {str(exc).splitlines()[0]}") from None
    try:
        _check_resources(sweep, ray.cluster_resources())
        from ray import tune

        if not request.resume:
            out.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(sweep.path, out / SWEEP_FILE)
        res = sweep.config.resources
        trainable = tune.with_resources(
            run_trial, {"cpu": res.cpus_per_trial, "gpu": res.gpus_per_trial}
        )
        if request.resume:
            tuner = tune.Tuner.restore(
                str(out / TUNE_DIR), trainable=trainable, resume_errored=True
            )
        else:
            specs = [trial_spec(sweep, t, out, request.arch) for t in trials]
            tuner = tune.Tuner(
                trainable,
                param_space={"trial": tune.grid_search(specs)},
                tune_config=tune.TuneConfig(
                    max_concurrent_trials=res.max_concurrent_trials or None,
                    reuse_actors=False,  # a fresh process (and Taichi runtime) per trial
                    trial_name_creator=lambda t: t.config["trial"]["name"],
                    trial_dirname_creator=lambda t: t.config["trial"]["name"],
                ),
                run_config=tune.RunConfig(
                    name=TUNE_DIR,
                    storage_path=str(out),
                    verbose=request.verbose,
                    failure_config=tune.FailureConfig(max_failures=0),
                ),
            )
        grid = tuner.fit()
        errors = {
            r.config["trial"]["name"]: str(r.error).strip().splitlines()[-1]
            for r in grid
            if r.error is not None
        }
    finally:
        ray.shutdown()
    table = write_table(out, trials, errors)
    missing = [row["name"] for row in table["trials"] if row["status"] != "done"]
    if missing:
        why = f" ({missing[0]}: {errors[missing[0]]})" if missing[0] in errors else ""
        raise SweepError(
            f"{len(missing)} of {len(trials)} trials failed{why}; "
            f"`ap sweep {request.sweep_file} --out {request.out_dir} --resume` runs them again"
        )
    return table


def _check_resources(sweep: SweepFile, cluster: dict[str, float]) -> None:
    """Refuse trials larger than the whole cluster (Tune would wait for them forever)."""
    res = sweep.config.resources
    for name, asked, key in (
        ("cpus_per_trial", res.cpus_per_trial, "CPU"),
        ("gpus_per_trial", res.gpus_per_trial, "GPU"),
    ):
        if asked > cluster.get(key, 0.0):
            raise SweepError(
                f"{sweep.path}: resources.{name} = {asked:g}, but the cluster has "
                f"{cluster.get(key, 0.0):g} {key}s"
            )


def _finite(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def write_table(out: Path, trials: list[Trial], errors: dict[str, str]) -> dict[str, Any]:
    """Rank the trials by certification score (best first; failed trials last) from their
    ``result.json``; write ``sweep.json`` and ``sweep.md`` (each replaced atomically)."""
    rows = []
    for trial in trials:
        path = out / TRIALS_DIR / trial.name / RESULT_FILE
        row: dict[str, Any] = {"name": trial.name, "seed": trial.seed, **trial.overrides}
        if path.is_file():
            result = json.loads(path.read_text())
            row.update(
                status="done",
                certify_score=result[METRIC],
                certify_scores=result["certify_scores"],
                certify_success_rate=result["certify_success_rate"],
                reward=_finite(result["reward"]),
                env_steps=result["env_steps"],
            )
        else:
            row.update(status="failed", error=errors.get(trial.name, "did not finish"))
        row["dir"] = f"{TRIALS_DIR}/{trial.name}"
        rows.append(row)
    rows.sort(key=lambda r: (r["status"] != "done", -r.get(METRIC, 0.0), r["name"]))
    for rank, row in enumerate(rows, start=1):
        row["rank"] = rank
    keys = sorted({k for t in trials for k in t.overrides})
    table = {"ranked_by": f"{METRIC} (mean over the held-out certification seeds)", "trials": rows}
    text = json.dumps(table, indent=2, allow_nan=False) + "\n"
    _write(out / TABLE_JSON, text)
    _write(out / TABLE_MD, format_table(rows, keys))
    return table


def format_table(rows: list[dict[str, Any]], keys: list[str]) -> str:
    """The ranked table as Markdown."""
    head = ["rank", "trial", "seed", *keys, "certify score", "reward (last iteration)", "status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        score = row.get(METRIC)
        reward = row.get("reward")
        cells = [
            str(row["rank"]),
            row["name"],
            str(row["seed"]),
            *(f"{row[k]:g}" if isinstance(row[k], float) else str(row[k]) for k in keys),
            "-" if score is None else f"{score:.2f}",
            "-" if reward is None else f"{reward:.4f}",
            row["status"],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(text)
    tmp.rename(path)


def load_table(out: Path) -> dict[str, Any]:
    """``sweep.json`` of a sweep folder."""
    return json.loads((Path(out) / TABLE_JSON).read_text())
