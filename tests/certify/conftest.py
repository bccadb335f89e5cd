"""Fixtures of the certify tests: a small scenario file, and Ray clusters on 127.0.0.1.

A cluster is ``ray start --head`` plus worker nodes, each with one CPU, in a private temporary
directory. It is torn down by killing, by process id, every process whose command line names that
directory and all their descendants (the workers rename themselves ``ray::...``): ``ray stop``
would stop every Ray process of the machine, other users' included. The finalizer checks that none
is left, even when the test failed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from certify.scenarios import load_certify_config

ROOT = Path(__file__).resolve().parents[2]
RAY = Path(sys.executable).with_name("ray")
FULL = load_certify_config()
SMALL = dataclasses.replace(
    FULL,
    runs=8,
    tests=dataclasses.replace(FULL.tests, capability_cases=("L2",), replicates=1),
    track=dataclasses.replace(FULL.track, num_waypoints=5),
    simulation=dataclasses.replace(FULL.simulation, batch_size=64),
)
"""17 runs of 5 waypoints: 6 path, 3 capability, 8 reliability."""


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def toml_text(table: dict, prefix: str = "") -> str:
    """A TOML document of nested dicts of scalars and arrays (the config's shape)."""
    scalars = [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    out = ([f"[{prefix}]"] if prefix and scalars else []) + scalars
    for k, v in table.items():
        if isinstance(v, dict):
            out.append(toml_text(v, f"{prefix}.{k}" if prefix else k))
    return "\n".join(out) + "\n"


@pytest.fixture(scope="session")
def small_certify_config():
    """The small scenarios (:data:`SMALL`), to vary in a test."""
    return SMALL


@pytest.fixture(scope="session")
def write_certify_toml():
    """``write(config, path) -> path``: a scenario config written as its TOML file."""

    def write(config, path: Path) -> Path:
        path.write_text(toml_text(dataclasses.asdict(config)))
        return path

    return write


@pytest.fixture(scope="session")
def small_certify_toml(tmp_path_factory, write_certify_toml) -> Path:
    return write_certify_toml(SMALL, tmp_path_factory.mktemp("config") / "small.toml")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process we can see."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmd = (
                Path(f"/proc/{entry}/cmdline")
                .read_bytes()
                .replace(b"\0", b" ")
                .decode("utf-8", "replace")
            )
            ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        out[int(entry)] = (ppid, cmd)
    return out


def cluster_processes(temp_dir: str) -> dict[int, str]:
    """The processes of the cluster living in ``temp_dir``: those naming it, and their children."""
    procs = _processes()
    mine = {os.getpid(), os.getppid()}
    ours = {pid for pid, (_, cmd) in procs.items() if temp_dir in cmd and pid not in mine}
    while True:
        more = {pid for pid, (ppid, _) in procs.items() if ppid in ours} - ours - mine
        if not more:
            return {pid: procs[pid][1] for pid in ours}
        ours |= more


def kill_cluster(temp_dir: str) -> None:
    for _ in range(20):
        pids = cluster_processes(temp_dir)
        if not pids:
            return
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.2)


@dataclasses.dataclass
class Cluster:
    address: str
    temp_dir: str
    env: dict[str, str]

    def processes(self) -> dict[int, str]:
        return cluster_processes(self.temp_dir)


def start_cluster(nodes: int, env_extra: dict[str, str] | None = None):
    """Start ``nodes`` nodes of one CPU each on 127.0.0.1; returns the :class:`Cluster`."""
    temp_dir = tempfile.mkdtemp(prefix="aprt-", dir="/tmp")
    port = free_port()
    env = dict(
        os.environ, RAY_USAGE_STATS_ENABLED="0", TI_SKIP_VERSION_CHECK="ON", RAY_worker_niceness="0"
    )
    env.pop("RAY_ADDRESS", None)
    env.pop("AP_RAY_ADDRESS", None)
    env.update(env_extra or {})
    common = ["--num-cpus=1", "--node-ip-address=127.0.0.1", "--disable-usage-stats"]
    cluster = Cluster(f"127.0.0.1:{port}", temp_dir, env)
    try:
        subprocess.run(
            [
                str(RAY),
                "start",
                "--head",
                f"--port={port}",
                "--include-dashboard=false",
                f"--temp-dir={temp_dir}",
                *common,
            ],
            env=env,
            check=True,
            capture_output=True,
            timeout=180,
        )
        for _ in range(nodes - 1):
            subprocess.run(
                [str(RAY), "start", f"--address={cluster.address}", *common],
                env=env,
                check=True,
                capture_output=True,
                timeout=180,
            )
    except BaseException:
        kill_cluster(temp_dir)
        raise
    return cluster


def stop_cluster(cluster: Cluster) -> None:
    import shutil

    kill_cluster(cluster.temp_dir)
    left = cluster.processes()
    shutil.rmtree(cluster.temp_dir, ignore_errors=True)
    assert not left, f"Ray processes left behind: {left}"


@pytest.fixture(scope="module")
def two_node_cluster():
    """A head and a worker node with one CPU each; the project importable in place."""
    cluster = start_cluster(2, {"PYTHONPATH": str(ROOT)})
    yield cluster
    stop_cluster(cluster)


@pytest.fixture(scope="session")
def ray_helpers():
    """The helpers above, for test modules (they cannot import this one)."""
    import types

    return types.SimpleNamespace(
        free_port=free_port,
        start_cluster=start_cluster,
        stop_cluster=stop_cluster,
        cluster_processes=cluster_processes,
        run_ap=run_ap,
    )


def run_ap(args: list[str], env: dict[str, str], **kwargs) -> subprocess.Popen:
    """``python -m cli ARGS`` in a new process (its own Ray driver) from the project root."""
    env = dict(env, PYTHONPATH=str(ROOT), AP_ARCH="cpu")
    return subprocess.Popen(
        [sys.executable, "-m", "cli", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )
