"""Export of the trained allocator, and its torch runtime.

rsl_rl's own exports (``OnPolicyRunner.export_policy_to_jit`` / ``_onnx``) are batch-of-one with the
recurrent state inside the TorchScript module, which suits one boat but not certification's
thousands. :func:`export_policy` therefore writes the actor as :class:`RecurrentPolicy`, a small
torch module with the LSTM state as explicit inputs and outputs, batched over boats::

    (obs (B, n_obs), h (L, B, H), c (L, B, H)) -> (mean action (B, n_act), h', c')

in the files of :mod:`autopilot.control.allocators.learned` (weights, ONNX, ``policy.json``), which
``ap train`` writes into the run directory. :func:`load_exported_policy` reads them back for the
torch backend: the weights with ``torch.load(weights_only=True)`` (tensors and strings only: nothing
in it can run code), rebuilt into :class:`RecurrentPolicy`. This module imports nothing from rsl_rl.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from torch import nn

from autopilot.config import PidConfig
from autopilot.control.actions import INCREMENT, RESIDUAL
from autopilot.control.allocator import ObservationScales, observation_names
from autopilot.control.allocators.learned import (
    FORMAT,
    METADATA_FILE,
    ONNX_FILE,
    WEIGHTS_FILE,
    Policy,
    PolicyFileError,
    load_policy,
    observation_layout,
    parse_metadata,
)
from rl.config import OBS_NORMALIZER_EPS
from taichi_ocean.units import deg_to_rad

ACTION_MEANINGS = {
    INCREMENT: "per drive (rpm, angle) increments in [-1, 1] x slew rate x decision period",
    RESIDUAL: "per drive (rpm, angle) corrections tanh(a) x residual limits of the teacher's command",
}
"""The readable ``actions`` entry of the metadata, per ``action_mode``."""

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "swish": nn.SiLU,
    "silu": nn.SiLU,
    "elu": nn.ELU,
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
}


class RecurrentPolicy(nn.Module):
    """The actor of rsl_rl's ``RNNModel`` (obs -> normaliser -> LSTM -> MLP -> Gaussian mean),
    state explicit.

    Args:
        num_obs, num_actions: input and output widths.
        hidden_dims: MLP widths after the LSTM.
        activation: MLP activation name (``swish`` as in ``rl/train.toml``).
        rnn_hidden_dim, rnn_num_layers: the LSTM.
        normaliser_eps: None without observation normalisation; else rsl_rl's
            ``EmpiricalNormalization`` with this eps, frozen: obs -> (obs - mean) / (std + eps),
            with ``obs_mean`` and ``obs_std`` (1, num_obs) buffers that the weights and the ONNX
            export carry.
    """

    def __init__(
        self,
        num_obs: int,
        num_actions: int,
        hidden_dims: list[int],
        activation: str,
        rnn_hidden_dim: int,
        rnn_num_layers: int,
        normaliser_eps: float | None = None,
    ) -> None:
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(
                f"unsupported activation {activation!r}; valid: {', '.join(_ACTIVATIONS)}"
            )
        self.normaliser_eps = normaliser_eps
        if normaliser_eps is not None:
            self.register_buffer("obs_mean", torch.zeros(1, num_obs))
            self.register_buffer("obs_std", torch.ones(1, num_obs))
        self.rnn = nn.LSTM(num_obs, rnn_hidden_dim, rnn_num_layers)
        layers: list[nn.Module] = []
        width = rnn_hidden_dim
        for hidden in hidden_dims:  # the layout of rsl_rl.modules.MLP: Linear, act, ..., Linear
            layers += [nn.Linear(width, hidden), _ACTIVATIONS[activation]()]
            width = hidden
        layers.append(nn.Linear(width, num_actions))
        self.mlp = nn.Sequential(*layers)

    def forward(
        self, obs: torch.Tensor, h: torch.Tensor, c: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One decision for B boats: (actions (B, n_act), h', c'), h and c of shape (L, B, H)."""
        if self.normaliser_eps is not None:
            obs = (obs - self.obs_mean) / (self.obs_std + self.normaliser_eps)
        x, (h_out, c_out) = self.rnn(obs.unsqueeze(0), (h, c))
        return self.mlp(x.squeeze(0)), h_out, c_out


def actor_to_policy_state(actor_state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Rename an rsl_rl ``RNNModel`` actor state dict to :class:`RecurrentPolicy`'s names.

    rsl_rl keeps the LSTM under ``rnn.rnn.*`` and the MLP under ``mlp.*``; the Gaussian's std
    carries no inference weights. An ``EmpiricalNormalization`` (``obs_normalization = true``)
    gives its running mean and std as ``obs_mean`` and ``obs_std``; its variance and count only
    update it in training.
    """
    out: dict[str, torch.Tensor] = {}
    for name, tensor in actor_state.items():
        if name.startswith("rnn.rnn."):
            out["rnn." + name[len("rnn.rnn.") :]] = tensor
        elif name.startswith("mlp."):
            out[name] = tensor
        elif name in ("obs_normalizer._mean", "obs_normalizer._std"):
            out["obs_" + name[len("obs_normalizer._") :]] = tensor
    return out


def policy_metadata(
    train_config,
    n_drives: int,
    decision_period_s: float,
    boat_name: str,
    extra: dict[str, Any] | None = None,
    scales: ObservationScales | None = None,
    regulator: PidConfig | None = None,
) -> dict[str, Any]:
    """The metadata every exported file carries (network shape, observation layout, rates).

    ``scales`` are those the policy was trained with (default: ``[observation]`` of the shipped
    ``rl/env.toml``); the observation layout names every input column with its scale.
    ``regulator`` is the PID it was trained behind (``rl.env.AllocatorEnv.autopilot_config``),
    which it then runs behind; None records none (the shipped regulator applies).
    """
    if scales is None:
        from rl.env import load_env_config

        scales = load_env_config().observation
    names = observation_names(n_drives, scales)
    net = train_config.network
    meta = {
        "format": FORMAT,
        "num_obs": len(names),
        "num_actions": 2 * n_drives,
        "n_drives": n_drives,
        "observation": names,
        "observation_scales": asdict(scales),
        "action_mode": train_config.action.mode,
        "actions": ACTION_MEANINGS[train_config.action.mode],
        "hidden_dims": list(net.hidden_dims),
        "activation": net.activation,
        "rnn_type": net.rnn_type,
        "rnn_hidden_dim": net.rnn_hidden_dim,
        "rnn_num_layers": net.rnn_num_layers,
        "decision_period_s": decision_period_s,
        "boat": boat_name,
        "reward_law": train_config.reward_law,
    }
    if net.obs_normalization:  # the frozen normaliser's eps; absent: no normaliser
        meta["obs_normalizer_eps"] = OBS_NORMALIZER_EPS
    if regulator is not None:
        meta["regulator"] = asdict(regulator)
    if train_config.action.residual:
        action = train_config.action
        meta["residual"] = {
            "teacher": action.teacher,
            "max_rpm": action.max_rpm_residual,
            "max_angle_rad": deg_to_rad(action.max_angle_residual_deg),
        }
    meta.update(extra or {})
    return meta


def build_policy(metadata: Mapping[str, Any]) -> RecurrentPolicy:
    """An untrained :class:`RecurrentPolicy` of the shape ``metadata`` describes."""
    if metadata.get("rnn_type") != "lstm":
        raise ValueError(f"only LSTM policies are exported, got {metadata.get('rnn_type')!r}")
    return RecurrentPolicy(
        int(metadata["num_obs"]),
        int(metadata["num_actions"]),
        [int(h) for h in metadata["hidden_dims"]],
        str(metadata["activation"]),
        int(metadata["rnn_hidden_dim"]),
        int(metadata["rnn_num_layers"]),
        None
        if metadata.get("obs_normalizer_eps") is None
        else float(metadata["obs_normalizer_eps"]),
    )


def export_policy(
    actor_state: Mapping[str, torch.Tensor], metadata: dict[str, Any], out_dir: str | Path
) -> dict[str, Path]:
    """Write the weights and ONNX files of a trained actor, and its metadata, into ``out_dir``.

    Args:
        actor_state: the rsl_rl actor's state dict (``runner.alg.get_policy().state_dict()`` or a
            checkpoint's ``actor_state_dict``).
        metadata: from :func:`policy_metadata`.
        out_dir: created if needed.

    Returns:
        File role (``weights``, ``onnx``, ``metadata``) -> path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    policy = build_policy(metadata)
    state = actor_to_policy_state(actor_state)
    if ("obs_mean" in state) != (policy.normaliser_eps is not None):
        raise ValueError(
            "the actor "
            + ("has" if "obs_mean" in state else "has no")
            + " observation normaliser but the metadata says obs_normalization = "
            + ("true" if policy.normaliser_eps is not None else "false")
            + " ([network] of the training TOML): export it with the configuration it was "
            "trained with"
        )
    policy.load_state_dict(state, strict=True)
    policy.eval()
    text = json.dumps(metadata, sort_keys=True)
    paths = {
        "weights": out / WEIGHTS_FILE,
        "onnx": out / ONNX_FILE,
        "metadata": out / METADATA_FILE,
    }
    torch.save(
        {
            "format": FORMAT,
            "metadata": text,
            "state_dict": {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()},
        },
        paths["weights"],
    )
    _export_onnx(policy, metadata, paths["onnx"], text)
    paths["metadata"].write_text(json.dumps(metadata, sort_keys=True, indent=2) + "\n")
    return paths


def _export_onnx(
    policy: RecurrentPolicy, metadata: Mapping[str, Any], path: Path, text: str
) -> None:
    """ONNX with a dynamic batch axis; the metadata goes into the model's metadata_props."""
    import onnx

    layers, hidden = int(metadata["rnn_num_layers"]), int(metadata["rnn_hidden_dim"])
    batch = 2  # not 1, so that no batch-of-one specialisation is traced in
    dummy = (
        torch.zeros(batch, int(metadata["num_obs"])),
        torch.zeros(layers, batch, hidden),
        torch.zeros(layers, batch, hidden),
    )
    torch.onnx.export(
        policy,
        dummy,
        str(path),
        input_names=["obs", "h_in", "c_in"],
        output_names=["actions", "h_out", "c_out"],
        opset_version=18,
        dynamic_axes={
            "obs": {0: "batch"},
            "h_in": {1: "batch"},
            "c_in": {1: "batch"},
            "actions": {0: "batch"},
            "h_out": {1: "batch"},
            "c_out": {1: "batch"},
        },
        dynamo=False,
    )
    model = onnx.load(str(path))
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_FILE, text
    onnx.save(model, str(path))


# --- loading ---------------------------------------------------------------------------------


class _TorchPolicy:
    """A :class:`RecurrentPolicy` rebuilt from its weights, on ``device``."""

    def __init__(
        self,
        module: RecurrentPolicy,
        metadata: dict[str, Any],
        scales: ObservationScales,
        device: torch.device | str,
    ) -> None:
        self.module = module.to(device).eval()
        self.metadata = metadata
        self.scales = scales

    def __call__(self, obs, h, c):
        with torch.inference_mode():
            return self.module(obs, h, c)


def _load_weights(path: Path, device) -> _TorchPolicy:
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise PolicyFileError(
            f"{path}: refused: it holds pickled objects other than tensors "
            f"and plain containers ({exc})"
        ) from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile) as exc:
        raise PolicyFileError(f"{path}: not a readable policy file ({exc})") from None
    if not isinstance(data, dict) or not {"format", "metadata", "state_dict"} <= set(data):
        raise PolicyFileError(
            f"{path}: not an ap policy weights file (expected the keys format, "
            "metadata, state_dict)"
        )
    meta = parse_metadata(path, data["metadata"])
    scales = observation_layout(path, meta)
    state = data["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise PolicyFileError(f"{path}: state_dict must map names to tensors")
    for name, tensor in state.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise PolicyFileError(f"{path}: {name} holds non-finite values (NaN or Inf)")
    try:
        policy = build_policy(meta)
        policy.load_state_dict(state, strict=True)
    except (KeyError, ValueError, RuntimeError) as exc:
        raise PolicyFileError(
            f"{path}: the weights do not fit the network the metadata describes ({exc})"
        ) from None
    return _TorchPolicy(policy, meta, scales, device)


def load_weights_file(path: Path, device: torch.device | str = "cpu") -> Policy:
    """Read a ``policy_weights.pt`` for the torch backend, weights only.

    Raises:
        PolicyFileError: not a zip archive, a TorchScript archive (it could run code), pickled
            objects other than tensors and plain containers, or weights that do not fit.
    """
    if not zipfile.is_zipfile(path):
        raise PolicyFileError(f"{path}: corrupt or foreign file (torch files are zip archives)")
    with zipfile.ZipFile(path) as archive:
        if any("/code/" in name for name in archive.namelist()):  # TorchScript source
            raise PolicyFileError(
                f"{path}: a TorchScript archive, which ap does not load (it could run code); "
                f"give the policy directory, its {WEIGHTS_FILE} or its {ONNX_FILE}"
            )
    return _load_weights(path, device)


def load_exported_policy(path: str | Path, device: torch.device | str = "cpu") -> Policy:
    """Load an exported policy on the torch backend: a policy directory, ``policy.json``,
    ``*.onnx`` or ``*.pt`` (:func:`autopilot.control.allocators.learned.load_policy` with
    :func:`load_weights_file`): a directory loads its weights.

    Raises:
        PolicyFileError: naming the file and the problem, among them an observation layout other
            than the one this code builds.
    """
    return load_policy(path, device, load_weights_file)
