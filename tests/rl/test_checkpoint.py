"""The safe checkpoint loader: weights only, validated; tampered, corrupt and foreign files refused."""

from __future__ import annotations

import dataclasses
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from rl.checkpoint import CheckpointError, CheckpointWarning, load_policy, read_checkpoint
from rl.config import load_train_config, runner_config

CFG = load_train_config()
OBS = TensorDict({"policy": torch.zeros(4, 3)}, batch_size=[4])
GROUPS = {"actor": ["policy"], "critic": ["policy"]}


def _models(rnn_hidden_dim: int = CFG.network.rnn_hidden_dim):
    """Actor and critic exactly as OnPolicyRunner builds them from our runner config."""
    cfg = dataclasses.replace(
        CFG, network=dataclasses.replace(CFG.network, rnn_hidden_dim=rnn_hidden_dim)
    )
    rc = runner_config(cfg, step_dt=0.1)
    actor_cls, actor_cfg = resolve_class(rc["actor"])
    critic_cls, critic_cfg = resolve_class(rc["critic"])
    return (
        actor_cls(OBS, GROUPS, "actor", 2, **actor_cfg),
        critic_cls(OBS, GROUPS, "critic", 1, **critic_cfg),
    )


def _saved(tmp_path: Path, name: str = "model.pt", **overrides) -> Path:
    """A checkpoint laid out as OnPolicyRunner.save writes it (PPO.save + iter + infos)."""
    torch.manual_seed(0)
    actor, critic = _models()
    optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=3e-4)
    loss = actor(OBS).square().sum() + critic(OBS).square().sum()
    loss.backward()
    optimizer.step()
    data = {
        "actor_state_dict": actor.state_dict(),
        "critic_state_dict": critic.state_dict(),
        "optimizer_state_dict": optimizer.state_dict(),
        "iter": 7,
        "infos": None,
    }
    data.update(overrides)
    path = tmp_path / name
    torch.save(data, path)
    return path


class Payload:
    """Unpickling this object creates a directory: a stand-in for code hidden in a checkpoint."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.mkdir, (str(self.marker),)


def test_valid_checkpoint_loads_the_actor_weights(tmp_path):
    path = _saved(tmp_path)
    data = read_checkpoint(path, require=("actor_state_dict", "critic_state_dict"))
    assert data["iter"] == 7
    actor, _ = _models()
    load_policy(path, actor)
    for name, value in actor.state_dict().items():
        torch.testing.assert_close(value, data["actor_state_dict"][name], rtol=0, atol=0)


def test_tampered_checkpoint_is_refused_and_its_code_never_runs(tmp_path):
    marker = tmp_path / "payload-ran"
    path = _saved(tmp_path, infos={"note": Payload(marker)})
    with pytest.raises(CheckpointError, match="refused: it holds pickled objects"):
        read_checkpoint(path)
    assert not marker.exists()
    actor, _ = _models()
    with pytest.raises(CheckpointError, match="refused"):
        load_policy(path, actor)
    assert not marker.exists()
    # Control: the payload is live; the loader OnPolicyRunner.load uses would have run it.
    torch.load(path, weights_only=False)
    assert marker.is_dir()


def test_random_bytes_are_not_a_checkpoint(tmp_path):
    path = tmp_path / "noise.pt"
    path.write_bytes(np.random.default_rng(5).bytes(4096))
    with pytest.raises(CheckpointError, match="not a torch checkpoint"):
        read_checkpoint(path)


def test_a_zip_of_something_else_is_not_a_checkpoint(tmp_path):
    path = tmp_path / "other.pt"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("readme.txt", "not a model")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        read_checkpoint(path)


def test_a_truncated_checkpoint_is_refused(tmp_path):
    whole = _saved(tmp_path).read_bytes()
    path = tmp_path / "cut.pt"
    path.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(CheckpointError, match="torch checkpoint"):
        read_checkpoint(path)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        read_checkpoint(tmp_path / "absent.pt")


def test_a_different_network_shape_is_refused(tmp_path):
    small_actor, small_critic = _models(rnn_hidden_dim=32)
    path = _saved(
        tmp_path,
        actor_state_dict=small_actor.state_dict(),
        critic_state_dict=small_critic.state_dict(),
    )
    actor, _ = _models()
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    # the LSTM feeds the MLP: its first layer is the first entry that differs
    with pytest.raises(
        CheckpointError,
        match=r"\['mlp.0.weight'\] has shape \(196, 32\) in the "
        r"checkpoint, the model expects \(196, 64\)",
    ):
        load_policy(path, actor)
    for name, value in actor.state_dict().items():  # nothing was half-loaded
        torch.testing.assert_close(value, before[name], rtol=0, atol=0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_weights_are_refused(tmp_path, bad):
    actor, _ = _models()
    state = actor.state_dict()
    name = "mlp.0.weight"
    state[name] = state[name].clone()
    state[name].view(-1)[3] = bad
    path = _saved(tmp_path, actor_state_dict=state)
    with pytest.raises(CheckpointError, match=r"non-finite value\(s\)"):
        read_checkpoint(path)


def test_non_finite_optimizer_state_is_refused(tmp_path):
    path = _saved(tmp_path)
    data = torch.load(path, weights_only=True)
    data["optimizer_state_dict"]["param_groups"][0]["lr"] = float("inf")
    torch.save(data, path)
    with pytest.raises(CheckpointError, match="lr.*not finite"):
        read_checkpoint(path)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.pop("actor_state_dict"), "missing key"),
        (lambda d: d.update({3: d["actor_state_dict"]}), "top-level keys must be strings"),
        (lambda d: d.update(counter=float("nan")), "counter is not finite"),
        (
            lambda d: d.update(counters={"rnd": torch.tensor([1.0, float("inf")])}),
            r"counters\['rnd'\] holds 1 non-finite",
        ),
        (lambda d: d["actor_state_dict"].update({"extra": "text"}), "must be a tensor"),
        (lambda d: d.update(iter=-1), "non-negative integer"),
    ],
)
def test_wrong_layouts_name_the_problem(tmp_path, mutate, message):
    path = _saved(tmp_path)
    data = torch.load(path, weights_only=True)
    mutate(data)
    torch.save(data, path)
    with pytest.raises(CheckpointError, match=message):
        read_checkpoint(path)


def test_an_extra_plain_entry_of_a_newer_rsl_rl_is_kept_with_a_warning(tmp_path):
    # rsl_rl 5.5.2 added a plain counter to PPO.save; a later release may add a nested one.
    path = _saved(tmp_path, rnd_update_counter=12, logger_meta={"run": "a", "sizes": [1, 2.5]})
    with pytest.warns(CheckpointWarning, match="logger_meta, rnd_update_counter"):
        data = read_checkpoint(path)
    assert data["rnd_update_counter"] == 12
    assert data["logger_meta"] == {"run": "a", "sizes": [1, 2.5]}
    actor, _ = _models()
    with pytest.warns(CheckpointWarning):
        load_policy(path, actor)
    for name, value in actor.state_dict().items():
        torch.testing.assert_close(value, data["actor_state_dict"][name], rtol=0, atol=0)


def test_pickled_code_in_an_extra_entry_is_refused_unrun(tmp_path):
    marker = tmp_path / "payload-ran"
    path = _saved(tmp_path, rnd_update_counter=Payload(marker))
    with pytest.raises(CheckpointError, match="refused: it holds pickled objects"):
        read_checkpoint(path)
    assert not marker.exists()


def test_a_bare_tensor_is_not_a_checkpoint(tmp_path):
    path = tmp_path / "tensor.pt"
    torch.save(torch.ones(3), path)
    with pytest.raises(CheckpointError, match="a checkpoint is a dict"):
        read_checkpoint(path)
