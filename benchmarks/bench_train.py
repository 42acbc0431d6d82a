"""Training throughput, eager against `train --compile`, on one device.

    .venv/bin/python benchmarks/bench_train.py --data DIR [--config compact] [--batch-size 64] \
        [--steps 300] [--warm 50] [--device cuda] [--modes eager compile]

Each mode trains a fresh run of --steps steps on the set in a temporary folder (no
validation, no checkpoint before the last step) and prints its steady wall-clock steps per
second, from the log windows after the first --warm steps (where compiling happens), and the
seconds those first steps took. Both modes run in this one process, so their ratio holds on a
noisy machine.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from elgar_phys.model.train import TrainConfig, train, wall_steps_per_s


def steady_steps_per_s(log: Path, warm: int, batch: int) -> float:
    rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    rates = [wall_steps_per_s(x, batch) for x in rows
             if x.get("split") == "train" and x["step"] > warm]
    return sum(rates) / len(rates) if rates else float("nan")


def bench(mode: str, args: argparse.Namespace, root: Path) -> dict:
    out = root / mode
    config = TrainConfig(data=str(args.data), out=str(out), config=args.config,
                         batch_size=args.batch_size, steps=args.steps, warmup_steps=10,
                         checkpoint_every=args.steps, keep_checkpoints=1,
                         val_every=10 * args.steps, log_every=args.log_every,
                         num_workers=args.num_workers, device=args.device, progress=False,
                         resume=False, compile=mode == "compile")
    began = time.perf_counter()
    train(config)
    wall = time.perf_counter() - began
    rate = steady_steps_per_s(out / "log.jsonl", args.warm, args.batch_size)
    warm_s = wall - (args.steps - args.warm) / rate
    return {"mode": mode, "steps_per_s": rate, "first_steps_s": warm_s, "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a synthetic set's folder")
    ap.add_argument("--config", default="compact")
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warm", type=int, default=50, help="steps left out of the rate")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--num-workers", type=int, default=4)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    ap.add_argument("--modes", nargs="+", choices=("eager", "compile"),
                    default=["eager", "compile"])
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.warm >= args.steps:
        ap.error("--warm must be below --steps")
    with tempfile.TemporaryDirectory() as tmp:
        rows = [bench(mode, args, Path(tmp)) for mode in args.modes]
    base = rows[0]["steps_per_s"]
    print(f"{args.config}, batch {args.batch_size}, {args.steps} steps on {args.device}")
    print("| mode | steps/s | vs first | start-up + first steps s | wall s |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['mode']} | {r['steps_per_s']:.2f} | {r['steps_per_s'] / base:.2f}x | "
              f"{r['first_steps_s']:.1f} | {r['wall_s']:.1f} |")


if __name__ == "__main__":
    main()
