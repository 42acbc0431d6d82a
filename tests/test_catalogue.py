"""scripts/generate_catalogue.py: a catalogue sharded over torchrun-style workers (RANK,
WORLD_SIZE), here two local processes without torch.distributed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from project_scripts import SCRIPTS, load_script
from test_batch import _recordings, checkpoint  # noqa: F401 (the tiny model fixture)

from elgar_phys.motion.file import load_motion


def test_shares_are_disjoint_and_cover_the_catalogue():
    shard = load_script("generate_catalogue").shard
    items = list(range(11))
    shares = [shard(items, r, 3) for r in range(3)]
    assert sorted(sum(shares, [])) == items and max(map(len, shares)) - min(map(len, shares)) <= 1
    with pytest.raises(SystemExit):
        shard(items, 3, 3)


def test_two_workers_generate_every_recording_once(checkpoint, tmp_path):  # noqa: F811
    wavs = _recordings(tmp_path / "in", seconds=(1.0, 1.0, 1.2))
    listing = tmp_path / "catalogue.txt"
    listing.write_text("".join(f"in/{w.name}\n" for w in wavs))
    out = tmp_path / "out"
    cmd = [sys.executable, str(SCRIPTS / "generate_catalogue.py"), str(listing), "-o", str(out),
           "--checkpoint", str(checkpoint), "--steps", "2", "--no-check", "--device", "cpu"]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", WORLD_SIZE="2",
               ELGAR_PHYS_CACHE=str(tmp_path / "cache"))
    workers = [subprocess.Popen(cmd, env=dict(env, RANK=str(r), LOCAL_RANK=str(r)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
               for r in range(2)]
    for w in workers:
        stdout, stderr = w.communicate(timeout=300)
        assert w.returncode == 0, stderr
    done = {}
    for r in range(2):
        summary = json.loads((out / f"summary.rank{r}.json").read_text())
        done[r] = {Path(f["input"]).name for f in summary["files"]}
    assert done[0] == {w.name for w in wavs[0::2]} and done[1] == {w.name for w in wavs[1::2]}
    assert all(load_motion(out / f"{w.stem}.npz").num_frames > 0 for w in wavs)
