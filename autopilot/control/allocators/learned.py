"""The learned allocator (registry name ``nn``): an exported recurrent policy behind the regulator.

An exported policy (written by :mod:`rl.export`) is a directory of three files with the same
metadata (observation layout, decision period, network shape, boat):

* ``policy_weights.pt``: the torch weights, for resuming training and for the torch backend;
* ``policy.onnx``: ONNX with a dynamic batch axis, run by ONNX Runtime; the NumPy backend (the drive
  loop) runs this one, so driving needs neither torch nor the training stack;
* ``policy.json``: the metadata, readable.

Every policy maps ``(obs (B, n_obs), h (L, B, H), c (L, B, H)) -> (actions (B, 2 n), h', c')``.
:class:`LearnedAllocator` builds the normalised observation (thesis sec. 3.5.2 plus the capability,
demand-gap, boat-motion and preview blocks, with the scales the policy records), runs the policy
with a per-boat LSTM state and maps its actions to commands as the training environment does
(:mod:`autopilot.control.actions`): increments of its own commands, or, for a policy whose
metadata says ``"action_mode": "residual"``, corrections of the commands of the teacher allocator
it records, which it runs beside itself.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from array_api_compat import is_numpy_namespace, to_device

from autopilot.config import PidConfig
from autopilot.control.actions import INCREMENT, RESIDUAL, ActionMapping, ResidualMapping
from autopilot.control.allocator import (
    POLICY_ALLOCATOR,
    Allocator,
    AllocatorObservation,
    ObservationScales,
    make_allocator,
    normalised_observation,
    observation_names,
    resolve_factory,
)
from autopilot.control.arrays import NUMPY, Array, backend, backend_of

if TYPE_CHECKING:
    from vessel.config import BoatConfig

FORMAT = "ap-recurrent-policy/1"
"""Format tag in every exported file's metadata."""
WEIGHTS_FILE = "policy_weights.pt"
ONNX_FILE = "policy.onnx"
METADATA_FILE = "policy.json"
"""Names of the exported files inside a policy directory (``policy.json`` is a readable copy)."""


class PolicyFileError(ValueError):
    """An exported policy file is missing, corrupt, foreign, or does not fit the boat."""


class Policy(Protocol):
    """A loaded policy: ``(obs, h, c) -> (actions, h, c)`` on one array backend."""

    metadata: dict[str, Any]
    """The export's metadata."""
    scales: ObservationScales
    """The observation scales it was trained with (:func:`observation_layout`)."""

    def __call__(self, obs: Array, h: Array, c: Array) -> tuple[Array, Array, Array]: ...


PolicyLoader = Callable[[Path, Any], Policy]
"""``loader(path, device) -> Policy`` for a weights file on the torch backend."""


def parse_metadata(path: Path, text: str | bytes) -> dict[str, Any]:
    """The metadata JSON ``text`` of the export at ``path``.

    Raises:
        PolicyFileError: unreadable JSON or another format than :data:`FORMAT`.
    """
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


def observation_layout(path: str | Path, metadata: Mapping[str, Any]) -> ObservationScales:
    """The observation scales of an exported policy, once its layout is the one this code builds.

    Raises:
        PolicyFileError: no usable ``observation_scales`` recorded, or a recorded layout
            (``observation`` names) other than :func:`observation_names` for the policy's drives
            and scales; the message names both layouts.
    """
    n = int(metadata["n_drives"])
    recorded = metadata.get("observation")
    raw = metadata.get("observation_scales")
    if not isinstance(raw, Mapping):
        raise PolicyFileError(
            f"{path}: the policy records no observation_scales (its inputs are {recorded}); "
            "retrain it (ap train) or run the code it was trained with"
        )
    try:
        scales = ObservationScales(**raw)
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{path}: unusable observation_scales {raw!r} ({exc})") from None
    expected = observation_names(n, scales)
    if recorded != expected:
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


@dataclass(frozen=True)
class ResidualRecord:
    """The ``residual`` record of a residual policy's metadata."""

    teacher: str
    """The allocator whose commands the policy corrects (a registry name)."""
    max_rpm: float
    """Largest rpm correction, rpm."""
    max_angle_rad: float
    """Largest angle correction, rad."""


def recorded_residual(path: str | Path, metadata: Mapping[str, Any]) -> ResidualRecord | None:
    """The teacher and limits of a residual policy, None for an increment policy (also one that
    predates the ``action_mode`` record).

    Raises:
        PolicyFileError: another ``action_mode``, or a residual policy without a valid record.
    """
    mode = metadata.get("action_mode", INCREMENT)
    if mode == INCREMENT:
        return None
    if mode != RESIDUAL:
        raise PolicyFileError(
            f"{path}: unknown action_mode {mode!r}; this code runs {INCREMENT!r} and {RESIDUAL!r}"
        )
    record = metadata.get("residual")
    names = {f.name for f in dataclasses.fields(ResidualRecord)}
    if not isinstance(record, Mapping) or set(record) != names:
        raise PolicyFileError(
            f"{path}: a residual policy must record residual = {sorted(names)}, got {record!r}"
        )
    try:
        limits = float(record["max_rpm"]), float(record["max_angle_rad"])
    except (TypeError, ValueError):
        limits = (math.nan, math.nan)
    if not all(math.isfinite(v) and v > 0.0 for v in limits) or not isinstance(
        record["teacher"], str
    ):
        raise PolicyFileError(f"{path}: invalid residual record {dict(record)!r}")
    if record["teacher"] == POLICY_ALLOCATOR:
        raise PolicyFileError(
            f"{path}: a residual policy corrects a classical allocator, not {POLICY_ALLOCATOR!r}"
        )
    return ResidualRecord(record["teacher"], *limits)


class OnnxPolicy:
    """An exported ``policy.onnx`` in an ONNX Runtime session on the CPU, for any array backend
    (arrays of another device go to the host and back).

    Raises:
        PolicyFileError: not a readable ONNX model, or one without ap policy metadata.
    """

    def __init__(self, path: Path, device: Any = NUMPY) -> None:
        import onnxruntime as ort  # the runtime's one heavy import, only when a policy is loaded

        try:
            self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own Fail/InvalidGraph/... types
            first = str(exc).splitlines()[0] if str(exc) else ""
            raise PolicyFileError(
                f"{path}: not a readable ONNX model ({type(exc).__name__}: {first})"
            ) from None
        props = self.session.get_modelmeta().custom_metadata_map
        if METADATA_FILE not in props:
            raise PolicyFileError(
                f"{path}: an ONNX model without ap policy metadata (export it with "
                "`ap train` or rl.export)"
            )
        self.metadata = parse_metadata(path, props[METADATA_FILE])
        self.scales = observation_layout(path, self.metadata)
        self.arrays = backend(device)

    def __call__(self, obs: Array, h: Array, c: Array) -> tuple[Array, Array, Array]:
        feeds = {
            name: np.asarray(to_device(x, "cpu"), dtype=np.float32)
            for name, x in (("obs", obs), ("h_in", h), ("c_in", c))
        }
        outputs = self.session.run(None, feeds)
        actions, h_out, c_out = (self.arrays.asarray(a) for a in outputs)
        return actions, h_out, c_out


def load_policy(path: str | Path, device: Any, weights_loader: str | PolicyLoader | None) -> Policy:
    """Load an exported policy for the backend of ``device``.

    A policy directory (or its ``policy.json``) runs its ONNX export on the NumPy backend and its
    weights on the torch backend; an ``.onnx`` file runs on either; a ``.pt`` weights file needs
    the torch backend and ``weights_loader`` (``rl.export.load_weights_file``, or its
    ``"module:attribute"`` name, imported only here).

    Raises:
        PolicyFileError: naming the file and the problem.
    """
    path = Path(path)
    arrays = backend(device)
    on_numpy = is_numpy_namespace(arrays.xp)
    if path.is_dir() or path.name == METADATA_FILE:
        folder = path if path.is_dir() else path.parent
        path = folder / (ONNX_FILE if on_numpy or weights_loader is None else WEIGHTS_FILE)
    if not path.is_file():
        raise PolicyFileError(f"{path}: policy file not found")
    if path.suffix == ".onnx":
        return OnnxPolicy(path, arrays)
    if path.suffix != ".pt":
        raise PolicyFileError(
            f"{path}: unknown policy file type {path.suffix!r}; expected a "
            "policy directory, policy.json, .pt or .onnx"
        )
    if on_numpy or weights_loader is None:
        raise PolicyFileError(
            f"{path}: a torch weights file, which the NumPy runtime does not read; give the "
            f"policy directory or its {ONNX_FILE}"
        )
    return resolve_factory(weights_loader)(path, arrays.device)


class LearnedAllocator(Allocator):
    """The learned allocator: a recurrent policy over B boats.

    Args:
        boat_config: the boat; its drives must match the policy's.
        device: array backend of state and outputs (:func:`autopilot.control.arrays.backend`).
        num_boats: B.
        policy_path: an exported policy (:func:`load_policy`); default ``default_policy``.
        default_policy: the shipped policy directory (set by the registration).
        weights_loader: how the torch backend reads weights (:func:`load_policy`).

    The policy decides at the period it was trained at (the closed loop's control period). A call
    every ``dt`` = m x that period (the drive loop's 10 Hz is m = 2 for a 0.05 s policy) runs m
    decisions on the same observation, so the commands move at the trained rate; any other ``dt``
    is a ValueError. A residual policy corrects its teacher's command for this call by the last
    decision's action (the m decisions advance its LSTM as in training).

    Raises:
        PolicyFileError: no policy given and no default, or one that does not fit the boat.
    """

    def __init__(
        self,
        boat_config: BoatConfig,
        device: Any = "cpu",
        num_boats: int = 1,
        policy_path: str | Path | None = None,
        default_policy: str | Path | None = None,
        weights_loader: str | PolicyLoader | None = None,
    ) -> None:
        path = policy_path if policy_path is not None else default_policy
        if path is None:
            raise PolicyFileError("no policy given to the learned allocator")
        self.policy = load_policy(path, device, weights_loader)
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
        residual = recorded_residual(path, meta)
        self.teacher: Allocator | None = None
        """The allocator a residual policy corrects (its metadata's), else None."""
        self.residual: ResidualMapping | None = None
        if residual is not None:
            self.residual = ResidualMapping(
                self.mapping.limits, residual.max_rpm, residual.max_angle_rad
            )
            try:
                self.teacher = make_allocator(
                    residual.teacher, boat_config, device=device, num_boats=num_boats
                )
            except ValueError as exc:
                raise PolicyFileError(f"{path}: the residual's teacher: {exc}") from None
        super().__init__(self.mapping.limits, num_boats)
        arrays = backend_of(self.mapping.limits.max_rpm)
        self.xp = arrays.xp
        layers, hidden = int(meta["rnn_num_layers"]), int(meta["rnn_hidden_dim"])
        self.h = arrays.zeros((layers, num_boats, hidden))
        self.c = self.xp.zeros_like(self.h)
        self.command = arrays.zeros((num_boats, n, 2))
        self.fresh = self.xp.ones(num_boats, dtype=self.xp.bool, device=arrays.device)
        """(B,) True until the first decision after a reset: the command starts at the drives."""

    def regulator(self, shipped: PidConfig) -> PidConfig:
        """The PID the policy was trained behind, else (a policy that records none) ``shipped``."""
        return self.trained_regulator if self.trained_regulator is not None else shipped

    def reset(self, mask: Array | None = None) -> None:
        """Zero the LSTM state of the boats in ``mask`` and restart their commands."""
        xp = self.xp
        mask = self.check_mask(mask)
        if mask is None:
            mask = xp.ones_like(self.fresh)
        keep = xp.astype(~mask, self.h.dtype)[None, :, None]
        self.h = self.h * keep
        self.c = self.c * keep
        self.fresh = self.fresh | mask
        if self.teacher is not None:
            self.teacher.reset(mask)

    def allocate(self, obs: AllocatorObservation) -> Array:
        """(B, n, 2): the commands moved by the policy's actions (or the teacher's corrected)."""
        xp = self.xp
        decisions = round(obs.dt / self.period_s)
        if decisions < 1 or not math.isclose(obs.dt, decisions * self.period_s, rel_tol=1e-6):
            raise ValueError(
                f"the policy decides every {self.period_s} s (its training period); "
                f"it can be called every whole multiple of that, not every {obs.dt} s"
            )
        drives = xp.stack((obs.drive_rpm, obs.drive_angle), axis=-1)
        self.command = xp.where(self.fresh[:, None, None], drives, self.command)
        self.fresh = xp.zeros_like(self.fresh)
        x = normalised_observation(obs, self.limits, self.scales)
        if self.residual is not None and self.teacher is not None:
            teacher_command = self.teacher(obs)
            for _ in range(decisions):
                actions, self.h, self.c = self.policy(x, self.h, self.c)
            self.command = self.residual.apply(teacher_command, actions, obs.capability)
            return self.command
        for _ in range(decisions):
            actions, self.h, self.c = self.policy(x, self.h, self.c)
            self.command = self.mapping.apply(self.command, actions, obs.capability)
        return self.command
