"""Throughput of ``ap certify --ray`` against one process, measured side by side.

    python -m certify.throughput --runs 200 --waypoints 10 --repeats 2 --workers 2

One plan, simulated alternately in this process (Taichi on ``--workers`` x ``--worker-threads``
threads) and on a local Ray cluster of ``--workers`` actors of ``--worker-threads`` threads each
(``--workers 1 --worker-threads 2``: Ray's own overhead alone; the cluster is started once, outside the
timing; each Ray measurement includes creating the actors, Taichi's start-up in them and shipping
the plan). Prints run-steps per second of each measurement, their medians and the ratio Ray /
single process; a busy machine slows both alike, so the ratio is what to quote. The per-run
metrics of the two are checked to be identical. Not part of the test suite (bench/ measures the
physics only and may not import certify).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200, help="reliability runs of the plan")
    parser.add_argument("--waypoints", type=int, default=10, help="waypoints per track")
    parser.add_argument("--repeats", type=int, default=2, help="measurements of each side")
    parser.add_argument("--workers", type=int, default=2, help="Ray workers = local threads")
    parser.add_argument(
        "--worker-threads", type=int, default=1, help="Taichi threads of each Ray worker"
    )
    parser.add_argument("--allocator", default="pid")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import numpy as np
    import torch

    from autopilot.config import load_autopilot_config
    from certify.distributed import connect, run_sharded
    from certify.runner import simulate
    from certify.scenarios import build_plan, load_certify_config
    from taichi_ocean import runtime
    from vessel.config import load_boat_config

    base = load_certify_config()
    config = dataclasses.replace(
        base, track=dataclasses.replace(base.track, num_waypoints=args.waypoints)
    )
    boat = load_boat_config()
    end = load_autopilot_config().end
    plan = build_plan(config, args.seed, boat.top_speed_ms, len(boat.drives), runs=args.runs)
    runtime.init("cpu", args.workers * args.worker_threads)
    torch.set_num_threads(1)
    rows = []
    with connect("local", num_cpus=args.workers * args.worker_threads):
        reference = None
        for repeat in range(args.repeats):
            for side in ("single", "ray"):
                start = time.perf_counter()
                timings: list[dict[str, float]] = []
                if side == "single":
                    res = simulate(plan, config, args.allocator, end, boat=boat)
                else:
                    res, _ = run_sharded(
                        plan,
                        config,
                        args.allocator,
                        end,
                        boat=boat,
                        arch="cpu",
                        threads=args.worker_threads,
                        shards=args.workers,
                        timings=timings,
                    )
                wall = time.perf_counter() - start
                if reference is None:
                    reference = res
                same = all(
                    np.array_equal(getattr(res, n), getattr(reference, n))
                    for n in ("time_s", "cte_mean_m", "cte_max_m", "reason")
                )
                rows.append(
                    {
                        "repeat": repeat,
                        "side": side,
                        "wall_s": wall,
                        "run_steps_per_s": res.run_steps / wall,
                        "same_metrics": same,
                        "shard_timings_s": timings,
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
    med = {
        side: statistics.median(r["run_steps_per_s"] for r in rows if r["side"] == side)
        for side in ("single", "ray")
    }
    summary = {
        "runs": plan.num_runs,
        "workers": args.workers,
        "worker_threads": args.worker_threads,
        "median_run_steps_per_s": med,
        "ratio_ray_to_single": med["ray"] / med["single"],
        "all_metrics_identical": all(r["same_metrics"] for r in rows),
    }
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
