"""``ap sweep`` refusals (each one line, nothing written; Ray started only to learn the cluster's
size) and the ranked table."""

from __future__ import annotations

import json
import socket

import pytest
from click.testing import CliRunner

from cli import main
from sweep.config import Trial
from sweep.run import TABLE_JSON, TABLE_MD, write_table
from sweep.trial import RESULT_FILE


def _closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _refused(args, env=None):
    result = CliRunner().invoke(main, ["sweep", *args], env=env)
    assert result.exit_code != 0
    # Taichi's start-up banner is printed on its first import, by whichever test comes first.
    lines = [x for x in result.output.strip().splitlines() if not x.startswith("[Taichi]")]
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    return lines[0]


@pytest.mark.parametrize("via", ["option", "env", "auto"])
def test_an_unreachable_cluster_is_refused_before_anything_is_written(write_sweep, tmp_path, via):
    path = write_sweep(tmp_path / "cfg")
    out = tmp_path / "out"
    address = f"127.0.0.1:{_closed_port()}"
    args, env = [str(path), "--out", str(out)], {}
    if via == "option":
        args += ["--ray", address]
    elif via == "env":
        env["AP_RAY_ADDRESS"] = address
    else:
        args += ["--ray", "auto"]
        env["RAY_ADDRESS"] = address
    line = _refused(args, env)
    assert address in line and "no Ray cluster reachable" in line
    assert not out.exists()


def test_a_malformed_address_is_refused(write_sweep, tmp_path):
    path = write_sweep(tmp_path / "cfg")
    line = _refused([str(path), "--out", str(tmp_path / "out"), "--ray", "nowhere"])
    assert "expected auto or HOST:PORT" in line and not (tmp_path / "out").exists()


def test_an_unknown_hyperparameter_is_refused_before_anything_is_written(write_sweep, tmp_path):
    path = write_sweep(tmp_path / "cfg", search={"hyperparameters": {"ppo.lr": [1e-5]}})
    line = _refused([str(path), "--out", str(tmp_path / "out")])
    assert "unknown hyperparameter 'ppo.lr'" in line and not (tmp_path / "out").exists()


def test_a_missing_sweep_file_is_refused(tmp_path):
    line = _refused([str(tmp_path / "none.toml"), "--out", str(tmp_path / "out")])
    assert "not found" in line and not (tmp_path / "out").exists()


def test_a_used_folder_is_refused_and_one_without_a_sweep_cannot_resume(write_sweep, tmp_path):
    path = write_sweep(tmp_path / "cfg")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep").write_text("x")
    assert "is not empty" in _refused([str(path), "--out", str(out)])
    assert "holds no sweep to resume" in _refused([str(path), "--out", str(out), "--resume"])
    assert sorted(p.name for p in out.iterdir()) == ["keep"]


def test_resume_refuses_another_sweep_file(write_sweep, tmp_path):
    path = write_sweep(tmp_path / "cfg")
    other = write_sweep(tmp_path / "other", certify={"runs": 3})
    out = tmp_path / "out"
    (out / "tune").mkdir(parents=True)
    (out / "sweep.toml").write_bytes(path.read_bytes())
    line = _refused([str(other), "--out", str(out), "--resume"])
    assert "is not the sweep file" in line


def _trial(name, seed):
    return Trial(name, seed, {"ppo.entropy_coef": 0.001 * seed}, {})


def test_the_table_ranks_by_certification_score_not_by_training_reward(tmp_path):
    trials = [_trial("trial_0", 1), _trial("trial_1", 2), _trial("trial_2", 3)]
    # trial_0 has the best training reward and the worst score; trial_2 failed.
    for trial, score, reward in ((trials[0], 3.0, 0.9), (trials[1], 7.5, float("nan"))):
        folder = tmp_path / "trials" / trial.name
        folder.mkdir(parents=True)
        result = {
            "certify_score": score,
            "certify_scores": {"11": score - 1, "12": score + 1},
            "certify_success_rate": {"11": 1.0, "12": 0.5},
            "reward": reward,
            "env_steps": 512,
        }
        (folder / RESULT_FILE).write_text(json.dumps(result))
    write_table(tmp_path, trials, {"trial_2": "RuntimeError: boom"})
    table = json.loads((tmp_path / TABLE_JSON).read_text())  # strict JSON: NaN became null
    rows = table["trials"]
    assert [(r["rank"], r["name"], r["status"]) for r in rows] == [
        (1, "trial_1", "done"),
        (2, "trial_0", "done"),
        (3, "trial_2", "failed"),
    ]
    assert rows[0]["reward"] is None and rows[1]["reward"] == 0.9
    assert rows[2]["error"] == "RuntimeError: boom" and "certify_score" not in rows[2]
    md = (tmp_path / TABLE_MD).read_text().splitlines()
    assert md[2].startswith("| 1 | trial_1 | 2 | 0.002 | 7.50 | - | done |")
    assert md[4].startswith("| 3 | trial_2 | 3 | 0.003 | - | - | failed |")


@pytest.mark.slow  # starts a local Ray cluster: 5-20 s
def test_a_trial_larger_than_the_cluster_is_refused_before_anything_is_written(
    write_sweep, tmp_path
):
    path = write_sweep(tmp_path / "cfg", resources={"cpus_per_trial": 1000})
    line = _refused([str(path), "--out", str(tmp_path / "out"), "--quiet"])
    assert "resources.cpus_per_trial = 1000, but the cluster has" in line
    assert not (tmp_path / "out").exists()
