"""``ap train`` under torchrun: rsl_rl's data-parallel PPO with two Gloo processes on the CPU. The
reference is torch.distributed's semantics: ranks that start from different weights and collect
different rollouts hold identical weights after the update only if rank 0's weights were broadcast
and every gradient was all-reduced."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from rl import distributed
from rl.config import DEFAULT_CONFIG_PATH

ROOT = Path(__file__).resolve().parents[2]
NUM_ENVS, ITERATIONS, SEED = 8, 2, 4

# Each rank records its first observations and its actor's weights before and after learning.
RANK_SCRIPT = """
import os, sys
from pathlib import Path
import torch
from rl import distributed

out, config = Path(sys.argv[1]), sys.argv[2]
rank = int(os.environ["RANK"])
learn = distributed.Runner.learn

def actor(runner):
    return {k: v.detach().clone() for k, v in runner.alg.actor.state_dict().items()}

def recorded(self, *args, **kwargs):
    obs, before = self.env.get_observations()["policy"].clone(), actor(self)
    learn(self, *args, **kwargs)
    torch.save({"obs": obs, "before": before, "after": actor(self)}, out / f"rank{rank}.pt")

distributed.Runner.learn = recorded
from cli import main
main(["--threads", "1", "train", "--arch", "cpu", "--no-progress", "--update-threads", "1",
      "--no-pretrain", "--envs", sys.argv[3], "--iterations", sys.argv[4], "--config", config,
      "--seed", sys.argv[5], "--out", str(out / "run")], standalone_mode=False)
"""


def test_ranks_come_from_torchruns_variables(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    assert distributed.ranks() == distributed.Ranks(1, 0, 0) and distributed.ranks().main
    monkeypatch.setenv("WORLD_SIZE", "4")
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("LOCAL_RANK", "1")
    where = distributed.ranks()
    assert where.distributed and not where.main and where.local_rank == 1
    monkeypatch.setenv("RANK", "4")
    with pytest.raises(ValueError, match="RANK=4"):
        distributed.ranks()


def test_each_rank_sees_only_its_gpu(monkeypatch):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,5")
    distributed.pin_gpu(1)
    assert os.environ["CUDA_VISIBLE_DEVICES"] == "5"
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES")
    distributed.pin_gpu(1)
    assert os.environ["CUDA_VISIBLE_DEVICES"] == "1"
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0")
    with pytest.raises(ValueError, match="LOCAL_RANK 1 has no GPU"):
        distributed.pin_gpu(1)


@pytest.mark.slow
def test_two_gloo_ranks_train_one_policy_and_rank_0_alone_writes_the_run(tmp_path):
    config = tmp_path / "train.toml"  # 2 mini-batches: 8 environments in groups of 4
    config.write_text(
        DEFAULT_CONFIG_PATH.read_text().replace("num_mini_batches = 8 ", "num_mini_batches = 2 ")
    )
    script = tmp_path / "rank.py"
    script.write_text(RANK_SCRIPT)
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    env.update(TI_SKIP_VERSION_CHECK="ON", OMP_NUM_THREADS="1")
    launch = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
    ]
    args = [str(tmp_path), str(config), str(NUM_ENVS), str(ITERATIONS), str(SEED)]
    done = subprocess.run(
        [*launch, str(script), *args],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(2)]
    # Own seeds: different boats and different initial weights...
    assert not torch.equal(ranks[0]["obs"], ranks[1]["obs"])
    assert any(
        not torch.equal(ranks[0]["before"][k], ranks[1]["before"][k]) for k in ranks[0]["before"]
    )
    # ...one policy after two updates on different rollouts, and the updates moved it.
    for name, weight in ranks[0]["after"].items():
        torch.testing.assert_close(ranks[1]["after"][name], weight, rtol=0, atol=0)
    assert any(
        not torch.equal(ranks[0]["after"][k], ranks[0]["before"][k]) for k in ranks[0]["after"]
    )
    # Rank 0 alone wrote the run: one TensorBoard writer, its checkpoints, one summary and export.
    run = tmp_path / "run"
    assert len(list(run.glob("events.out.tfevents.*"))) == 1
    assert sorted(p.name for p in run.glob("model_*.pt")) == ["model_0.pt", "model_1.pt"]
    saved = torch.load(run / "model_1.pt", weights_only=False)["actor_state_dict"]
    for name, weight in saved.items():
        torch.testing.assert_close(weight, ranks[1]["after"][name], rtol=0, atol=0)
    summary = json.loads((run / "training_summary.json").read_text())
    assert summary["distributed"] == {"world_size": 2, "rank": 0, "seeds": [SEED, SEED + 1]}
    assert summary["env_steps"] == 2 * ITERATIONS * NUM_ENVS * 64  # both ranks' steps
    assert done.stdout.count("policy exported") == 1
