"""The sweep file: the grid it plans, and a one-line error naming the key for each bad value; the
TOML writer against tomllib's reading of every shipped TOML."""

from __future__ import annotations

import itertools
import math
import tomllib
from pathlib import Path

import pytest

from rl.config import load_train_config
from sweep.config import DEFAULT_SWEEP_PATH, dump_toml, load_sweep_config, plan_trials
from taichi_ocean.config import ConfigError, read_toml

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "path", sorted(p.relative_to(ROOT) for p in ROOT.glob("*/**/*.toml") if ".venv" not in p.parts)
)
def test_dump_toml_writes_what_tomllib_reads_back(path):
    data = read_toml(ROOT / path)
    assert tomllib.loads(dump_toml(data, header="a header\nof two lines")) == data


def test_dump_toml_quotes_keys_and_strings_and_keeps_odd_floats():
    data = {"a.b": {"x y": 'say "hi"\n', "n": [1.0e-10, -0.0, 3]}, "t": {"inf": math.inf}}
    back = tomllib.loads(dump_toml(data))
    assert back == data and math.copysign(1.0, back["a.b"]["n"][1]) < 0


def test_the_grid_is_every_seed_and_value_in_file_order(write_sweep, tmp_path):
    path = write_sweep(
        tmp_path,
        search={
            "seeds": [3, 1],
            "hyperparameters": {"ppo.learning_rate": [1e-5, 2e-5], "ppo": {"lam": [0.9, 0.95]}},
        },
    )
    trials = plan_trials(load_sweep_config(path))
    expected = list(itertools.product([3, 1], [1e-5, 2e-5], [0.9, 0.95]))
    assert [(t.seed, t.overrides["ppo.learning_rate"], t.overrides["ppo.lam"]) for t in trials] == (
        expected
    )
    assert [t.name for t in trials] == [f"trial_{i}" for i in range(8)]
    # Each trial's training TOML is the base one with its values, and nothing else changed.
    base = read_toml(tmp_path / "train.toml")
    for trial, (_, lr, lam) in zip(trials, expected):
        written = tmp_path / f"{trial.name}.toml"
        written.write_text(dump_toml(trial.train_toml))
        cfg = load_train_config(written)
        assert (cfg.ppo.learning_rate, cfg.ppo.lam) == (lr, lam)
        assert {k: v for k, v in trial.train_toml.items() if k != "ppo"} == {
            k: v for k, v in base.items() if k != "ppo"
        }


def test_the_shipped_sweep_plans_its_eight_trials():
    sweep = load_sweep_config(DEFAULT_SWEEP_PATH)
    assert len(plan_trials(sweep)) == 8
    assert sweep.train_config.name == "train.toml" and sweep.train_config.is_file()


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        ({"train": {"epochs": 3}}, "unknown field(s) epochs"),
        ({"bogus": {"x": 1}}, "unknown field(s) bogus"),
        (
            {"search": {"hyperparameters": {"ppo.learnin_rate": [1e-5]}}},
            "unknown hyperparameter 'ppo.learnin_rate' ('learnin_rate' is not a field of ppo",
        ),
        (
            {"search": {"hyperparameters": {"learning_rate": [1e-5]}}},
            "unknown hyperparameter 'learning_rate'",
        ),
        ({"search": {"hyperparameters": {"ppo": [1]}}}, "'ppo' (a table, not a value)"),
        ({"search": {"hyperparameters": {"ppo.lam": []}}}, "'ppo.lam' must list at least one"),
        ({"search": {"seeds": [1, 1]}}, "seeds repeat"),
        ({"certify": {"seeds": [0]}}, "seeds [0] are reserved_seeds"),
        ({"certify": {"seeds": [2]}}, "certify.seeds [2] are also training seeds"),
        ({"certify": {"config": "nowhere.toml"}}, "certify.config: no such file"),
        ({"resources": {"cpus_per_trial": 0}}, "cpus_per_trial must be >= 1"),
        ({"train": {"envs": 7}}, "multiple of num_mini_batches"),
        (
            {"search": {"hyperparameters": {"ppo.learning_rate": [1e-5, 1e-12]}}},
            "trial 1 (seed 1, {'ppo.learning_rate': 1e-12}): ppo: need 0 <= min_learning_rate",
        ),
        (
            {"search": {"hyperparameters": {"network.activation": [3]}}},
            "network.activation: expected a string",
        ),
    ],
)
def test_bad_sweep_files_are_one_line_errors_naming_the_key(write_sweep, tmp_path, tables, message):
    path = write_sweep(tmp_path, **tables)
    with pytest.raises(ConfigError) as caught:
        plan_trials(load_sweep_config(path))
    text = str(caught.value)
    assert message in text and str(path) in text and "\n" not in text
