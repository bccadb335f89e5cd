"""A tiny sweep: 8 boats, 1 PPO iteration, no cloning; certification on one 5-waypoint test track
and 2 reliability runs. ``write_sweep(folder, **tables)`` writes it (each table updates the tiny
one's) and returns the sweep file's path."""

from __future__ import annotations

import pytest

from certify.scenarios import DEFAULT_CONFIG_PATH as CERTIFY_TOML
from rl.config import DEFAULT_CONFIG_PATH as TRAIN_TOML
from sweep.config import dump_toml
from taichi_ocean.config import read_toml

TINY = {
    "train": {"config": "train.toml", "envs": 8, "iterations": 1, "pretrain": False},
    "search": {"seeds": [1, 2], "hyperparameters": {}},
    "certify": {"config": "certify.toml", "runs": 2, "seeds": [11], "reserved_seeds": [0]},
    "resources": {"cpus_per_trial": 1, "gpus_per_trial": 0.0, "max_concurrent_trials": 1},
    "ray": {"connect_timeout_s": 2.0},
}


def _write(folder, tables):
    folder.mkdir(parents=True, exist_ok=True)
    train = read_toml(TRAIN_TOML)
    train["ppo"]["num_mini_batches"] = 2  # 8 environments in groups of 4
    (folder / "train.toml").write_text(dump_toml(train))
    cert = read_toml(CERTIFY_TOML)
    cert["tests"].update(
        angle_spans_deg=[12.0], path_disturbances=["high"], capability_cases=[], replicates=1
    )
    cert["track"]["num_waypoints"] = 5
    cert["disturbance"]["medium"]["sea_states"] = 1
    cert["disturbance"]["high"]["sea_states"] = 1
    cert["ocean"].update(size_m=64.0, resolution=64)
    cert["simulation"]["batch_size"] = 8
    (folder / "certify.toml").write_text(dump_toml(cert))
    sweep = {name: dict(table) for name, table in TINY.items()}
    for name, table in tables.items():
        sweep.setdefault(name, {}).update(table)
    path = folder / "sweep.toml"
    path.write_text(dump_toml(sweep))
    return path


@pytest.fixture
def write_sweep():
    return lambda folder, **tables: _write(folder, tables)
