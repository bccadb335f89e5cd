"""``ap train`` end to end on a handful of environments: checkpoints, summary, export, resume, and a
tampered checkpoint refused by the weights-only loader."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner

from cli import main
from rl.config import DEFAULT_CONFIG_PATH
from rl.export import WEIGHTS_FILE, load_exported_policy

NUM_ENVS = 8


@pytest.fixture(scope="module")
def small_config(tmp_path_factory):
    """train.toml with 2 mini-batches, so that 8 environments split into groups of 4."""
    text = DEFAULT_CONFIG_PATH.read_text()
    assert "num_mini_batches = 8 " in text
    path = tmp_path_factory.mktemp("cfg") / "train.toml"
    path.write_text(text.replace("num_mini_batches = 8 ", "num_mini_batches = 2 "))
    return path


def _train(*args: str):
    threads = torch.get_num_threads()
    try:
        # One update thread: two beside other jobs on a shared 2-core machine stall (DEVELOPERS.md)
        return CliRunner().invoke(
            main,
            ["train", "--arch", "cpu", "--no-progress", "--update-threads", "1", *args],
            catch_exceptions=False,
        )
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def run(small_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "train"
    result = _train(
        "--envs",
        str(NUM_ENVS),
        "--iterations",
        "2",
        "--config",
        str(small_config),
        "--seed",
        "4",
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    return out, result


def test_training_writes_checkpoints_summary_and_policy(run):
    out, result = run
    assert sorted(p.name for p in out.glob("model_*.pt")) == ["model_0.pt", "model_1.pt"]
    assert list(out.glob("events.out.tfevents.*"))  # TensorBoard
    summary = json.loads((out / "training_summary.json").read_text())
    assert summary["env_steps"] == 2 * NUM_ENVS * 64
    assert summary["iterations"] == 2 and summary["seed"] == 4
    assert summary["final_lesson"] == {"wind": "LowWinds1", "angle": "SmallBends1"}
    assert summary["wall_time_s"] > 0 and summary["machine"]["cpu_count"] >= 1
    assert set(summary["config_sha256"]) == {
        "train",
        "env",
        "boat",
        "sim",
        "autopilot",
        "allocators",
    }
    assert summary["torch_threads"] == {"rollout": 1, "update": 1}
    assert summary["distributed"] == {"world_size": 1, "rank": 0, "seeds": [4]}
    policy = load_exported_policy(out / "policy" / WEIGHTS_FILE)
    assert policy.metadata["decision_period_s"] == pytest.approx(0.05)
    assert policy.metadata["env_steps"] == summary["env_steps"]
    assert "policy exported" in result.output


def test_resume_continues_the_iterations_and_the_schedule(run, small_config):
    out, _ = run
    before = json.loads((out / "training_summary.json").read_text())
    result = _train(
        "--envs",
        str(NUM_ENVS),
        "--iterations",
        "1",
        "--config",
        str(small_config),
        "--resume",
        str(out),
    )
    assert result.exit_code == 0, result.output
    assert (out / "model_2.pt").is_file()
    summary = json.loads((out / "training_summary.json").read_text())
    assert summary["env_steps"] == 3 * NUM_ENVS * 64
    assert summary["env_steps_this_run"] == NUM_ENVS * 64
    assert summary["resumed_from"].endswith("model_1.pt")
    # The policy's cost from scratch carries the first run's cloning and time over.
    assert summary["cloning_env_steps"] == before["cloning_env_steps"] > 0
    assert summary["env_steps_total"] == summary["env_steps"] + before["cloning_env_steps"]
    assert summary["wall_time_from_scratch_s"] > before["wall_time_from_scratch_s"]


class _Payload:
    def __reduce__(self):
        return (exec, ("import os; os.environ['AP_PWNED'] = '1'",))


def test_resume_refuses_a_tampered_checkpoint(run, small_config, tmp_path):
    out, _ = run
    bad = tmp_path / "bad"
    bad.mkdir()
    data = torch.load(out / "model_1.pt", weights_only=True)
    data["infos"] = _Payload()
    torch.save(data, bad / "model_9.pt")
    result = _train(
        "--envs",
        str(NUM_ENVS),
        "--iterations",
        "1",
        "--config",
        str(small_config),
        "--resume",
        str(bad),
    )
    assert result.exit_code != 0
    assert "refused" in result.output and "model_9.pt" in result.output
    import os

    assert "AP_PWNED" not in os.environ


def test_bad_requests_are_clear_errors(run, small_config, tmp_path):
    out, _ = run
    reused = _train(
        "--envs",
        str(NUM_ENVS),
        "--iterations",
        "1",
        "--config",
        str(small_config),
        "--out",
        str(out),
    )
    assert reused.exit_code != 0 and "already holds a training run" in reused.output
    odd = _train(
        "--envs",
        "7",
        "--iterations",
        "1",
        "--config",
        str(small_config),
        "--out",
        str(tmp_path / "odd"),
    )
    assert odd.exit_code != 0 and "multiple of num_mini_batches" in odd.output
    empty = tmp_path / "empty"
    empty.mkdir()
    nothing = _train("--iterations", "1", "--resume", str(empty))
    assert nothing.exit_code != 0 and "no checkpoint" in nothing.output


def test_a_checkpoint_exports_like_the_end_of_training(run, tmp_path):
    """export_checkpoint of the last checkpoint gives the policy ap train exported at its end."""
    from rl.train import export_checkpoint

    out, _ = run
    last = max(out.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    paths = export_checkpoint(last, tmp_path / "policy")
    ours = torch.load(paths["weights"], weights_only=True)["state_dict"]
    theirs = torch.load(out / "policy" / WEIGHTS_FILE, weights_only=True)["state_dict"]
    assert ours.keys() == theirs.keys()
    for name in ours:
        torch.testing.assert_close(ours[name], theirs[name], rtol=0, atol=0)
