"""Export of the trained allocator and the ``nn`` allocator that runs it without the training stack.

rsl_rl's own exports (``OnPolicyRunner.export_policy_to_jit`` / ``_onnx``) are batch-of-one with the
recurrent state inside the TorchScript module, which suits one boat but not certification's
thousands. :func:`export_policy` therefore writes the actor as :class:`RecurrentPolicy`, a small
torch module with the LSTM state as explicit inputs and outputs, batched over boats::

    (obs (B, n_obs), h (L, B, H), c (L, B, H)) -> (mean action (B, n_act), h', c')

in two self-contained files, each carrying the same metadata (observation layout, decision
period, network shape, boat), and ``policy.json`` beside them, written by ``ap train`` into the run
directory:

* ``policy_weights.pt``: the state dict plus the metadata, read with ``torch.load(weights_only=True)``
  (tensors and strings only: nothing in it can run code) and rebuilt into :class:`RecurrentPolicy`;
  the default backend of the ``nn`` allocator;
* ``policy.onnx``: ONNX with a dynamic batch axis (metadata in the model's metadata_props), run by
  ONNX Runtime on the CPU; a batch of one serves the drive loop.

:class:`PolicyAllocator` is the ``nn`` allocator of :mod:`autopilot.control.allocator`'s registry
(:func:`register`, which the composition root ``cli.py`` calls): it builds the normalised observation
(sec. 3.5.2 plus the capability and boat-motion blocks, with the scales the policy records), runs
the policy with a per-boat LSTM state, and maps the actions to commands exactly as
the training environment does (:mod:`rl.actions`). Only torch (and onnxruntime for ``.onnx``) is
needed: this module imports nothing from rsl_rl.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import zipfile
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from autopilot.config import PidConfig
from autopilot.control.allocator import (
    POLICY_ALLOCATOR,
    Allocator,
    AllocatorObservation,
    ObservationScales,
    normalised_observation,
    observation_names,
    register_allocator,
)
from rl.actions import ActionMapping

if TYPE_CHECKING:
    from vessel.config import BoatConfig

FORMAT = "ap-recurrent-policy/1"
"""Format tag in every exported file's metadata."""
WEIGHTS_FILE = "policy_weights.pt"
ONNX_FILE = "policy.onnx"
METADATA_FILE = "policy.json"
"""Names of the exported files inside a policy directory (``policy.json`` is a readable copy)."""

DEFAULT_POLICY_DIR = Path(__file__).with_name("policies")
"""The shipped trained allocator (``ap certify --allocator nn``)."""

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "swish": nn.SiLU,
    "silu": nn.SiLU,
    "elu": nn.ELU,
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
}


class PolicyFileError(ValueError):
    """An exported policy file is missing, corrupt, foreign, or does not fit the boat."""


class RecurrentPolicy(nn.Module):
    """The actor of rsl_rl's ``RNNModel`` (obs -> LSTM -> MLP -> Gaussian mean), state explicit.

    Args:
        num_obs, num_actions: input and output widths.
        hidden_dims: MLP widths after the LSTM.
        activation: MLP activation name (``swish`` as in ``rl/train.toml``).
        rnn_hidden_dim, rnn_num_layers: the LSTM.
    """

    def __init__(
        self,
        num_obs: int,
        num_actions: int,
        hidden_dims: list[int],
        activation: str,
        rnn_hidden_dim: int,
        rnn_num_layers: int,
    ) -> None:
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(
                f"unsupported activation {activation!r}; valid: {', '.join(_ACTIVATIONS)}"
            )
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
        x, (h_out, c_out) = self.rnn(obs.unsqueeze(0), (h, c))
        return self.mlp(x.squeeze(0)), h_out, c_out


def actor_to_policy_state(actor_state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Rename an rsl_rl ``RNNModel`` actor state dict to :class:`RecurrentPolicy`'s names.

    rsl_rl keeps the LSTM under ``rnn.rnn.*`` and the MLP under ``mlp.*``; the Gaussian's std and
    the (identity) observation normaliser carry no inference weights. A normaliser with weights is
    refused (``obs_normalization = false`` in ``rl/train.toml``).
    """
    out: dict[str, torch.Tensor] = {}
    for name, tensor in actor_state.items():
        if name.startswith("rnn.rnn."):
            out["rnn." + name[len("rnn.rnn.") :]] = tensor
        elif name.startswith("mlp."):
            out[name] = tensor
        elif name.startswith("obs_normalizer."):
            raise ValueError(
                "exporting a policy with observation normalisation is not supported "
                "(rl/train.toml: obs_normalization = false)"
            )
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
        "actions": "per drive (rpm, angle) increments in [-1, 1] x slew rate x decision period",
        "hidden_dims": list(net.hidden_dims),
        "activation": net.activation,
        "rnn_type": net.rnn_type,
        "rnn_hidden_dim": net.rnn_hidden_dim,
        "rnn_num_layers": net.rnn_num_layers,
        "decision_period_s": decision_period_s,
        "boat": boat_name,
    }
    if regulator is not None:
        meta["regulator"] = asdict(regulator)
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
    policy.load_state_dict(actor_to_policy_state(actor_state), strict=True)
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


class _TorchBackend:
    """A :class:`RecurrentPolicy` rebuilt from its weights, on ``device``."""

    def __init__(self, module, metadata: dict[str, Any], device: torch.device | str) -> None:
        self.module = module.to(device).eval()
        self.metadata = metadata

    def __call__(self, obs, h, c):
        with torch.inference_mode():
            return self.module(obs, h, c)


class _OnnxBackend:
    """An ONNX Runtime session on the CPU; tensors go to the host and back."""

    def __init__(self, session, metadata: dict[str, Any]) -> None:
        self.session = session
        self.metadata = metadata

    def __call__(self, obs, h, c):
        device = obs.device
        feeds = {
            "obs": obs.detach().cpu().float().numpy(),
            "h_in": h.cpu().numpy(),
            "c_in": c.cpu().numpy(),
        }
        actions, h_out, c_out = self.session.run(None, feeds)
        return tuple(torch.from_numpy(a).to(device) for a in (actions, h_out, c_out))


def _parse_metadata(path: Path, text: str | bytes) -> dict[str, Any]:
    try:
        meta = json.loads(text)
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{path}: unreadable policy metadata ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyFileError(
            f"{path}: not an ap policy export (format "
            f"{meta.get('format') if isinstance(meta, dict) else meta!r}, "
            f"expected {FORMAT!r}); export one with `ap train` or rl.export"
        )
    return meta


def _load_weights(path: Path, device) -> _TorchBackend:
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
    meta = _parse_metadata(path, data["metadata"])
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
    return _TorchBackend(policy, meta, device)


def _load_onnx(path: Path) -> _OnnxBackend:
    try:
        import onnxruntime as ort
    except ImportError:  # pragma: no cover - onnxruntime is a project dependency
        raise PolicyFileError(
            f"{path}: running an ONNX policy needs onnxruntime (pip install onnxruntime)"
        ) from None
    try:
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own Fail/InvalidGraph/... types
        raise PolicyFileError(
            f"{path}: not a readable ONNX model ({type(exc).__name__}: {str(exc).splitlines()[0]})"
        ) from None
    props = session.get_modelmeta().custom_metadata_map
    if METADATA_FILE not in props:
        raise PolicyFileError(
            f"{path}: an ONNX model without ap policy metadata (export it with "
            "`ap train` or rl.export)"
        )
    return _OnnxBackend(session, _parse_metadata(path, props[METADATA_FILE]))


def load_exported_policy(path: str | Path, device: torch.device | str = "cpu"):
    """Load an exported policy: a policy directory, ``policy.json``, ``*.onnx`` or ``*.pt``.

    A directory (or its ``policy.json``) loads ``policy_weights.pt``; a ``.pt`` file is read as a
    weights file (weights only).

    Returns:
        A callable ``(obs, h, c) -> (actions, h, c)`` with a ``metadata`` dict and the observation
        ``scales`` it was trained with.

    Raises:
        PolicyFileError: naming the file and the problem, among them an observation layout other
            than the one this code builds (:func:`observation_layout`).
    """
    path = Path(path)
    if path.is_dir() or path.name == METADATA_FILE:
        path = (path if path.is_dir() else path.parent) / WEIGHTS_FILE
    if not path.is_file():
        raise PolicyFileError(f"{path}: policy file not found")
    if path.suffix == ".onnx":
        return _checked(path, _load_onnx(path))
    if path.suffix != ".pt":
        raise PolicyFileError(
            f"{path}: unknown policy file type {path.suffix!r}; expected a "
            "policy directory, policy.json, .pt or .onnx"
        )
    if not zipfile.is_zipfile(path):
        raise PolicyFileError(f"{path}: corrupt or foreign file (torch files are zip archives)")
    with zipfile.ZipFile(path) as archive:
        if any("/code/" in name for name in archive.namelist()):  # TorchScript source
            raise PolicyFileError(
                f"{path}: a TorchScript archive, which ap does not load (it could run code); "
                f"give the policy directory, its {WEIGHTS_FILE} or its {ONNX_FILE}"
            )
    return _checked(path, _load_weights(path, device))


def _checked(path: Path, backend):
    """``backend`` with its observation ``scales`` set, once its layout is this code's."""
    backend.scales = observation_layout(path, backend.metadata)
    return backend


def observation_layout(path: str | Path, metadata: Mapping[str, Any]) -> ObservationScales:
    """The observation scales of an exported policy, once its layout is the one this code builds.

    Raises:
        PolicyFileError: the recorded layout (``observation`` names) differs from
            :func:`autopilot.control.allocator.observation_names` for the policy's drives and scales, e.g.
            a policy trained before the boat-motion inputs; the message names both layouts.
    """
    n = int(metadata["n_drives"])
    recorded = metadata.get("observation")
    raw = metadata.get("observation_scales")
    try:
        scales = ObservationScales(**raw) if isinstance(raw, Mapping) else None
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{path}: unusable observation_scales {raw!r} ({exc})") from None
    if scales is None:
        from rl.env import load_env_config

        expected = observation_names(n, load_env_config().observation)
    else:
        expected = observation_names(n, scales)
    if scales is None or recorded != expected:
        raise PolicyFileError(
            f"{path}: the policy was trained on the observation layout {recorded} but this code "
            f"builds {expected}; retrain it (ap train) or run the code it was trained with"
        )
    return scales


def recorded_regulator(path: str | Path, metadata: Mapping[str, Any]) -> PidConfig | None:
    """The ``regulator`` record of a policy's metadata as a :class:`PidConfig` (None if absent).

    Raises:
        PolicyFileError: a record that is not a table of PidConfig's fields with valid values.
    """
    record = metadata.get("regulator")
    if record is None:
        return None
    names = {f.name for f in dataclasses.fields(PidConfig)}
    if not isinstance(record, Mapping) or set(record) != names:
        raise PolicyFileError(
            f"{path}: the policy's regulator record must give exactly the PID "
            f"fields {sorted(names)}, got {record!r}"
        )
    try:
        return PidConfig(**{k: float(v) for k, v in record.items()})
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{path}: invalid regulator record in the policy: {exc}") from None


class PolicyAllocator(Allocator):
    """The trained allocator (registry name ``nn``): a recurrent policy over B boats.

    Args:
        boat_config: the boat; its drives must match the policy's.
        device: torch device of state and outputs.
        num_boats: B.
        policy_path: an exported policy (see :func:`load_exported_policy`); default the shipped
            :data:`DEFAULT_POLICY_DIR`.

    The policy decides at the period it was trained at (the closed loop's control period). A call
    every ``dt`` = m x that period (the drive loop's 10 Hz is m = 2 for a 0.05 s policy) runs m
    decisions on the same observation, so the commands move at the trained rate; any other ``dt``
    is a ValueError.
    """

    def __init__(
        self,
        boat_config: BoatConfig,
        device: torch.device | str = "cpu",
        num_boats: int = 1,
        policy_path: str | Path | None = None,
    ) -> None:
        path = Path(policy_path) if policy_path is not None else DEFAULT_POLICY_DIR
        self.policy = load_exported_policy(path, device)
        meta = self.policy.metadata
        n = len(boat_config.drives)
        if int(meta["n_drives"]) != n:
            raise PolicyFileError(
                f"{path}: the policy drives {meta['n_drives']} drives, the boat "
                f"{boat_config.name!r} has {n}"
            )
        self.scales: ObservationScales = self.policy.scales
        """The scales of the policy's motion inputs, from its metadata (as it was trained)."""
        self.trained_regulator: PidConfig | None = recorded_regulator(path, meta)
        """The PID gains the policy was trained behind (its metadata), or None if not recorded."""
        self.period_s = float(meta["decision_period_s"])
        self.mapping = ActionMapping.from_boat(boat_config, self.period_s, device)
        super().__init__(self.mapping.limits, num_boats)
        layers, hidden = int(meta["rnn_num_layers"]), int(meta["rnn_hidden_dim"])
        self.h = torch.zeros(layers, num_boats, hidden, device=device)
        self.c = torch.zeros_like(self.h)
        self.command = torch.zeros(num_boats, n, 2, device=device)
        self.fresh = torch.ones(num_boats, dtype=torch.bool, device=device)
        """(B,) True until the first decision after a reset: the command starts at the drives."""

    def regulator(self, shipped: PidConfig) -> PidConfig:
        """The PID the policy was trained behind, else (a policy that records none) ``shipped``."""
        return self.trained_regulator if self.trained_regulator is not None else shipped

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Zero the LSTM state of the boats in ``mask`` and restart their commands."""
        mask = self.check_mask(mask)
        if mask is None:
            mask = torch.ones_like(self.fresh)
        keep = (~mask).to(self.h.dtype)[None, :, None]
        self.h = self.h * keep
        self.c = self.c * keep
        self.fresh = self.fresh | mask

    def allocate(self, obs: AllocatorObservation) -> torch.Tensor:
        """(B, n, 2): the commands moved by the policy's actions (rl.actions)."""
        decisions = round(obs.dt / self.period_s)
        if decisions < 1 or not math.isclose(obs.dt, decisions * self.period_s, rel_tol=1e-6):
            raise ValueError(
                f"the policy decides every {self.period_s} s (its training period); "
                f"it can be called every whole multiple of that, not every {obs.dt} s"
            )
        drives = torch.stack((obs.drive_rpm, obs.drive_angle), dim=-1)
        self.command = torch.where(self.fresh[:, None, None], drives, self.command)
        self.fresh = torch.zeros_like(self.fresh)
        x = normalised_observation(obs, self.limits, self.scales)
        for _ in range(decisions):
            actions, self.h, self.c = self.policy(x, self.h, self.c)
            self.command = self.mapping.apply(self.command, actions, obs.capability)
        return self.command


def register() -> None:
    """Make ``nn`` (and policy file paths) valid names for
    :func:`autopilot.control.allocator.make_allocator`."""
    register_allocator(POLICY_ALLOCATOR, PolicyAllocator)
