"""``ap certify --ray``: the plan's lanes in shards on Ray actors, merged into one result.

A shard is a contiguous range of the plan's lanes (:mod:`certify.runner`); each runs in a
:class:`ShardWorker` actor that initialises Taichi once, on its node's CPU threads (``num_cpus`` =
the threads it asks for) or a GPU, and returns exactly the :class:`certify.runner.RunResults` a
single process gives for those lanes. :func:`certify.runner.merge` joins them, so the report is
built by the same code from the same numbers as a single-process run of the plan.

A shard whose worker is lost (the process or its node died) is submitted again to a fresh actor,
which Ray places wherever a worker fits, up to ``max_attempts`` times; a shard that raises, or that
ran out of attempts, is a :class:`ShardError` naming its lanes and runs. Without an address Ray
starts a local cluster in a private temporary directory and stops it afterwards; ``auto`` joins the
cluster of this machine, ``host:port`` (or ``RAY_ADDRESS``) a remote one. Workers that do not import
this very code get it shipped with the job (Ray's ``working_dir``); its dependencies
(requirements.lock) must be installed on every node, which :func:`connect` checks before any shard
starts.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import shutil
import socket
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from certify.runner import RunResults

# Imports of this module stay light (numpy): a worker imports it to run the probe, which must be
# able to report a missing dependency rather than fail to load.

PROJECT_ROOT = Path(__file__).resolve().parent.parent
"""The directory shipped to the workers (Ray's ``working_dir``): the packages and cli.py."""
SHIP_EXCLUDES = [".git", ".venv", "out", "runs", "tests", "**/__pycache__", "*.mcap", ".ci"]
"""What the workers do not need of :data:`PROJECT_ROOT`."""
PROBE_MODULES = ("numpy", "torch", "taichi", "certify.runner", "taichi_ocean.runtime")
"""Imported on the cluster before any shard starts: the project and its heavy dependencies."""
CODE_PACKAGES = ("taichi_ocean", "vessel", "autopilot", "rl", "certify", "cli.py")
"""What :func:`code_digest` covers: the code and data files a worker runs."""
CONNECT_TIMEOUT_S = 5.0
"""How long a ``host:port`` may take to accept a TCP connection before it counts as unreachable, s."""
PROBE_TIMEOUT_S = 300.0
"""How long the import probe may wait for a worker (a busy cluster, a first ``working_dir``
upload), s."""
POLL_S = 0.5
"""Interval of the progress bar's updates while shards run, s."""
NICENESS_VAR = "RAY_worker_niceness"
LOCAL_NICENESS = 0
"""Niceness increment of a local cluster's workers. Ray's default (15) lets every other process
of the machine go first; a local certification is this user's foreground work, and one process of
it would run at 0."""
NODE_ID_CHARS = 12
"""Characters of a Ray node id kept in report.json (enough to tell nodes apart)."""
LOCAL = "local"
"""The address that starts a private local cluster."""


class ShardError(RuntimeError):
    """A distributed certification that cannot complete: one line naming what and where."""


@dataclass(frozen=True)
class Shard:
    """A contiguous range of lanes and its runs."""

    index: int
    lanes: np.ndarray
    runs: np.ndarray

    def describe(self, count: int) -> str:
        from certify.runner import run_ranges

        return (
            f"shard {self.index + 1} of {count} (lanes {self.lanes[0]}-{self.lanes[-1]}: "
            f"{self.runs.size} {run_ranges(self.runs)})"
        )


def plan_shards(num_lanes: int, total: int, count: int) -> list[Shard]:
    """``count`` shards of nearly equal lane ranges (at most one per lane)."""
    from certify.runner import lane_runs

    count = max(1, min(int(count), num_lanes))
    return [
        Shard(i, lanes, lane_runs(lanes, num_lanes, total))
        for i, lanes in enumerate(np.array_split(np.arange(num_lanes), count))
    ]


def resolve_address(option: str | None) -> str:
    """The cluster to use: ``--ray ADDRESS``, else ``AP_RAY_ADDRESS``, else ``RAY_ADDRESS``, else
    :data:`LOCAL` (a new local cluster)."""
    for value in (option, os.environ.get("AP_RAY_ADDRESS"), os.environ.get("RAY_ADDRESS")):
        if value:
            return value
    return LOCAL


def _reachable(address: str) -> None:
    """Fail fast on a ``host:port`` that accepts no connection (Ray itself waits a minute)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # auto, or a form Ray resolves itself
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise ShardError(
            f"cannot reach the Ray cluster at {address}: {exc.strerror or exc} "
            f"(start one with `ray start --head`, or give its address)"
        ) from None


def code_digest(root: Path = PROJECT_ROOT) -> str:
    """sha256 of the project's files under ``root`` (:data:`CODE_PACKAGES`, caches excluded)."""
    import hashlib

    digest = hashlib.sha256()
    for top in CODE_PACKAGES:
        base = root / top
        files = [base] if base.is_file() else sorted(base.rglob("*"))
        for path in files:
            if path.is_file() and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode() + b"\0")
                digest.update(path.read_bytes())
    return digest.hexdigest()


def _probe() -> dict[str, str]:
    """Runs on a cluster worker: import the project and say where it runs and which code it has."""
    import platform

    for name in PROBE_MODULES:
        importlib.import_module(name)
    import ray

    return {
        "node": ray.get_runtime_context().get_node_id(),
        "host": platform.node(),
        "digest": code_digest(Path(importlib.import_module("certify").__file__).parent.parent),
    }


@contextlib.contextmanager
def connect(address: str, *, num_cpus: int | None = None) -> Iterator[dict[str, Any]]:
    """Connect to (or start) the cluster and find how its workers get the project's code.

    A worker that imports this very code (the same :func:`code_digest`: a local cluster, or one
    whose nodes have the project at hand) runs it in place, without an upload; otherwise it
    connects again with the code as Ray's ``working_dir``.
    Yields what the job ships beyond its environment variables (``{}``: nothing). A local cluster
    lives in a private temporary directory and is stopped on exit.

    Raises:
        ShardError: an unreachable address, or a cluster that cannot import the project.
    """
    import ray

    if address != LOCAL:
        _reachable(address)
    temp_dir = None
    kwargs: dict[str, Any] = {
        "logging_level": "ERROR",
        "log_to_driver": False,
        "configure_logging": False,
        "runtime_env": {"env_vars": {"TI_SKIP_VERSION_CHECK": "ON"}},
    }
    if address == LOCAL:
        # A short private path: Ray's sockets live under it (Unix socket paths are short).
        temp_dir = tempfile.mkdtemp(prefix="apray-", dir="/tmp" if os.path.isdir("/tmp") else None)
        kwargs |= {"num_cpus": num_cpus, "include_dashboard": False, "_temp_dir": temp_dir}
    try:
        _init(address, kwargs)
        ours = code_digest()
        env: dict[str, Any] = {}
        try:
            found = _run_probe(address)
        except ShardError:
            found = None
        if found is None or found["digest"] != ours:
            # Ray uploads a local directory only for the whole job: connect again with it.
            ray.shutdown()
            env = {"working_dir": str(PROJECT_ROOT), "excludes": SHIP_EXCLUDES}
            kwargs["runtime_env"] = kwargs["runtime_env"] | env
            _init(address, kwargs)
            _run_probe(address)
        yield env
    finally:
        if ray.is_initialized():
            ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)


def _init(address: str, kwargs: dict[str, Any]) -> None:
    """``ray.init``; a local cluster's workers get this process's priority (:data:`LOCAL_NICENESS`)."""
    import ray

    saved = os.environ.get(NICENESS_VAR)
    if address == LOCAL and saved is None:
        os.environ[NICENESS_VAR] = str(LOCAL_NICENESS)
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ShardError(f"cannot connect to the Ray cluster at {address}: {message}") from None
    finally:
        if saved is None:
            os.environ.pop(NICENESS_VAR, None)


def _run_probe(address: str) -> dict[str, str]:
    """:func:`_probe` on a cluster worker; a one-line error if it fails."""
    import ray

    task = ray.remote(num_cpus=0)(_probe)
    try:
        return ray.get(task.remote(), timeout=PROBE_TIMEOUT_S)
    except ray.exceptions.GetTimeoutError:
        raise ShardError(
            f"the Ray cluster at {address} ran no task within {PROBE_TIMEOUT_S:g} s"
        ) from None
    except (ray.exceptions.RayTaskError, ray.exceptions.RuntimeEnvSetupError) as exc:
        raise ShardError(
            f"the Ray cluster at {address} cannot run the project: {_one_line(exc)} "
            f"(install requirements.lock on every node)"
        ) from None


def _one_line(exc: BaseException) -> str:
    """The last line of a worker's traceback (the exception itself), or the message."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        text = str(cause).strip().splitlines()
        return f"{type(cause).__name__}: {text[0]}" if text else type(cause).__name__
    lines = [line for line in str(exc).strip().splitlines() if line.strip()]
    return lines[-1].strip() if lines else type(exc).__name__


class ShardWorker:
    """A Ray actor (``ray.remote(ShardWorker)``): Taichi initialised once, then shards of a plan.

    Args:
        arch, threads: :func:`taichi_ocean.runtime.init`'s (the actor asks Ray for ``threads``
            CPUs, or a GPU for a GPU arch).
        setup: ``"module:function"`` hooks called once before any shard (the composition root's
            registrations, e.g. the learned allocator).
    """

    def __init__(self, arch: str, threads: int, setup: Sequence[str] = ()) -> None:
        import time

        start = time.perf_counter()
        import torch

        from taichi_ocean import runtime

        self.info = runtime.init(arch, threads)
        if self.info.arch == "cpu":
            torch.set_num_threads(1)  # beside Taichi's pool (certify/commands.py says why)
        for hook in setup:
            module, _, name = hook.partition(":")
            getattr(importlib.import_module(module), name)()
        self.start_s = time.perf_counter() - start
        """Imports, Taichi start-up and setup hooks, s (not part of the report: it varies)."""

    def run(self, job: dict[str, Any], shard: int, lanes: np.ndarray, progress) -> tuple:
        """Simulate ``lanes`` of ``job``'s plan; returns (RunResults, where-it-ran record)."""
        import platform

        import ray

        from certify.runner import simulate

        class Report:
            def update(self, n: int) -> None:
                progress.add.remote(shard, int(n))

        results = simulate(
            job["plan"],
            job["config"],
            job["allocator"],
            job["end_config"],
            boat=job["boat"],
            progress=Report(),
            lanes=lanes,
        )
        where = {
            "node": ray.get_runtime_context().get_node_id()[:NODE_ID_CHARS],
            "ip": ray.util.get_node_ip_address(),
            "host": platform.node(),
            "arch": self.info.arch,
            "threads": self.info.threads,
            "pid": os.getpid(),
            "start_s": self.start_s,
            "simulate_s": results.wall_s,
        }
        return results, where


class Progress:
    """A Ray actor counting ended runs per shard (a retried shard starts again from 0)."""

    def __init__(self) -> None:
        self.done: dict[int, int] = {}

    def add(self, shard: int, n: int) -> None:
        self.done[shard] = self.done.get(shard, 0) + n

    def restart(self, shard: int) -> None:
        self.done[shard] = 0

    def total(self) -> int:
        return sum(self.done.values())


def run_sharded(
    plan,
    config,
    allocator: str,
    end_config,
    *,
    boat,
    arch: str,
    threads: int,
    shards: int | None = None,
    setup: Sequence[str] = (),
    progress=None,
    max_attempts: int = 3,
    timings: list[dict[str, float]] | None = None,
) -> tuple[RunResults, list[dict[str, Any]]]:
    """Simulate ``plan`` in shards on the connected cluster (:func:`connect`) and merge them.

    Args:
        plan, config, allocator, end_config, boat: as :func:`certify.runner.simulate`.
        arch, threads: of every worker (a GPU arch asks for one GPU per worker).
        shards: shard count (default: as many as workers fit in the cluster's CPUs, or GPUs).
        setup: hooks every worker calls once (:class:`ShardWorker`).
        progress: a tqdm-like ``update(n)`` over the whole plan, or None.
        max_attempts: submissions of a shard whose worker is lost before giving up.
        timings: if given, receives per shard its worker's start-up and simulation times, s.

    Returns:
        The merged results and one record per shard (lanes, runs, node, batch size, control
        steps, attempts), for report.json's ``execution``.

    Raises:
        ShardError: a shard that failed (naming its lanes and runs) or lost its worker
            ``max_attempts`` times.
    """
    import ray

    from certify.runner import lane_count, merge

    timings = timings if timings is not None else []

    resources = ray.cluster_resources()
    arch = arch.lower()
    gpu = arch in ("cuda", "vulkan") or (arch == "auto" and resources.get("GPU", 0) >= 1)
    per_worker = {"num_cpus": 1 if gpu else threads, "num_gpus": 1 if gpu else 0}
    capacity = (
        int(resources.get("GPU", 0)) if gpu else int(resources.get("CPU", 0)) // max(threads, 1)
    )
    if capacity < 1:
        need = "a GPU" if gpu else f"{threads} CPUs"
        raise ShardError(f"the Ray cluster has no room for a worker ({need} each): {resources}")
    total = plan.num_runs
    num_lanes = lane_count(plan, config)
    layout = plan_shards(num_lanes, total, shards or capacity)
    workers = min(capacity, len(layout))
    job = ray.put(
        {
            "plan": plan,
            "config": config,
            "allocator": allocator,
            "end_config": end_config,
            "boat": boat,
        }
    )
    actor_cls = ray.remote(ShardWorker).options(max_restarts=0, **per_worker)
    counter = ray.remote(Progress).options(num_cpus=0).remote()
    lost = (
        ray.exceptions.RayActorError,
        ray.exceptions.WorkerCrashedError,
        ray.exceptions.ObjectLostError,
        ray.exceptions.NodeDiedError,
    )
    queue = list(layout)
    attempts = {s.index: 0 for s in layout}
    idle = [actor_cls.remote(arch, threads, tuple(setup)) for _ in range(workers)]
    running: dict[Any, tuple[Shard, Any]] = {}
    done: dict[int, tuple[RunResults, dict[str, Any]]] = {}
    shown = 0
    try:
        while queue or running:
            while queue and idle:
                shard, actor = queue.pop(0), idle.pop()
                attempts[shard.index] += 1
                ray.get(counter.restart.remote(shard.index))
                ref = actor.run.remote(job, shard.index, shard.lanes, counter)
                running[ref] = (shard, actor)
            ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_S)
            for ref in ready:
                shard, actor = running.pop(ref)
                try:
                    done[shard.index] = ray.get(ref)
                    idle.append(actor)
                except lost as exc:
                    ray.kill(actor, no_restart=True)
                    if attempts[shard.index] >= max_attempts:
                        raise ShardError(
                            f"{shard.describe(len(layout))} lost its worker "
                            f"{attempts[shard.index]} times; last: {_one_line(exc)}"
                        ) from None
                    queue.insert(0, shard)  # again, on a fresh worker wherever one fits
                    idle.append(actor_cls.remote(arch, threads, tuple(setup)))
                except ray.exceptions.RayTaskError as exc:
                    raise ShardError(
                        f"{shard.describe(len(layout))} failed: {_one_line(exc)}"
                    ) from None
            if progress is not None:
                now = int(ray.get(counter.total.remote()))
                if now > shown:
                    progress.update(now - shown)
                    shown = now
    finally:
        for actor in idle + [a for _, a in running.values()]:
            ray.kill(actor, no_restart=True)
        ray.kill(counter, no_restart=True)
    if progress is not None and total > shown:
        progress.update(total - shown)
    parts = [done[s.index][0] for s in layout]
    timings.extend({k: done[s.index][1][k] for k in ("start_s", "simulate_s")} for s in layout)
    records = [
        {
            "lanes": [int(s.lanes[0]), int(s.lanes[-1])],
            "runs": int(s.runs.size),
            "node": done[s.index][1]["node"],
            "ip": done[s.index][1]["ip"],
            "host": done[s.index][1]["host"],
            "arch": done[s.index][1]["arch"],
            "batch_size": done[s.index][0].batch_size,
            "control_steps": done[s.index][0].control_steps,
            "attempts": attempts[s.index],
        }
        for s in layout
    ]
    return merge(parts, total), records
