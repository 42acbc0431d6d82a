"""scripts/train_default.sh: the recipe lines pass the commands their comments say."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

RECIPE = Path(__file__).resolve().parents[1] / "scripts" / "train_default.sh"


def recipe_argv(tmp_path: Path, target: str) -> list[str]:
    """Run one recipe line with BIN's programs replaced by one that records its argv."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    log = tmp_path / "argv.txt"
    for name in ("elgar-phys", "python", "torchrun"):
        fake = bin_dir / name
        fake.write_text(f'#!/bin/sh\necho "{name} $*" >> "{log}"\n')
        fake.chmod(0o755)
    env = {**os.environ, "BIN": str(bin_dir)}
    subprocess.run(["bash", str(RECIPE), target], check=True, env=env, capture_output=True)
    return log.read_text().split()


def test_the_stage7_set_is_the_2_hour_seed_10_build_on_one_gpu(tmp_path):
    argv = recipe_argv(tmp_path, "stage7-data")
    assert argv == ["elgar-phys", "synth", "--out", "data/synth2h_stage7", "--hours", "2",
                    "--seed", "10", "--device", "cuda", "--jobs", "15", "--batch-frames",
                    "72000", "--clip-seconds", "30"]


def test_stage6_fine_tunes_stage5_with_hand_8_and_bow_2(tmp_path):
    line = " ".join(recipe_argv(tmp_path, "stage6"))
    assert line.startswith("elgar-phys train --data data/synth1h_stage6 ")
    for part in ("--steps 7000", "--lr 3e-4", "--init-from runs/stage5/final", "--w-hand 8",
                 "--w-bow 2", "--ablation hicl_bicl", "--config compact"):
        assert part in line


def test_no_target_prints_the_usage_and_exits_2(tmp_path):
    done = subprocess.run(["bash", str(RECIPE)], capture_output=True, text=True)
    assert done.returncode == 2
    assert "train_default.sh shipped" in done.stdout
    assert "train_default.sh stage7-data" in done.stdout
