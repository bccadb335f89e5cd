"""Safe loading of rsl_rl checkpoints: weights only, validated before anything is loaded.

``OnPolicyRunner.load`` calls ``torch.load(weights_only=False)``, which unpickles arbitrary objects
and so runs whatever code a tampered file carries; its NaN check on the environment lets Inf
through. Here every checkpoint is read with ``torch.load(weights_only=True)`` (tensors and plain
containers only; a pickled object is refused before it is built, so its code never runs), and the
content is validated: ``str -> tensor`` state dicts whose names and shapes match the model they are
for, and finite numbers everywhere (no NaN, no Inf).

A checkpoint is judged by what it holds, not by an exact list of key names: rsl_rl's minor releases
add plain entries (5.5.2 added ``rnd_update_counter``). An entry this module does not know is kept
if it holds only tensors, numbers, strings and containers of them, with a :class:`CheckpointWarning`
naming it; anything else is refused.

:func:`read_checkpoint` does the reading and the structural checks, :func:`load_policy` puts the
actor's weights into a model for inference, and :func:`load_runner` replaces
``OnPolicyRunner.load`` for resuming training. All failures raise :class:`CheckpointError`, whose
message names the file and the problem.
"""

from __future__ import annotations

import math
import pickle
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from rl.schedule import SCHEDULE_STEPS_KEY

if TYPE_CHECKING:
    from rsl_rl.runners import OnPolicyRunner

ACTOR = "actor_state_dict"
CRITIC = "critic_state_dict"
OPTIMIZER = "optimizer_state_dict"
RND = "rnd_state_dict"
RND_OPTIMIZER = "rnd_optimizer_state_dict"
ITERATION = "iter"
INFOS = "infos"

STATE_DICT_KEYS = (ACTOR, CRITIC, RND)
"""Top-level keys holding a model's ``str -> tensor`` state dict."""
KNOWN_KEYS = frozenset(
    (ACTOR, CRITIC, OPTIMIZER, RND, RND_OPTIMIZER, ITERATION, INFOS, SCHEDULE_STEPS_KEY)
)
"""The top-level keys this module checks by their meaning; others are checked by their content."""

_PLAIN_SCALARS = (bool, int, float, str, bytes, type(None))


class CheckpointError(ValueError):
    """A checkpoint is missing, not a torch checkpoint, tampered with, or does not fit the model."""


class CheckpointWarning(UserWarning):
    """A checkpoint holds plain entries this module does not know (kept, not interpreted)."""


def _fail(path: Path, message: str) -> CheckpointError:
    return CheckpointError(f"{path}: {message}")


def _check_finite(path: Path, where: str, value: Any) -> None:
    """Recursively require finite numbers in tensors and floats of a plain container tree."""
    if isinstance(value, torch.Tensor):
        if (value.is_floating_point() or value.is_complex()) and not bool(
            torch.isfinite(value).all()
        ):
            bad = int((~torch.isfinite(value)).sum())
            raise _fail(path, f"{where} holds {bad} non-finite value(s) (NaN or Inf)")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise _fail(path, f"{where} is not finite ({value})")
    elif isinstance(value, Mapping):
        for key, item in value.items():
            _check_finite(path, f"{where}[{key!r}]", item)
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_finite(path, f"{where}[{i}]", item)


def _check_plain(path: Path, where: str, value: Any) -> None:
    """Require a tree of tensors, plain scalars and containers (what a state dict or counter holds)."""
    if isinstance(value, (torch.Tensor, *_PLAIN_SCALARS)):
        return
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, _PLAIN_SCALARS):
                raise _fail(path, f"{where} has a key of type {type(key).__name__}")
            _check_plain(path, f"{where}[{key!r}]", item)
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_plain(path, f"{where}[{i}]", item)
    else:
        raise _fail(
            path, f"{where} holds a {type(value).__name__}, not tensors, numbers or strings"
        )


def _check_state_dict(path: Path, key: str, state: Any) -> None:
    if not isinstance(state, Mapping) or not state:
        raise _fail(
            path,
            f"{key} must be a non-empty mapping of parameter names to tensors, got "
            f"{type(state).__name__}",
        )
    for name, tensor in state.items():
        if not isinstance(name, str) or not isinstance(tensor, torch.Tensor):
            raise _fail(
                path,
                f"{key}[{name!r}] must be a tensor under a string name, got "
                f"{type(tensor).__name__}",
            )
    _check_finite(path, key, state)


def read_checkpoint(
    path: str | Path, map_location: str | torch.device = "cpu", require: tuple[str, ...] = (ACTOR,)
) -> dict[str, Any]:
    """Read and validate an rsl_rl checkpoint without trusting it.

    Args:
        path: a file written by ``OnPolicyRunner.save``.
        map_location: device for the tensors.
        require: top-level keys that must be present (default: the actor's weights).

    Returns:
        The checkpoint dict (only tensors and plain containers), every number finite.

    Raises:
        CheckpointError: missing file; not a torch zip checkpoint; pickled objects other than
            tensors and containers (refused unbuilt); a non-string key or an entry that is not
            plain data; missing keys; a state dict that is not ``str -> tensor``; NaN or Inf
            anywhere; a bad iteration count.

    Warns:
        CheckpointWarning: naming the top-level entries it kept without knowing them.
    """
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "no such checkpoint file")
    if not zipfile.is_zipfile(path):
        raise _fail(
            path, "not a torch checkpoint (torch.save writes a zip archive; this is not one)"
        )
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise _fail(
            path,
            "refused: it holds pickled objects other than tensors and plain "
            f"containers, which could run code when loaded ({exc})",
        ) from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile) as exc:
        raise _fail(
            path, f"not a readable torch checkpoint ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(data, dict):
        raise _fail(path, f"a checkpoint is a dict of state dicts, got {type(data).__name__}")
    bad_keys = sorted(repr(k) for k in data if not isinstance(k, str))
    if bad_keys:
        raise _fail(path, f"top-level keys must be strings, got {', '.join(bad_keys)}")
    unknown = sorted(set(data) - KNOWN_KEYS)
    for key in unknown:
        _check_plain(path, key, data[key])
        _check_finite(path, key, data[key])
    if unknown:
        warnings.warn(
            f"{path}: kept entries this version does not know: {', '.join(unknown)} "
            "(plain data; a newer rsl_rl may have written them)",
            CheckpointWarning,
            stacklevel=2,
        )
    missing = [k for k in require if k not in data]
    if missing:
        raise _fail(path, f"missing key(s) {', '.join(missing)}")
    for key in STATE_DICT_KEYS:
        if key in data:
            _check_state_dict(path, key, data[key])
    for key in (OPTIMIZER, RND_OPTIMIZER, INFOS):
        if key in data:
            _check_finite(path, key, data[key])
    for key in (ITERATION, SCHEDULE_STEPS_KEY):
        if key in data and (
            isinstance(data[key], bool) or not isinstance(data[key], int) or data[key] < 0
        ):
            raise _fail(path, f"{key} must be a non-negative integer, got {data[key]!r}")
    return data


def check_fits(
    path: str | Path, key: str, state: Mapping[str, torch.Tensor], model: torch.nn.Module
) -> None:
    """Require ``state`` to have exactly ``model``'s parameter names and shapes.

    Raises:
        CheckpointError: naming the missing, unexpected or mis-shaped entries (a checkpoint of a
            different network).
    """
    path = Path(path)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise _fail(
            path,
            f"{key} does not fit the model: missing {missing or 'none'}, "
            f"unexpected {unexpected or 'none'} (a different network?)",
        )
    for name, tensor in expected.items():
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise _fail(
                path,
                f"{key}[{name!r}] has shape {tuple(state[name].shape)} in the "
                f"checkpoint, the model expects {tuple(tensor.shape)} "
                "(a different network?)",
            )


def load_policy(
    path: str | Path, actor: torch.nn.Module, map_location: str | torch.device = "cpu"
) -> dict[str, Any]:
    """Validate a checkpoint and load its actor weights into ``actor`` (e.g. the runner's policy).

    Returns:
        The validated checkpoint dict.
    """
    data = read_checkpoint(path, map_location, require=(ACTOR,))
    check_fits(path, ACTOR, data[ACTOR], actor)
    actor.load_state_dict(data[ACTOR], strict=True)
    return data


def load_runner(
    runner: OnPolicyRunner, path: str | Path, map_location: str | torch.device | None = None
) -> Any:
    """Safe replacement of ``OnPolicyRunner.load``: validate, then restore models and optimisers.

    Restores actor, critic, optimizer, RND (if the runner uses it) and the iteration, as
    ``OnPolicyRunner.load`` with its default ``load_cfg`` does.

    Returns:
        The checkpoint's ``infos`` entry.
    """
    alg = runner.alg
    require = [ACTOR, CRITIC, OPTIMIZER, ITERATION]
    if alg.rnd is not None:
        require += [RND, RND_OPTIMIZER]
    data = read_checkpoint(path, map_location or runner.device, require=tuple(require))
    check_fits(path, ACTOR, data[ACTOR], alg.get_policy())
    # The uncompiled critic: the one PPO.load fills (a torch.compile wrapper renames the keys).
    check_fits(path, CRITIC, data[CRITIC], alg._raw_critic)
    if alg.rnd is not None:
        check_fits(path, RND, data[RND], alg.rnd)
    try:
        alg.load(data, None, strict=True)
    except (ValueError, RuntimeError, KeyError) as exc:
        raise _fail(Path(path), f"optimizer state does not fit the runner ({exc})") from None
    runner.current_learning_iteration = data[ITERATION]
    return data.get(INFOS)
