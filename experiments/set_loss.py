"""A checkpoint's diffusion losses on the windows of one or more sets, with fixed noise.

    .venv/bin/python experiments/set_loss.py --model elgar_phys/data/default_model \
        --data DIR [DIR ...] [--split all] [--windows 256]

Each set is normalised with the checkpoint's own statistics, so the figures compare how well
one model fits different sets (its training set against pieces it never saw, or sets built on
different devices) term by term, as the training log writes them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def set_losses(model_dir: Path, data: Path, split: str, windows: int, device: str,
               seed: int = 0) -> tuple[int, dict[str, float]]:
    import torch

    from elgar_phys.model import train as tr

    s, config = tr.checkpoint_on_set(model_dir, data, device, seed=seed)
    splits = ("train", "val", "test") if split == "all" else (split,)
    dataset = tr.all_windows(data, config.window, config.hop, splits)
    pick = np.linspace(0, len(dataset) - 1, min(windows, len(dataset))).round().astype(int)
    losses = tr.mean_loss_terms(s, config, s.ema, dataset, pick.tolist(),
                                torch.device(device))
    return len(pick), losses


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, default=Path("elgar_phys/data/default_model"))
    p.add_argument("--data", type=Path, nargs="+", required=True)
    p.add_argument("--split", default="all", choices=("all", "train", "val", "test"))
    p.add_argument("--windows", type=int, default=256, help="windows per set, spread evenly")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    for data in args.data:
        n, losses = set_losses(args.model, data, args.split, args.windows, args.device)
        terms = " ".join(f"{k} {v:.4f}" for k, v in sorted(losses.items()))
        print(f"{data} ({n} windows): {terms}", flush=True)


if __name__ == "__main__":
    main()
