"""DDP on CPU: two gloo processes train like one process with the same global batch."""

from __future__ import annotations

import json
import os
import socket

import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file, save_file
from synthetic_dataset import make_dataset

from elgar_phys.model import checkpoint as ckpt
from elgar_phys.model.train import TrainConfig, train

STEPS = 4


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, config: dict, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    result = train(TrainConfig.from_dict(config))
    weights = {k: v.detach().contiguous() for k, v in result.model.state_dict().items()}
    save_file(weights, os.path.join(out, f"rank{rank}.safetensors"))


def _config(data, out) -> TrainConfig:
    return TrainConfig(data=str(data), out=str(out), config="tiny", dropout=0.0, batch_size=4,
                       steps=STEPS, warmup_steps=1, checkpoint_every=1, keep_checkpoints=10,
                       val_every=100, log_every=1, window=30, hop=15, num_workers=0,
                       val_windows=2, val_sample_windows=0, progress=False, device="cpu")


def _losses(out):
    lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    return [x["total"] for x in lines if x["split"] == "train"]


def _weights(path):
    return ckpt.verified_tensors(path, ckpt.read_config(path), ckpt.MODEL_FILE)


def test_two_gloo_processes_match_one_process(tmp_path):
    torch.set_num_threads(1)
    # Every frame voiced: the contact losses average over voiced frames per process, so with
    # rests the two-process mean of per-process means would weigh frames slightly differently.
    data = make_dataset(tmp_path / "data", clips=6, frames=60, rests=False)
    two = _config(data, tmp_path / "two")
    mp.spawn(_worker, args=(2, _free_port(), two.to_dict(), str(tmp_path)), nprocs=2,
             join=True)
    rank0 = load_file(str(tmp_path / "rank0.safetensors"))
    rank1 = load_file(str(tmp_path / "rank1.safetensors"))
    for key in rank0:
        assert torch.equal(rank0[key], rank1[key]), key

    one = train(_config(data, tmp_path / "one"))
    losses_one, losses_two = _losses(tmp_path / "one"), _losses(tmp_path / "two")
    assert len(losses_one) == len(losses_two) == STEPS
    for a, b in zip(losses_one, losses_two, strict=True):
        assert abs(a - b) <= 1e-4 * abs(a), (a, b)
    # Weights agree to well within what the last steps moved them (float reduction order and
    # Adam's normalisation are the only differences).
    single = one.model.state_dict()
    early = _weights(tmp_path / "one" / "checkpoints" / "step_0000001")
    diff = sum(float((rank0[k] - single[k]).square().sum()) for k in single) ** 0.5
    moved = sum(float((single[k] - early[k]).square().sum()) for k in single) ** 0.5
    assert moved > 0 and diff < 1e-2 * moved, (diff, moved)
    saved = _weights(tmp_path / "two" / "checkpoints" / f"step_{STEPS:07d}")
    assert all(torch.equal(saved[k], rank0[k]) for k in saved)
