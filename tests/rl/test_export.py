"""rl.export: the exported policy reproduces rsl_rl's live actor, batched, through every backend.

The reference is rsl_rl's own ``RNNModel`` (the actor ``ap train`` trains) stepped with its internal
recurrent state; the exports must give the same actions for the same observation sequences, for a
batch of boats at once, with resets of single boats. Loading refuses corrupt and foreign files.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from rsl_rl.models import RNNModel
from tensordict import TensorDict

from autopilot.config import load_autopilot_config
from autopilot.control.actions import ActionMapping
from autopilot.control.allocator import (
    AllocatorObservation,
    ObservationScales,
    make_allocator,
    normalised_observation,
    observation_names,
)
from autopilot.control.allocators.learned import (
    ONNX_FILE,
    WEIGHTS_FILE,
    LearnedAllocator,
    PolicyFileError,
)
from autopilot.control.capability import DriveLimits
from autopilot.sim.losses import capability_case
from rl.config import OBS_NORMALIZER_EPS, load_train_config, runner_config
from rl.export import export_policy, load_exported_policy, policy_metadata
from rl.runtime import DEFAULT_POLICY_DIR, WEIGHTS_LOADER
from vessel.config import load_boat_config


def torch_allocator(boat, **kwargs):
    """The learned allocator as the registration builds it, on the torch backend."""
    return LearnedAllocator(boat, weights_loader=WEIGHTS_LOADER, **kwargs)


B, T, N_DRIVES = 3, 6, 2
PERIOD = 0.05
SCALES = ObservationScales(
    yaw_rate_rad_s=0.25,
    sway_ms=1.5,
    min_target_speed_ms=0.5,
    turn_rad=0.4,
    distance_m=25.0,
    angle_step_rad=0.02,
)
"""Not the shipped ones: the allocator must run with the scales the policy records."""
NUM_OBS = len(observation_names(N_DRIVES, SCALES))


@pytest.fixture(scope="module")
def trained_actor():
    """An rsl_rl actor of the configured shape with random (non-default) weights."""
    torch.manual_seed(3)
    cfg = load_train_config()
    actor_cfg = dict(runner_config(cfg, PERIOD)["actor"])
    actor_cfg.pop("class_name")
    obs = TensorDict({"policy": torch.zeros(B, NUM_OBS)}, batch_size=[B])
    actor = RNNModel(obs, {"actor": ["policy"]}, "actor", 2 * N_DRIVES, **actor_cfg)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return actor, cfg


@pytest.fixture(scope="module")
def exported(trained_actor, tmp_path_factory):
    actor, cfg = trained_actor
    out = tmp_path_factory.mktemp("policy")
    meta = policy_metadata(cfg, N_DRIVES, PERIOD, "Test boat (thesis Table 1.1)", scales=SCALES)
    paths = export_policy(actor.state_dict(), meta, out)
    return out, paths


def _observations() -> torch.Tensor:
    gen = torch.Generator().manual_seed(11)
    return torch.rand(T, B, NUM_OBS, generator=gen) * 2.0 - 1.0


def _live_actions(actor, obs: torch.Tensor, reset_at: tuple[int, int] | None = None) -> np.ndarray:
    """rsl_rl's actor with its own hidden state; ``reset_at = (t, b)`` resets boat b before step t."""
    actor.reset()
    out = []
    with torch.inference_mode():
        for t, o in enumerate(obs):
            if reset_at is not None and t == reset_at[0]:
                dones = torch.zeros(B, dtype=torch.long)
                dones[reset_at[1]] = 1
                actor.reset(dones)
            out.append(actor(TensorDict({"policy": o}, batch_size=[B])).numpy())
    return np.array(out)


def _replayed_actions(policy, obs: torch.Tensor, cfg) -> np.ndarray:
    """(T, B, n_act): an exported ``policy`` stepped through ``obs`` from a zero LSTM state."""
    h = torch.zeros(cfg.network.rnn_num_layers, B, cfg.network.rnn_hidden_dim)
    c = torch.zeros_like(h)
    got = []
    for o in obs:
        a, h, c = policy(o, h, c)
        got.append(np.asarray(a))
    return np.array(got)


@pytest.mark.parametrize("name", [None, WEIGHTS_FILE, ONNX_FILE])
def test_export_reload_gives_the_live_actions(trained_actor, exported, name):
    actor, cfg = trained_actor
    out, _ = exported
    policy = load_exported_policy(out if name is None else out / name)
    obs = _observations()
    live = _live_actions(actor, obs)
    np.testing.assert_allclose(_replayed_actions(policy, obs, cfg), live, rtol=1e-5, atol=1e-5)
    # The recurrent state is used: a stateless replay differs after the first step.
    zeros = torch.zeros(cfg.network.rnn_num_layers, B, cfg.network.rnn_hidden_dim)
    stateless = np.array([policy(o, zeros, zeros)[0].numpy() for o in obs])
    assert not np.allclose(stateless[1:], live[1:], atol=1e-4)


def test_rsl_rl_normalises_with_the_eps_the_export_bakes_in():
    """OBS_NORMALIZER_EPS is rsl_rl's: its EmpiricalNormalization default, and the eps of the
    normaliser an RNNModel with obs_normalization builds (its state dict does not carry it)."""
    import inspect

    from rsl_rl.modules.normalization import EmpiricalNormalization

    default = inspect.signature(EmpiricalNormalization).parameters["eps"].default
    obs = TensorDict({"policy": torch.zeros(B, NUM_OBS)}, batch_size=[B])
    model = RNNModel(obs, {"actor": ["policy"]}, "actor", 2, obs_normalization=True)
    assert OBS_NORMALIZER_EPS == default == model.obs_normalizer.eps


@pytest.mark.parametrize("name", [WEIGHTS_FILE, ONNX_FILE])
def test_an_actor_with_observation_normalisation_exports_its_normaliser(tmp_path, name):
    """rsl_rl's actor with obs_normalization, its running statistics fed with observations far
    from 0 and 1: the weights and the ONNX export give its live actions, and the statistics are
    what makes them (the same weights with a fresh normaliser act otherwise)."""
    torch.manual_seed(5)
    cfg = load_train_config()
    cfg = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, obs_normalization=True))
    actor_cfg = dict(runner_config(cfg, PERIOD)["actor"])
    actor_cfg.pop("class_name")
    obs = TensorDict({"policy": torch.zeros(B, NUM_OBS)}, batch_size=[B])
    actor = RNNModel(obs, {"actor": ["policy"]}, "actor", 2 * N_DRIVES, **actor_cfg)
    actor.train()
    gen = torch.Generator().manual_seed(2)
    scale, shift = torch.rand(NUM_OBS, generator=gen) * 4.0, torch.randn(NUM_OBS, generator=gen)
    for _ in range(20):
        sample = shift + scale * torch.randn(64, NUM_OBS, generator=gen)
        actor.update_normalization(TensorDict({"policy": sample}, batch_size=[64]))
    actor.eval()
    assert not torch.allclose(actor.obs_normalizer.mean, torch.zeros(NUM_OBS), atol=0.1)
    meta = policy_metadata(cfg, N_DRIVES, PERIOD, "Test boat (thesis Table 1.1)", scales=SCALES)
    assert meta["obs_normalizer_eps"] == OBS_NORMALIZER_EPS
    export_policy(actor.state_dict(), meta, tmp_path)
    policy = load_exported_policy(tmp_path / name)
    inputs = shift + scale * (torch.rand(T, B, NUM_OBS, generator=gen) * 2.0 - 1.0)
    live = _live_actions(actor, inputs)
    np.testing.assert_allclose(_replayed_actions(policy, inputs, cfg), live, rtol=1e-5, atol=1e-5)
    fresh = {k: v for k, v in actor.state_dict().items() if not k.startswith("obs_normalizer.")}
    export_policy(
        {**fresh, "obs_normalizer._mean": torch.zeros(1, NUM_OBS),
         "obs_normalizer._std": torch.ones(1, NUM_OBS)},
        meta,
        tmp_path / "fresh",
    )  # fmt: skip
    unnormalised = load_exported_policy(tmp_path / "fresh" / name)
    plain = dict(meta)
    del plain["obs_normalizer_eps"]  # a config that says obs_normalization = false
    with pytest.raises(ValueError, match="obs_normalization = false"):
        export_policy(actor.state_dict(), plain, tmp_path / "mismatch")
    h = torch.zeros(cfg.network.rnn_num_layers, B, cfg.network.rnn_hidden_dim)
    assert not np.allclose(np.asarray(unnormalised(inputs[0], h, h)[0]), live[0], atol=1e-3)


def test_allocator_runs_the_policy_with_per_boat_resets(trained_actor, exported):
    """make_allocator(PATH): live actions -> rl.actions mapping; resetting boat 1 restarts only it."""
    actor, _ = trained_actor
    out, paths = exported
    boat = load_boat_config()
    limits = DriveLimits.from_boat(boat)
    allocator = make_allocator(paths["weights"], boat, num_boats=B)
    assert isinstance(allocator, LearnedAllocator)
    mapping = ActionMapping.from_boat(boat, PERIOD)
    capability = capability_case("L5", B, N_DRIVES, torch.Generator().manual_seed(0))
    gen = torch.Generator().manual_seed(5)
    drives = torch.stack(
        (2000.0 * torch.ones(B, N_DRIVES), 0.1 * torch.randn(B, N_DRIVES, generator=gen)), dim=-1
    )
    steps = []
    for _ in range(T):
        u = 0.4 * torch.randn(B, generator=gen)
        steps.append(
            AllocatorObservation(
                u=u,
                drive_rpm=drives[..., 0],
                drive_angle=drives[..., 1],
                capability=capability,
                speed=torch.full((B,), 10.0),
                target_speed=torch.full((B,), 15.0),
                dt=PERIOD,
                yaw_rate=0.2 * torch.randn(B, generator=gen),
                sway=torch.randn(B, generator=gen),
                turn_1=0.3 * torch.randn(B, generator=gen),
                turn_2=0.3 * torch.randn(B, generator=gen),
                distance_ahead=30.0 * torch.rand(B, generator=gen),
            )
        )
    obs = torch.stack([normalised_observation(o, limits, SCALES) for o in steps])
    live = _live_actions(actor, obs, reset_at=(3, 1))
    command = drives.clone()
    for t, o in enumerate(steps):
        if t == 3:
            allocator.reset(torch.tensor([False, True, False]))
            command[1] = drives[1]  # the restarted boat's command starts at its drives
        got = allocator(o)
        command = mapping.apply(command, torch.from_numpy(live[t]), capability)
        torch.testing.assert_close(got, command, rtol=1e-5, atol=1e-3)


def test_slower_callers_get_whole_decision_multiples(exported):
    """Called every 0.1 s the allocator takes two 0.05 s decisions; 0.07 s is refused."""
    out, _ = exported
    boat = load_boat_config()
    slow, fast = (make_allocator(out / WEIGHTS_FILE, boat, num_boats=1) for _ in range(2))
    one = torch.ones(1, N_DRIVES)

    def obs(dt: float) -> AllocatorObservation:
        return AllocatorObservation(
            u=torch.full((1,), 0.2),
            drive_rpm=2000 * one,
            drive_angle=0 * one,
            capability=torch.ones(1, N_DRIVES, 2),
            speed=torch.ones(1),
            target_speed=torch.ones(1),
            dt=dt,
            yaw_rate=torch.zeros(1),
            sway=torch.zeros(1),
            turn_1=torch.zeros(1),
            turn_2=torch.zeros(1),
            distance_ahead=torch.full((1,), 20.0),
        )

    fast(obs(PERIOD))
    torch.testing.assert_close(slow(obs(2 * PERIOD)), fast(obs(PERIOD)))
    with pytest.raises(ValueError, match="decides every 0.05 s"):
        slow(obs(0.07))


class _Payload:
    def __reduce__(self):
        return (print, ("pwned",))


def test_corrupt_and_foreign_files_are_refused(tmp_path, exported):
    out, paths = exported
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a zip" * 10)
    with pytest.raises(PolicyFileError, match="corrupt or foreign"):
        load_exported_policy(garbage)

    evil = tmp_path / "evil.pt"
    torch.save({"format": "x", "metadata": "{}", "state_dict": {}, "x": _Payload()}, evil)
    with pytest.raises(PolicyFileError, match="refused"):
        load_exported_policy(evil)

    # TorchScript runs code it carries; ap neither writes nor loads it.
    assert set(paths) == {"weights", "onnx", "metadata"} and not (out / "policy.pt").exists()
    scripted = tmp_path / "scripted.pt"
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), str(scripted))
    with pytest.raises(PolicyFileError, match="a TorchScript archive"):
        load_exported_policy(scripted)

    foreign = tmp_path / "foreign.pt"
    torch.save({"weight": torch.zeros(3)}, foreign)
    with pytest.raises(PolicyFileError, match="not an ap policy weights file"):
        load_exported_policy(foreign)

    data = torch.load(paths["weights"], weights_only=True)
    data["state_dict"]["mlp.0.weight"][0, 0] = float("inf")
    tampered = tmp_path / "tampered.pt"
    torch.save(data, tampered)
    with pytest.raises(PolicyFileError, match="non-finite"):
        load_exported_policy(tampered)

    onnx_bytes = paths["onnx"].read_bytes()
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(onnx_bytes[: len(onnx_bytes) // 3])
    with pytest.raises(PolicyFileError, match="ONNX"):
        load_exported_policy(truncated)

    with pytest.raises(ValueError, match="not found"):
        make_allocator(tmp_path / "missing.pt", load_boat_config())


def test_policy_for_other_drive_count_is_refused(trained_actor, tmp_path):
    _, cfg = trained_actor
    from rsl_rl.models import RNNModel as Model

    actor_cfg = dict(runner_config(cfg, PERIOD)["actor"])
    actor_cfg.pop("class_name")
    obs = TensorDict({"policy": torch.zeros(1, len(observation_names(3, SCALES)))}, batch_size=[1])
    three = Model(obs, {"actor": ["policy"]}, "actor", 6, **actor_cfg)
    export_policy(
        three.state_dict(), policy_metadata(cfg, 3, PERIOD, "three drives", scales=SCALES), tmp_path
    )
    with pytest.raises(PolicyFileError, match="3 drives"):
        torch_allocator(load_boat_config(), policy_path=tmp_path)


def test_metadata_records_the_observation_layout_and_scales(exported):
    out, _ = exported
    meta = load_exported_policy(out).metadata
    assert meta["observation"] == observation_names(N_DRIVES, SCALES)
    assert meta["num_obs"] == len(meta["observation"]) == NUM_OBS
    assert ObservationScales(**meta["observation_scales"]) == SCALES


def test_the_policy_runs_behind_the_regulator_it_records(trained_actor, exported, tmp_path):
    """A policy records the PID it was trained behind and runs behind it; one that records none
    runs behind the shipped PID; a record that is not a PID config is refused, naming it."""
    actor, cfg = trained_actor
    shipped = load_autopilot_config().pid
    trained = dataclasses.replace(shipped, kd_deg_s_per_m=2.0, kd_run_deg_s_per_m=2.0)
    meta = policy_metadata(
        cfg, N_DRIVES, PERIOD, "Test boat (thesis Table 1.1)", scales=SCALES, regulator=trained
    )
    paths = export_policy(actor.state_dict(), meta, tmp_path / "with")
    for path in paths.values():
        if path.suffix != ".json":
            assert (
                torch_allocator(load_boat_config(), policy_path=path).regulator(shipped) == trained
            )
    out, _ = exported
    assert torch_allocator(load_boat_config(), policy_path=out).regulator(shipped) is shipped
    for bad, named in (
        ({"kp_deg_per_m": 0.4}, "exactly the PID fields"),
        ({**dataclasses.asdict(trained), "kd_deg_s_per_m": -1.0}, "kd_deg_s_per_m"),
    ):
        path = _with_metadata(
            paths["weights"], tmp_path, lambda m, bad=bad: m.update(regulator=bad)
        )
        with pytest.raises(PolicyFileError, match=named):
            torch_allocator(load_boat_config(), policy_path=path)


def _with_metadata(weights, tmp_path, edit) -> Path:
    data = torch.load(weights, weights_only=True)
    meta = json.loads(data["metadata"])
    edit(meta)
    data["metadata"] = json.dumps(meta)
    path = tmp_path / "edited.pt"
    torch.save(data, path)
    return path


@pytest.mark.parametrize(
    "edit, recorded",
    [
        # a layout without the boat-motion inputs (9 columns) and without scales
        (
            lambda m: (
                m.pop("observation_scales"),
                m.update(
                    observation=[
                        "u/max_angle",
                        "rpm_i/max_rpm",
                        "angle_i/max_angle",
                        "cap_rpm_i",
                        "cap_angle_i",
                    ]
                ),
            )[-1],
            "rpm_i/max_rpm",
        ),
        # same scales, columns in another order
        (lambda m: m.update(observation=m["observation"][::-1]), "speed/max(target_speed"),
    ],
)
def test_a_policy_with_another_observation_layout_is_refused(exported, tmp_path, edit, recorded):
    _, paths = exported
    path = _with_metadata(paths["weights"], tmp_path, edit)
    with pytest.raises(PolicyFileError) as err:
        torch_allocator(load_boat_config(), policy_path=path)
    message = str(err.value)
    assert recorded in message
    if "observation_scales" in json.loads(torch.load(path, weights_only=True)["metadata"]):
        assert "trained on the observation layout" in message
        assert "this code builds" in message
        assert "yaw_rate/" in message.split("this code builds")[1]
    else:
        assert "records no observation_scales" in message


def test_the_shipped_policy_loads_and_was_trained_on_the_shipped_plant_and_regulator():
    """A stale shipped policy (other observation layout, or trained on another plant, regulator or
    teacher allocator) must fail here rather than at `ap certify --allocator nn` time: retrain it
    when this fails."""
    from autopilot.config import DEFAULT_CONFIG_PATH as AUTOPILOT_TOML
    from autopilot.control.allocator import DEFAULT_CONFIG_PATH as ALLOCATORS_TOML
    from rl.env import DEFAULT_CONFIG_PATH as ENV_TOML
    from taichi_ocean.config import config_sha256
    from vessel.config import DEFAULT_BOAT_TOML
    from vessel.sim_config import DEFAULT_SIM_TOML

    load_exported_policy(DEFAULT_POLICY_DIR)  # raises on a layout the code does not build
    summary = json.loads((DEFAULT_POLICY_DIR / "training_summary.json").read_text())
    shipped = {
        "env": ENV_TOML,
        "boat": DEFAULT_BOAT_TOML,
        "sim": DEFAULT_SIM_TOML,
        "autopilot": AUTOPILOT_TOML,
        "allocators": ALLOCATORS_TOML,
    }
    for name, path in shipped.items():
        assert summary["config_sha256"][name] == config_sha256(path), (
            f"rl/policies was trained with another {path.name}"
        )
    # It runs behind the regulator of its teacher (cloned or corrected), the one it was trained behind.
    teacher = make_allocator(load_train_config().teacher, load_boat_config())
    regulator = load_autopilot_config().pid
    assert make_allocator("nn", load_boat_config()).regulator(regulator) == teacher.regulator(
        regulator
    )
