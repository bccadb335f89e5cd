"""One trial of ``ap sweep``: an ``ap train`` run, then certification of its policy on held-out seeds.

:func:`run_trial` is the Ray Tune function trainable. It runs in a process of its own (the sweep sets
``reuse_actors=False``), initialises Taichi there once, trains in-process through
:func:`rl.train.train` (reporting the training reward to Tune after every PPO iteration) and
certifies the exported policy through certify's public functions (``build_plan``, ``simulate``,
``build_report``), once per held-out seed. The last report carries ``certify_score``, the mean
score over those seeds: what the sweep ranks by. The trial folder::

    trials/<name>/
      train.toml              the trial's training configuration (the base one with its values)
      train/                  the ``ap train`` run: checkpoints, TensorBoard logs, policy/, summary
      certify/seed_<s>.json   the certification report of each held-out seed
      result.json             written last: what the trial reported (a trial with it is done)

A trial whose ``result.json`` exists reports it again instead of running (Tune restarts the trials
that were running when its driver died); one without it starts again from an empty folder.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import time
from pathlib import Path
from typing import Any

RESULT_FILE = "result.json"
"""A finished trial's metrics, written last."""
TRAIN_DIR = "train"
CERTIFY_DIR = "certify"
TRIAL_TOML = "train.toml"
FAIL_ENV = "AP_SWEEP_FAIL_TRIAL"
"""Fault injection for the resume test: a trial of this name raises before it trains."""
METRIC = "certify_score"
"""The metric the sweep ranks by."""


def run_trial(config: dict[str, Any]) -> None:
    """Ray Tune function trainable: ``config["trial"]`` is one :func:`trial_spec`."""
    from ray import tune

    spec = config["trial"]
    out = Path(spec["out"])
    done = out / RESULT_FILE
    if done.is_file():
        tune.report(json.loads(done.read_text()))
        return
    if out.exists():
        shutil.rmtree(out)  # what a killed attempt left
    out.mkdir(parents=True)
    if os.environ.get(FAIL_ENV) == spec["name"]:
        raise RuntimeError(f"{FAIL_ENV}={spec['name']}: this trial fails on purpose")
    result = train_and_certify(spec, report=lambda metrics: tune.report(metrics))
    tmp = out / f".{RESULT_FILE}.partial"
    tmp.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    tmp.rename(done)
    tune.report(result)


def train_and_certify(spec: dict[str, Any], report=None) -> dict[str, Any]:
    """Train the trial of ``spec`` in ``spec["out"]``, certify its policy, return its metrics.

    ``report(metrics)`` receives ``iteration`` and the training ``reward`` after every PPO iteration.
    """
    import torch

    from rl import runtime as rl_runtime
    from rl.train import POLICY_DIR, TrainOptions, train
    from sweep.config import dump_toml
    from taichi_ocean import runtime

    out = Path(spec["out"])
    info = runtime.init(spec["arch"], spec["cpus"])
    rl_runtime.register()  # policy paths as allocators, as cli.py does for `ap certify`
    toml = out / TRIAL_TOML
    toml.write_text(dump_toml(spec["train_toml"], header=spec["header"]))

    def on_iteration(it: int, last: dict[str, float]) -> None:
        if report is not None:
            report({"iteration": it, "reward": last["reward"], **_lessons(last)})

    started = time.perf_counter()
    summary = train(
        TrainOptions(
            num_envs=spec["envs"],
            iterations=spec["iterations"],
            seed=spec["seed"],
            out_dir=out / TRAIN_DIR,
            config_path=toml,
            env_config_path=Path(spec["env_config"]),
            torch_threads=1,
            update_threads=spec["cpus"],
            progress=False,
            pretrain=spec["pretrain"],
            on_iteration=on_iteration,
        )
    )
    train_s = time.perf_counter() - started
    torch.set_num_threads(1)  # certify's setting beside Taichi (certify/commands.py)
    started = time.perf_counter()
    reports = certify_policy(
        out / TRAIN_DIR / POLICY_DIR,
        Path(spec["certify_config"]),
        spec["certify_seeds"],
        spec["certify_runs"],
        out / CERTIFY_DIR,
        info.arch,
    )
    scores = {str(seed): float(r["score"]) for seed, r in reports.items()}
    return {
        "name": spec["name"],
        "seed": spec["seed"],
        "overrides": spec["overrides"],
        METRIC: statistics.fmean(scores.values()),
        "certify_scores": scores,
        "certify_tiers": {str(seed): int(r["tier"]) for seed, r in reports.items()},
        "certify_success_rate": {
            str(seed): float(r["reliability"]["success_rate"]) for seed, r in reports.items()
        },
        "reward": summary["last_iteration"].get("reward", float("nan")),
        "iteration": summary["iterations"] - 1,
        "env_steps": summary["env_steps"],
        "train_s": round(train_s, 1),
        "certify_s": round(time.perf_counter() - started, 1),
        "arch": info.arch,
    }


def _lessons(last: dict[str, float]) -> dict[str, float]:
    return {k: last[k] for k in ("episode_length", "wind_lesson", "angle_lesson") if k in last}


def certify_policy(
    policy: Path,
    config_path: Path,
    seeds: list[int],
    runs: int,
    out_dir: Path,
    arch: str,
) -> dict[int, dict[str, Any]]:
    """Certify the exported policy at ``policy`` once per seed, as ``ap certify --allocator policy
    --seed s --runs runs --config config_path`` scores it; each report goes to
    ``out_dir/seed_<s>.json`` (no plots, no MCAP log) and is returned by seed."""
    from autopilot.config import load_autopilot_config
    from autopilot.logs.mcap_log import software_versions
    from certify import report as rep
    from certify.runner import simulate
    from certify.scenarios import build_plan, load_certify_config
    from vessel.config import load_boat_config

    config = load_certify_config(config_path)
    boat = load_boat_config()
    end = load_autopilot_config().end
    out_dir.mkdir(parents=True, exist_ok=True)
    reports = {}
    for seed in seeds:
        plan = build_plan(config, seed, boat.top_speed_ms, len(boat.drives), runs=runs)
        results = simulate(plan, config, str(policy), end, boat=boat)
        report = rep.build_report(
            plan,
            results,
            config,
            allocator=str(policy),
            seed=seed,
            arch=arch,
            versions=software_versions(),
        )
        rep.write_json(report, out_dir / f"seed_{seed}.json")
        reports[seed] = report
    return reports
