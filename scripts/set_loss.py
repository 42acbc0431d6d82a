"""A checkpoint's diffusion losses on the windows of one or more sets, with fixed noise.

    .venv/bin/python scripts/set_loss.py --model elgar_phys/data/default_model \
        --data DIR [DIR ...] [--split all] [--windows 256]

Each set is normalised with the checkpoint's own statistics, so the figures compare how well
one model fits different sets (its training set against pieces it never saw, or sets built on
different devices) term by term, as the training log writes them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch


def set_losses(model_dir: Path, data: Path, split: str, windows: int, device: str,
               seed: int = 0) -> tuple[int, dict[str, float]]:
    from elgar_phys import train as tr
    from elgar_phys.dataset import WindowDataset
    from elgar_phys.errors import UsageError

    ckpt_config = json.loads((model_dir / "config.json").read_text())
    # The checkpoint's own run settings (named config, loss weights), on this set.
    trained = ckpt_config.get("train_config", {})
    config = tr.TrainConfig.from_dict({
        **trained, "data": str(data), "batch_size": 1, "init_from": str(model_dir),
        "init_stats": True, "device": device, "seed": seed, "num_workers": 0,
        "window": int(ckpt_config["denoiser"]["window"]),
        "hop": int(trained.get("hop", ckpt_config["denoiser"]["window"] // 5))})
    dist_info = tr.Distributed(device=torch.device(device))
    s = tr.build(config, dist_info)
    tr.init_weights(model_dir, s, dist_info)
    splits = ("train", "val", "test") if split == "all" else (split,)
    sets = []
    for part in splits:
        try:
            sets.append(WindowDataset(data, part, window=config.window, hop=config.hop))
        except (UsageError, ValueError):  # a split with no clips
            continue
    items = [(d, i) for d in sets for i in range(len(d))]
    pick = np.linspace(0, len(items) - 1, min(windows, len(items))).round().astype(int)
    totals: dict[str, float] = {}
    with torch.no_grad():
        for start in range(0, len(pick), 16):
            chunk = [items[k] for k in pick[start:start + 16]]
            batch = tr.to_device(tr._collate([d[i] for d, i in chunk]), dist_info.device)
            g = tr.step_generator(seed + 99_991, start, dist_info.device)
            terms = tr.loss_terms(s, s.ema, batch, g, len(chunk), dist_info, config,
                                  cond_drop=0.0)
            for k, v in terms.items():
                totals[k] = totals.get(k, 0.0) + float(v) * len(chunk)
    return len(pick), {k: v / len(pick) for k, v in totals.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, default=Path("elgar_phys/data/default_model"))
    p.add_argument("--data", type=Path, nargs="+", required=True)
    p.add_argument("--split", default="all", choices=("all", "train", "val", "test"))
    p.add_argument("--windows", type=int, default=256, help="windows per set, spread evenly")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    torch.manual_seed(0)
    for data in args.data:
        n, losses = set_losses(args.model, data, args.split, args.windows, args.device)
        terms = " ".join(f"{k} {v:.4f}" for k, v in sorted(losses.items()))
        print(f"{data} ({n} windows): {terms}", flush=True)


if __name__ == "__main__":
    main()
