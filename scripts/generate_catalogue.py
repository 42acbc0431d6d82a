"""A large catalogue of recordings over many workers, one GPU (or CPU process) each.

    torchrun --nproc_per_node 8 scripts/generate_catalogue.py catalogue.txt -o motions/
    RANK=0 WORLD_SIZE=2 .venv/bin/python scripts/generate_catalogue.py catalogue.txt -o out/ &
    RANK=1 WORLD_SIZE=2 .venv/bin/python scripts/generate_catalogue.py catalogue.txt -o out/

Each worker reads its place from the environment torchrun (or a cluster's launcher: Slurm via
`srun` with RANK/WORLD_SIZE exported, a Kubernetes indexed job) sets: RANK and WORLD_SIZE pick
every WORLD_SIZE-th recording of the catalogue starting at RANK, LOCAL_RANK the GPU on its
host. No process group is formed; the workers share nothing but the output folder, which
holds each recording's `<name>.npz` and `<name>.json` and one `summary.rank<R>.json` per
worker. The run resumes like `elgar-phys generate DIR`: a recording whose outputs are there
(made from the same audio with the same settings) is skipped, so a preempted job is simply
started again. Exit code: 0 when every recording of this worker's share passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def shard(items: list, rank: int, world: int) -> list:
    """This worker's share: every `world`-th item from `rank` (balanced for any order)."""
    if not 0 <= rank < world:
        raise SystemExit(f"RANK {rank} is outside WORLD_SIZE {world}")
    return items[rank::world]


def _device(requested: str, local_rank: int) -> str:
    if requested != "auto":
        return requested
    import torch

    return f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("catalogue", type=Path, help="folder of recordings or a .txt list")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--refine", action="store_true")
    parser.add_argument("--no-check", action="store_true")
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--device", default="auto", help="auto: cuda:LOCAL_RANK, else cpu")
    args = parser.parse_args(argv)

    from elgar_phys.errors import UsageError
    from elgar_phys.pipeline import batch
    from elgar_phys.pipeline.generate import GenerateConfig

    rank, world = int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))
    device = _device(args.device, int(os.environ.get("LOCAL_RANK", 0)))
    try:
        catalogue = batch.batch_inputs(args.catalogue)
        batch.check_outputs(catalogue, args.output)  # across the workers, not only within a share
        mine = shard(catalogue, rank, world)
        generate = GenerateConfig(steps=args.steps, seed=args.seed, device=device)
        config = batch.BatchConfig(generate=generate, checkpoint=args.checkpoint,
                                   refine=args.refine, check=not args.no_check)
        args.output.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        results = []
        for _, result in batch.run_batch(mine, args.output, config):
            results.append(result)
            what = result.error if result.status == "error" else result.status
            print(f"rank {rank}: {Path(result.input).name}: {what}"
                  f"{' (done earlier)' if result.skipped else ''}", flush=True)
    except UsageError as err:
        print(f"rank {rank}: error: {err}", file=sys.stderr)
        return 2
    batch.write_summary(results, args.output, config, time.perf_counter() - start,
                  name=f"summary.rank{rank}.json")
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
