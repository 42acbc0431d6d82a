"""A checkpoint's validation figures (FCD, BSD, implied pitch) on any set's windows, sampled as
training validates: single 5-s windows, DDIM, the clips' score f0 as targets.

    .venv/bin/python experiments/window_pitch.py --model elgar_phys/data/default_model \
        --data DIR [DIR ...] [--steps 20]

The training log's figure uses 4 windows of the run's own val clips; this takes every
non-overlapping window of every split of each set, so it can be read against pieces the model
never saw (experiments/model_table.py: the full long-form generation instead).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import torch


def window_metrics(model_dir: Path, data: Path, steps: int, device: str = "cpu"
                   ) -> tuple[int, dict[str, float]]:
    from elgar_phys.model import train as tr

    s, config = tr.checkpoint_on_set(model_dir, data, device, val_ddim_steps=steps)
    s.val_set = tr.all_windows(data, config.window, hop=config.window)
    config = replace(config, val_sample_windows=len(s.val_set))
    return len(s.val_set), tr.sample_metrics(s, config, s.ema, torch.device(device))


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
