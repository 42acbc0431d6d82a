"""A checkpoint's validation figures (FCD, BSD, implied pitch) on any set's windows, sampled as
training validates: single 5-s windows, DDIM, the clips' score f0 as targets.

    .venv/bin/python scripts/window_pitch.py --model elgar_phys/data/default_model \
        --data DIR [DIR ...] [--steps 20]

The training log's figure uses 4 windows of the run's own val clips; this takes every
non-overlapping window of every split of each set, so it can be read against pieces the model
never saw (scripts/model_table.py: the full long-form generation instead).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import torch
from torch.utils.data import ConcatDataset


def window_metrics(model_dir: Path, data: Path, steps: int, device: str = "cpu"
                   ) -> tuple[int, dict[str, float]]:
    from elgar_phys import train as tr
    from elgar_phys.dataset import WindowDataset
    from elgar_phys.errors import UsageError

    ckpt_config = json.loads((model_dir / "config.json").read_text())
    window = int(ckpt_config["denoiser"]["window"])
    config = tr.TrainConfig.from_dict({
        **ckpt_config.get("train_config", {}), "data": str(data), "batch_size": 1,
        "init_from": str(model_dir), "init_stats": True, "device": device, "num_workers": 0,
        "window": window, "val_ddim_steps": steps})
    dist_info = tr.Distributed(device=torch.device(device))
    s = tr.build(config, dist_info)
    tr.init_weights(model_dir, s, dist_info)
    parts = []
    for split in ("train", "val", "test"):
        try:
            parts.append(WindowDataset(data, split, window=window, hop=window))
        except (UsageError, ValueError):  # a split with no clips
            continue
    s.val_set = ConcatDataset(parts)
    config = replace(config, val_sample_windows=len(s.val_set))
    return len(s.val_set), tr.sample_metrics(s, config, s.ema, dist_info.device)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, default=Path("elgar_phys/data/default_model"))
    p.add_argument("--data", type=Path, nargs="+", required=True)
    p.add_argument("--steps", type=int, default=20, help="DDIM steps (validation's: 20)")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    for data in args.data:
        n, m = window_metrics(args.model, data, args.steps, args.device)
        print(f"{data} ({n} windows): FCD {m['val_fcd_mm']:.2f} mm, BSD {m['val_bsd_mm']:.2f} "
              f"mm, implied pitch {100 * m['val_implied_pitch_accuracy']:.1f} %", flush=True)


if __name__ == "__main__":
    main()
