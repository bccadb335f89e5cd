"""Data-parallel PPO over several processes: rsl_rl's own distributed training, on the CPU too.

rsl_rl 5.5 trains data-parallel when ``WORLD_SIZE`` > 1 (``torchrun`` sets it, with ``RANK``,
``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT``): every rank collects its own rollout, the PPO
update averages the gradients of every mini-batch over the ranks (``torch.distributed.all_reduce``)
so all ranks apply the same step, the parameters are broadcast from rank 0 when learning starts,
and only rank 0 logs and saves checkpoints. Its set-up, ``OnPolicyRunner._configure_multi_gpu``,
accepts only ``cuda:<LOCAL_RANK>`` with NCCL; :class:`Runner` replaces that one method so the same
training also runs on the CPU with Gloo (tests, machines without GPUs). On CUDA, ``ap train`` makes
each rank see only its own GPU before Taichi starts (:func:`pin_gpu`), since Taichi and torch share
the simulation's memory on one device; the rank's device is then ``cuda`` (its only GPU), and NCCL
runs there. Everything else (the all-reduce, the broadcast, rank 0's logs) is rsl_rl's code.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
from rsl_rl.runners import OnPolicyRunner


@dataclass(frozen=True)
class Ranks:
    """Where this process stands in a ``torchrun`` launch (one process: rank 0 of 1)."""

    world_size: int
    rank: int
    local_rank: int

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def main(self) -> bool:
        """Rank 0: the process that writes the run directory."""
        return self.rank == 0


def ranks() -> Ranks:
    """Read ``WORLD_SIZE``, ``RANK`` and ``LOCAL_RANK`` (torchrun's variables, rsl_rl's too).

    Raises:
        ValueError: a rank outside the world.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if world < 1 or not (0 <= rank < world) or not (0 <= local < world):
        raise ValueError(f"bad torchrun ranks: WORLD_SIZE={world} RANK={rank} LOCAL_RANK={local}")
    return Ranks(world, rank, local)


def pin_gpu(local_rank: int) -> None:
    """Make this process see only the GPU of ``local_rank`` (of those it was given), before Taichi
    or torch touch CUDA."""
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    devices = visible.split(",") if visible else [str(i) for i in range(local_rank + 1)]
    if local_rank >= len(devices):
        raise ValueError(
            f"LOCAL_RANK {local_rank} has no GPU: CUDA_VISIBLE_DEVICES={visible or '(all)'}"
        )
    os.environ["CUDA_VISIBLE_DEVICES"] = devices[local_rank]


class Runner(OnPolicyRunner):
    """rsl_rl's OnPolicyRunner whose distributed set-up also takes the CPU (Gloo)."""

    def _configure_multi_gpu(self) -> None:
        where = ranks()
        self.gpu_world_size = where.world_size
        self.is_distributed = where.distributed
        self.gpu_local_rank = where.local_rank
        self.gpu_global_rank = where.rank
        if not where.distributed:
            self.cfg["multi_gpu"] = None
            return
        self.cfg["multi_gpu"] = {
            "global_rank": where.rank,
            "local_rank": where.local_rank,
            "world_size": where.world_size,
        }
        if self.device == "cpu":
            backend = "gloo"
        elif self.device in ("cuda", "cuda:0") and torch.cuda.device_count() == 1:
            backend = "nccl"  # pin_gpu left this rank one GPU
            torch.cuda.set_device(0)
        else:
            raise ValueError(
                f"distributed training needs the CPU or one GPU per rank, got device "
                f"{self.device!r} with {torch.cuda.device_count()} GPUs visible"
            )
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(
                backend=backend, rank=where.rank, world_size=where.world_size
            )
