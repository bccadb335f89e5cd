"""``ap sweep`` end to end, two tiny trials: the driver killed after the first; a resume whose second
trial fails (``AP_SWEEP_FAIL_TRIAL``); a resume on an existing cluster (``ray start``, ``--ray``)
that completes it. The first trial is trained once; each trial is an ``ap train`` run whose policy
``ap certify`` scores as the sweep did."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from cli import main
from rl.config import load_train_config

ROOT = Path(__file__).resolve().parents[2]
ENTROPY = [5.0e-4, 2.0e-3]
TIMEOUT_S = 400


def _env() -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    return dict(os.environ, PYTHONPATH=path, TI_SKIP_VERSION_CHECK="ON", AP_ARCH="cpu")


def _sweep(path: Path, out: Path, *extra: str, log: Path, **env: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "cli", "sweep", str(path), "--out", str(out), "--quiet"]
    return subprocess.Popen(
        [*command, *extra],
        env={**_env(), **env},
        cwd=ROOT,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        start_new_session=True,  # the driver and the Ray processes it starts: one session
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + 60.0
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                return
        except OSError:
            assert process.poll() is None and time.monotonic() < deadline, "ray start failed"
            time.sleep(0.5)


def _kill_session(sid: int) -> None:
    """SIGKILL every process of session ``sid`` (the killed driver's Ray cluster)."""
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getsid(int(entry.name)) == sid:
                    os.kill(int(entry.name), signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def _stamp(folder: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.stat().st_size)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow
def test_a_sweep_killed_after_its_first_trial_resumes_and_ranks_by_certification(
    write_sweep, tmp_path
):
    path = write_sweep(
        tmp_path / "cfg",
        search={"seeds": [1], "hyperparameters": {"ppo.entropy_coef": ENTROPY}},
    )
    out = tmp_path / "sweep"
    first = out / "trials" / "trial_0"
    driver = _sweep(path, out, log=tmp_path / "first.log")
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not (first / "result.json").is_file():
            assert driver.poll() is None, (tmp_path / "first.log").read_text()
            assert time.monotonic() < deadline, "the first trial did not finish"
            time.sleep(0.2)
    finally:
        os.killpg(driver.pid, signal.SIGKILL)
        driver.wait()
        _kill_session(driver.pid)
    assert not (out / "sweep.json").exists()  # the table is written at the end only
    done = _stamp(first)

    # A resume whose second trial fails: a one-line error, the table with the first trial only.
    failing = _sweep(
        path, out, "--resume", log=tmp_path / "failing.log", AP_SWEEP_FAIL_TRIAL="trial_1"
    )
    try:
        assert failing.wait(TIMEOUT_S) != 0
    finally:
        _kill_session(failing.pid)
    last = (tmp_path / "failing.log").read_text().strip().splitlines()[-1]
    assert last.startswith("Error: 1 of 2 trials failed (trial_1: ") and "--resume" in last
    rows = json.loads((out / "sweep.json").read_text())["trials"]
    assert [(r["name"], r["status"]) for r in rows] == [("trial_0", "done"), ("trial_1", "failed")]
    assert "fails on purpose" in rows[1]["error"]
    assert _stamp(first) == done

    # The last resume joins a cluster started with `ray start`, as on a real cluster.
    port, temp = _free_port(), tempfile.mkdtemp(prefix="apray", dir="/tmp")  # short socket paths
    head = subprocess.Popen(
        [str(Path(sys.executable).with_name("ray")), "start", "--head", "--block", "--port",
         str(port), "--num-cpus", "2", "--include-dashboard", "false", "--temp-dir", temp,
         "--disable-usage-stats"],
        env=_env(), cwd=ROOT, stdout=(tmp_path / "head.log").open("w"), stderr=subprocess.STDOUT,
        start_new_session=True,
    )  # fmt: skip
    try:
        _wait_for_port(port, head)
        resumed = _sweep(
            path, out, "--resume", "--ray", f"127.0.0.1:{port}", log=tmp_path / "resume.log"
        )
        try:
            assert resumed.wait(TIMEOUT_S) == 0, (tmp_path / "resume.log").read_text()
        finally:
            _kill_session(resumed.pid)
    finally:
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()
        _kill_session(head.pid)
        shutil.rmtree(temp, ignore_errors=True)
    assert _stamp(first) == done  # neither trained nor certified again

    table = json.loads((out / "sweep.json").read_text())
    rows = table["trials"]
    assert sorted(r["name"] for r in rows) == ["trial_0", "trial_1"]
    assert all(r["status"] == "done" for r in rows)
    scores = [r["certify_score"] for r in rows]
    assert scores == sorted(scores, reverse=True) and [r["rank"] for r in rows] == [1, 2]
    for row in rows:
        trial = out / row["dir"]
        run = trial / "train"
        # An `ap train` run with the trial's hyperparameter in the configuration it copied.
        entropy = ENTROPY[int(row["name"][-1])]
        assert row["ppo.entropy_coef"] == entropy
        assert load_train_config(run / "train.toml").ppo.entropy_coef == entropy
        assert (run / "model_0.pt").is_file() and list(run.glob("events.out.tfevents.*"))
        assert (run / "policy" / "policy_weights.pt").is_file()
        summary = json.loads((run / "training_summary.json").read_text())
        assert summary["iterations"] == 1 and summary["seed"] == 1
    # Ray Tune got the training reward of the iteration, then the certification score (of the
    # trial that ran in one piece: the first one reported its saved result again on resume).
    lines = (out / "tune" / "trial_1" / "result.json").read_text().splitlines()
    reports = [json.loads(line) for line in lines]
    assert reports[0]["iteration"] == 0 and "reward" in reports[0]
    second = next(r for r in rows if r["name"] == "trial_1")
    assert reports[-1]["certify_score"] == second["certify_score"]

    # The independent reference: `ap certify` on the best trial's policy, same seed, runs, scenarios.
    best = out / rows[0]["dir"]
    result = CliRunner().invoke(
        main,
        [
            "certify",
            "--arch",
            "cpu",
            "--no-progress",
            "--allocator",
            str(best / "train" / "policy"),
            "--seed",
            "11",
            "--runs",
            "2",
            "--config",
            str(tmp_path / "cfg" / "certify.toml"),
            "--out",
            str(tmp_path / "certify"),
        ],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "certify" / "report.json").read_text())
    assert report["score"] == rows[0]["certify_scores"]["11"] == rows[0]["certify_score"]
