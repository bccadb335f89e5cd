"""The sweep file of ``ap sweep`` (``sweep/sweep.toml``): what to train, what to vary, how to rank.

A sweep is the grid of its training seeds and hyperparameter values (every combination, in the
file's order), each trial an ``ap train`` run of the base training TOML with the trial's values put
in, certified on held-out seeds. :func:`load_sweep_config` reads and checks the file;
:func:`plan_trials` builds every trial's training configuration and checks it too, so that a bad
value fails before anything is written or any Ray process starts.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from taichi_ocean.config import ConfigError, from_dict, load_toml, read_toml, require

DEFAULT_SWEEP_PATH = Path(__file__).with_name("sweep.toml")
"""The shipped example sweep."""


@dataclass(frozen=True)
class TrialTrainConfig:
    """``[train]``: what every trial's ``ap train`` run is given."""

    envs: int
    """Environments (boats) per trial, count (``ap train --envs``)."""
    iterations: int
    """PPO iterations per trial, count: the trial budget (``ap train --iterations``)."""
    pretrain: bool
    """Run the ``[pretrain]`` behaviour cloning first (``ap train`` without ``--no-pretrain``)."""
    config: str | None = None
    """Base training TOML, relative to the sweep file (default: the shipped ``rl/train.toml``)."""
    env_config: str | None = None
    """Environment TOML, relative to the sweep file (default: the shipped ``rl/env.toml``)."""

    def __post_init__(self) -> None:
        require(self.envs >= 1, f"envs must be >= 1, got {self.envs}")
        require(self.iterations >= 1, f"iterations must be >= 1, got {self.iterations}")


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for name, value in table.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = value
    return flat


@dataclass(frozen=True)
class SearchConfig:
    """``[search]``: the grid."""

    seeds: tuple[int, ...]
    """Training seeds (``ap train --seed``); every hyperparameter combination runs with each."""
    hyperparameters: dict[str, Any] = dataclasses.field(default_factory=dict)
    """``[search.hyperparameters]``: a dotted key of the training TOML (``"ppo.learning_rate"``)
    and the list of values to try."""

    def __post_init__(self) -> None:
        require(len(self.seeds) >= 1, "seeds must list at least one training seed")
        require(len(set(self.seeds)) == len(self.seeds), f"seeds repeat: {list(self.seeds)}")
        require(
            isinstance(self.hyperparameters, dict),
            "hyperparameters must be a table of key = [values]",
        )
        # ppo.learning_rate = [...] (a table in TOML) and "ppo.learning_rate" = [...] are one key.
        object.__setattr__(self, "hyperparameters", _flatten(self.hyperparameters))
        for key, values in self.hyperparameters.items():
            require(
                isinstance(values, list) and len(values) >= 1,
                f"hyperparameter {key!r} must list at least one value, got {values!r}",
            )
            require(
                len({json.dumps(v) for v in values}) == len(values),
                f"hyperparameter {key!r} repeats a value: {values}",
            )


@dataclass(frozen=True)
class CertifyPlanConfig:
    """``[certify]``: how each trial's exported policy is certified, the ranking's measure."""

    runs: int
    """Reliability runs per certification, count (``ap certify --runs``)."""
    seeds: tuple[int, ...]
    """Held-out certification seeds; a trial's score is the mean over them."""
    reserved_seeds: tuple[int, ...]
    """Seeds the sweep may not select on (those of reported certifications); ``seeds`` must avoid
    them and the training seeds."""
    config: str | None = None
    """Scenario TOML, relative to the sweep file (default: the shipped ``certify/certify.toml``)."""

    def __post_init__(self) -> None:
        require(self.runs >= 1, f"runs must be >= 1, got {self.runs}")
        require(len(self.seeds) >= 1, "seeds must list at least one certification seed")
        require(len(set(self.seeds)) == len(self.seeds), f"seeds repeat: {list(self.seeds)}")
        clash = sorted(set(self.seeds) & set(self.reserved_seeds))
        require(
            not clash,
            f"seeds {clash} are reserved_seeds: a sweep ranked on them would select on the "
            "reported certification",
        )


@dataclass(frozen=True)
class ResourcesConfig:
    """``[resources]``: what Ray reserves for each trial."""

    cpus_per_trial: int
    """CPU cores per trial, count: Taichi's threads and the PPO update's torch threads."""
    gpus_per_trial: float
    """GPUs per trial (0: train and certify on the CPU; > 0: on CUDA, possibly a fraction)."""
    max_concurrent_trials: int
    """Trials running at once at most, count (0: as many as the cluster's resources hold)."""

    def __post_init__(self) -> None:
        require(self.cpus_per_trial >= 1, f"cpus_per_trial must be >= 1, got {self.cpus_per_trial}")
        require(
            math.isfinite(self.gpus_per_trial) and self.gpus_per_trial >= 0.0,
            f"gpus_per_trial must be >= 0, got {self.gpus_per_trial}",
        )
        require(
            self.max_concurrent_trials >= 0,
            f"max_concurrent_trials must be >= 0, got {self.max_concurrent_trials}",
        )


@dataclass(frozen=True)
class RayConfig:
    """``[ray]``: joining a cluster."""

    connect_timeout_s: float
    """Wait for a TCP connection to an explicit cluster address, s, before Ray is asked to join
    it (Ray itself retries an unreachable address for minutes)."""

    def __post_init__(self) -> None:
        require(
            self.connect_timeout_s > 0.0,
            f"connect_timeout_s must be > 0, got {self.connect_timeout_s}",
        )


@dataclass(frozen=True)
class SweepConfig:
    """Everything a sweep file holds."""

    train: TrialTrainConfig
    search: SearchConfig
    certify: CertifyPlanConfig
    resources: ResourcesConfig
    ray: RayConfig

    def __post_init__(self) -> None:
        clash = sorted(set(self.certify.seeds) & set(self.search.seeds))
        require(
            not clash,
            f"certify.seeds {clash} are also training seeds ([search] seeds): certification "
            "seeds must be held out",
        )


@dataclass(frozen=True)
class SweepFile:
    """A loaded sweep file: its configuration and the absolute paths it names."""

    path: Path
    config: SweepConfig
    train_config: Path
    """Base training TOML."""
    env_config: Path
    """Environment TOML."""
    certify_config: Path
    """Scenario TOML of the certification."""


@dataclass(frozen=True)
class Trial:
    """One point of the grid."""

    name: str
    """``trial_<index>``, zero-padded: the trial's folder and its name in Ray Tune."""
    seed: int
    """Training seed."""
    overrides: dict[str, Any]
    """Dotted training-TOML key -> value."""
    train_toml: dict[str, Any]
    """The whole training TOML of the trial (the base file's tables with ``overrides`` put in)."""


def _resolve(base: Path, value: str | None, default: Path) -> Path:
    if value is None:
        return default
    path = Path(value)
    return path if path.is_absolute() else (base.parent / path).resolve()


def load_sweep_config(path: str | Path) -> SweepFile:
    """Read and check a sweep file; relative paths in it are resolved against its folder.

    Raises:
        ConfigError: naming the file and the key (unknown keys included) on any bad value; a
            hyperparameter that is no field of the training TOML, or a named file that is missing.
    """
    from certify.scenarios import DEFAULT_CONFIG_PATH as CERTIFY_TOML
    from rl.config import DEFAULT_CONFIG_PATH as TRAIN_TOML
    from rl.env import DEFAULT_CONFIG_PATH as ENV_TOML

    path = Path(path)
    config = load_toml(SweepConfig, path)
    files = SweepFile(
        path=path.resolve(),
        config=config,
        train_config=_resolve(path, config.train.config, TRAIN_TOML),
        env_config=_resolve(path, config.train.env_config, ENV_TOML),
        certify_config=_resolve(path, config.certify.config, CERTIFY_TOML),
    )
    for key, named in (
        ("train.config", files.train_config),
        ("train.env_config", files.env_config),
        ("certify.config", files.certify_config),
    ):
        if not named.is_file():
            raise ConfigError(f"{path}: {key}: no such file {named}")
    for key in config.search.hyperparameters:
        _check_key(path, key)
    return files


def _check_key(path: Path, key: str) -> None:
    """A dotted key must name a leaf field of :class:`rl.config.TrainConfig`."""
    from rl.config import TrainConfig

    cls: Any = TrainConfig
    parts = key.split(".")
    for depth, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        where = ".".join(parts[:depth]) or "the training TOML"
        if part not in fields:
            raise ConfigError(
                f"{path}: search.hyperparameters: unknown hyperparameter {key!r} "
                f"({part!r} is not a field of {where}; valid: {', '.join(fields)})"
            )
        hint = typing.get_type_hints(cls)[part]
        last = depth == len(parts) - 1
        if dataclasses.is_dataclass(hint) != (not last):
            raise ConfigError(
                f"{path}: search.hyperparameters: unknown hyperparameter {key!r} "
                + ("(a table, not a value)" if last else f"({part!r} is a value, not a table)")
            )
        cls = hint


def _put(table: dict[str, Any], key: str, value: Any) -> None:
    *tables, leaf = key.split(".")
    for part in tables:
        table = table[part]
    table[leaf] = value


def plan_trials(sweep: SweepFile) -> list[Trial]:
    """Every trial of the grid (seeds outermost, then the hyperparameters in the file's order),
    each with its whole training configuration, checked as ``ap train`` would check it.

    Raises:
        ConfigError: a trial's training configuration is invalid (naming the trial's values), or
            ``[train] envs`` does not split into the trial's PPO mini-batches.
    """
    from rl.config import TrainConfig, runner_config
    from vessel.sim_config import load_sim_config

    base = read_toml(sweep.train_config)
    keys = list(sweep.config.search.hyperparameters)
    grid = itertools.product(
        sweep.config.search.seeds, *(sweep.config.search.hyperparameters[k] for k in keys)
    )
    combos = list(grid)
    width = len(str(len(combos) - 1))
    step_s = load_sim_config().step_s
    trials = []
    for index, (seed, *values) in enumerate(combos):
        overrides = dict(zip(keys, values))
        table = json.loads(json.dumps(base))  # a deep copy of plain TOML data
        for key, value in overrides.items():
            _put(table, key, value)
        where = f"{sweep.path}: trial {index} (seed {seed}, {overrides})"
        train_cfg = from_dict(TrainConfig, table, where)
        try:
            runner_config(train_cfg, step_s, sweep.config.train.envs)
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        trials.append(Trial(f"trial_{index:0{width}d}", int(seed), overrides, table))
    return trials


def dump_toml(data: dict[str, Any], header: str = "") -> str:
    """TOML text of plain TOML data (tables, arrays, strings, numbers, booleans; no dates).

    Comments are not kept: ``header`` (lines without ``#``) goes on top as a comment.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def scalar(value: Any) -> str:
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, int):
            return str(value)
        if isinstance(value, float):
            if math.isnan(value):
                return "nan"
            if math.isinf(value):
                return "inf" if value > 0 else "-inf"
            return repr(value)
        if isinstance(value, str):
            return json.dumps(value)  # a TOML basic string: JSON's escapes are TOML's
        if isinstance(value, list):
            return "[" + ", ".join(scalar(v) for v in value) + "]"
        if isinstance(value, dict):  # inside an array: an inline table
            return "{" + ", ".join(f"{key(k)} = {scalar(v)}" for k, v in value.items()) + "}"
        raise TypeError(f"cannot write {type(value).__name__} {value!r} as a TOML value")

    def key(name: str) -> str:
        bare = name and all(c.isalnum() or c in "-_" for c in name) and name.isascii()
        return name if bare else json.dumps(name)

    def table(data: dict[str, Any], prefix: tuple[str, ...]) -> None:
        values = {k: v for k, v in data.items() if not isinstance(v, dict)}
        tables = {k: v for k, v in data.items() if isinstance(v, dict)}
        if prefix and (values or not tables):
            lines.append(f"\n[{'.'.join(key(p) for p in prefix)}]")
        for name, value in values.items():
            lines.append(f"{key(name)} = {scalar(value)}")
        for name, sub in tables.items():
            table(sub, (*prefix, name))

    table(data, ())
    return "\n".join(lines).lstrip("\n") + "\n"
