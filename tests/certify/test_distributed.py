"""``ap certify --ray`` on a 2-node Ray cluster on 127.0.0.1, against the single-process report of
the same plan: report.json (all but its ``execution`` block), report.md and the plots byte for
byte, the MCAP log message for message; a worker killed mid-shard; bad addresses and clusters.
The reference is ``ap certify`` without --ray in this process."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader

from certify.distributed import Shard, plan_shards, resolve_address
from certify.runner import lane_runs
from cli import main


def test_shards_cover_every_lane_once_in_contiguous_ranges():
    shards = plan_shards(10, 23, 3)
    assert [s.lanes.tolist() for s in shards] == [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9]]
    runs = np.concatenate([s.runs for s in shards])
    assert sorted(runs) == list(range(23))
    assert shards[1].runs.tolist() == [4, 5, 6, 14, 15, 16]  # run r in lane r mod 10
    assert np.array_equal(shards[2].runs, lane_runs(np.array([7, 8, 9]), 10, 23))
    assert len(plan_shards(4, 9, 10)) == 4  # at most one shard per lane
    text = Shard(1, shards[1].lanes, shards[1].runs).describe(3)
    assert text == "shard 2 of 3 (lanes 4-6: 6 runs 4-6, 14-16)"


def test_the_address_comes_from_the_option_then_ap_ray_address_then_ray_address(monkeypatch):
    monkeypatch.delenv("AP_RAY_ADDRESS", raising=False)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert resolve_address(None) == "local"
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")
    assert resolve_address(None) == "10.0.0.1:6379"
    monkeypatch.setenv("AP_RAY_ADDRESS", "auto")
    assert resolve_address(None) == "auto"
    assert resolve_address("127.0.0.1:1") == "127.0.0.1:1"


def certify_here(out: Path, config: Path, *args: str):
    return CliRunner().invoke(
        main,
        ["--arch", "cpu", "certify", "--config", str(config), "--out", str(out), "--no-progress"]
        + list(args),
    )


def test_an_unreachable_address_is_one_clear_line_and_leaves_nothing(
    tmp_path, small_certify_toml, ray_helpers
):
    address = f"127.0.0.1:{ray_helpers.free_port()}"  # nothing listens there
    result = certify_here(tmp_path / "out", small_certify_toml, "--ray", address)
    assert result.exit_code != 0
    error = result.output.strip().splitlines()[-1]
    assert error.startswith(f"Error: cannot reach the Ray cluster at {address}"), result.output
    assert list(tmp_path.iterdir()) == []


def mcap_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [
            (channel.topic, message.log_time, message.data)
            for _, channel, message in make_reader(f).iter_messages()
        ]


def assert_same_report(ours: Path, reference: Path) -> dict:
    """Everything but report.json's ``execution`` and the MCAP's start-time metadata is equal."""
    a, b = (json.loads((d / "report.json").read_text()) for d in (ours, reference))
    execution = a.pop("execution")
    b.pop("execution")
    assert a == b
    strip = {"execution"}
    texts = [
        json.dumps(
            {
                k: v
                for k, v in json.loads((d / "report.json").read_text()).items()
                if k not in strip
            },
            indent=2,
            sort_keys=True,
        )
        for d in (ours, reference)
    ]
    assert texts[0] == texts[1]
    names = sorted(p.name for p in reference.iterdir() if p.suffix in (".png", ".md"))
    assert names == sorted(p.name for p in ours.iterdir() if p.suffix in (".png", ".md"))
    for name in names:
        assert (ours / name).read_bytes() == (reference / name).read_bytes(), name
    assert mcap_messages(ours / "certify.mcap") == mcap_messages(reference / "certify.mcap")
    return execution


@pytest.fixture(scope="module")
def reference(tmp_path_factory, small_certify_toml) -> Path:
    out = tmp_path_factory.mktemp("local") / "report"
    result = certify_here(out, small_certify_toml, "--seed", "3")
    assert result.exit_code == 0, result.output
    return out


def wait(proc, timeout_s: float) -> str:
    try:
        output, _ = proc.communicate(timeout=timeout_s)
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    return output


@pytest.mark.slow
def test_a_two_node_cluster_gives_the_single_process_report(
    two_node_cluster, reference, small_certify_toml, tmp_path, ray_helpers
):
    out = tmp_path / "ray"
    proc = ray_helpers.run_ap(
        [
            "certify",
            "--config",
            str(small_certify_toml),
            "--seed",
            "3",
            "--out",
            str(out),
            "--ray",
            two_node_cluster.address,
            "--shards",
            "2",
        ],
        two_node_cluster.env,
    )
    output = wait(proc, 900)
    assert proc.returncode == 0, output
    assert "certify: 100%" in output and "17/17" in output  # one bar over the whole plan
    execution = assert_same_report(out, reference)
    assert [s["lanes"] for s in execution["shards"]] == [[0, 8], [9, 16]]
    assert [s["runs"] for s in execution["shards"]] == [9, 8] and execution["runs"] == 17
    assert len(execution["nodes"]) == 2  # one worker per node: each has one CPU
    # Ray gives the workers the driver's sys.path: on one machine they import this checkout.
    assert execution["code"] == "in place"
    assert all(s["attempts"] == 1 and s["ip"] for s in execution["shards"])


def shard_workers(cluster) -> list[int]:
    return [
        pid for pid, cmd in cluster.processes().items() if cmd.startswith("ray::ShardWorker.run")
    ]


@pytest.mark.slow
def test_a_worker_killed_mid_shard_is_retried_and_the_report_is_unchanged(
    two_node_cluster, reference, small_certify_toml, tmp_path, ray_helpers
):
    out = tmp_path / "ray"
    proc = ray_helpers.run_ap(
        [
            "certify",
            "--config",
            str(small_certify_toml),
            "--seed",
            "3",
            "--out",
            str(out),
            "--ray",
            two_node_cluster.address,
            "--shards",
            "2",
            "--no-progress",
        ],
        two_node_cluster.env,
    )
    try:
        deadline = time.monotonic() + 600
        victims: list[int] = []
        while not victims and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            victims = shard_workers(two_node_cluster)
        assert victims, "no shard worker ever ran"
        time.sleep(1.0)  # mid-shard: it has initialised Taichi and is simulating
        os.kill(victims[0], signal.SIGKILL)
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    output = wait(proc, 900)
    assert proc.returncode == 0, output
    execution = assert_same_report(out, reference)
    assert sorted(s["attempts"] for s in execution["shards"]) == [1, 2]


@pytest.mark.slow
def test_a_cluster_that_cannot_import_the_project_is_one_clear_line(
    small_certify_toml, tmp_path, ray_helpers
):
    broken = tmp_path / "site"
    (broken / "taichi").mkdir(parents=True)
    (broken / "taichi" / "__init__.py").write_text(
        "raise ImportError('taichi is not installed on this node')\n"
    )
    cluster = ray_helpers.start_cluster(1, {"PYTHONPATH": str(broken)})
    try:
        out = tmp_path / "ray"
        proc = ray_helpers.run_ap(
            [
                "certify",
                "--config",
                str(small_certify_toml),
                "--out",
                str(out),
                "--no-progress",
                "--ray",
                cluster.address,
            ],
            cluster.env,
        )
        output = wait(proc, 600)
    finally:
        ray_helpers.stop_cluster(cluster)
    assert proc.returncode != 0
    last = output.strip().splitlines()[-1]
    assert last.startswith(f"Error: the Ray cluster at {cluster.address} cannot run the project")
    assert "taichi is not installed on this node" in last, output
    assert not out.exists() and list(tmp_path.iterdir()) == [broken]
