"""Time the f0 estimators per second of audio on this machine.

    python benchmarks/bench_f0.py [AUDIO] [--seconds S] [--methods crepe-tiny crepe-full pyin]
        [--batch-sizes 64 512] [--repeats N]
    python benchmarks/bench_f0.py --networks [--capacities full tiny] [--frames 256]

Without AUDIO it times a synthetic 10 s bowed-string-like tone (glide plus vibrato). Weight
loading is timed apart from inference; the cache is not used. --batch-sizes times CREPE at each
number of frames per forward pass (`PitchConfig.batch_size`), alternating over --repeats
rounds, and says whether the tracks are the same. --networks times the project's CREPE network
(`elgar_phys.audio.crepe_net`) against torchcrepe's own on the same frames, alternating over
--repeats rounds (best of each kept), and prints their largest activation difference.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
import torch

from elgar_phys.audio.decode import PITCH_SR, load_audio
from elgar_phys.audio.f0 import PitchConfig, crepe_model, estimate_f0, torchcrepe_model

METHODS = {
    "crepe-tiny": PitchConfig(method="crepe", model="tiny"),
    "crepe-full": PitchConfig(method="crepe", model="full"),
    "pyin": PitchConfig(method="pyin"),
}


def synthetic_tone(seconds: float, sr: int = PITCH_SR) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    f0 = 110.0 * 2.0 ** (t / seconds * 2) * 2.0 ** (0.3 / 12 * np.sin(2 * np.pi * 5.5 * t))
    phase = 2 * np.pi * np.cumsum(f0) / sr
    return (0.3 * sum(np.sin(k * phase) / k for k in range(1, 8))).astype(np.float32)


def bench(name: str, samples: np.ndarray, sr: int, batch_size: int | None = None):
    config = METHODS[name]
    if batch_size is not None and config.method == "crepe":
        config = dataclasses.replace(config, batch_size=batch_size)
        name = f"{name}/{batch_size}"
    load_s = 0.0
    if config.method == "crepe":
        start = time.perf_counter()
        crepe_model(config.model, config.device)
        load_s = time.perf_counter() - start
    start = time.perf_counter()
    track = estimate_f0(samples, sr, config)
    elapsed = time.perf_counter() - start
    seconds = len(samples) / sr
    print(f"{name:11s} {elapsed:8.2f} s for {seconds:.1f} s audio = {elapsed / seconds:6.3f} s per "
          f"audio second ({seconds / elapsed:5.1f}x real time), {len(track)} frames, "
          f"{track.voiced.mean():.0%} voiced, weights load {load_s:.2f} s")
    return track


def compare_networks(capacities: list[str], frames: int, repeats: int, batch: int = 64) -> None:
    """Milliseconds per frame of both CREPE networks, and how far their activations differ."""
    rng = np.random.default_rng(0)
    x = torch.from_numpy(rng.standard_normal((frames, 1024)).astype(np.float32))
    for capacity in capacities:
        nets = {"torchcrepe": torchcrepe_model(capacity), "crepe_net": crepe_model(capacity)}
        best = dict.fromkeys(nets, float("inf"))
        outs = {}
        with torch.inference_mode():
            for net in nets.values():
                net(x[:batch])  # warm-up
            for _ in range(repeats):
                for name, net in nets.items():
                    start = time.perf_counter()
                    outs[name] = torch.cat([net(x[i:i + batch]) for i in range(0, frames, batch)])
                    best[name] = min(best[name], time.perf_counter() - start)
        diff = (outs["torchcrepe"] - outs["crepe_net"]).abs().max().item()
        ms = {name: 1000 * seconds / frames for name, seconds in best.items()}
        print(f"crepe-{capacity}: torchcrepe {ms['torchcrepe']:.2f} ms/frame, crepe_net "
              f"{ms['crepe_net']:.2f} ms/frame ({ms['torchcrepe'] / ms['crepe_net']:.2f}x), "
              f"largest activation difference {diff:.1e}, {frames} frames, batches of {batch}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("audio", nargs="?", help="audio file (default: synthetic 10 s tone)")
    parser.add_argument("--seconds", type=float, default=None, help="use only the first S seconds")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[None])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--networks", action="store_true",
                        help="time torchcrepe's network against the project's")
    parser.add_argument("--capacities", nargs="+", default=["full", "tiny"])
    parser.add_argument("--frames", type=int, default=256, help="frames for --networks")
    args = parser.parse_args()
    if args.networks:
        print(f"cpus={os.cpu_count()} torch_threads={torch.get_num_threads()} "
              f"torch={torch.__version__}")
        compare_networks(args.capacities, args.frames, max(1, args.repeats))
        return

    if args.audio:
        samples, sr = load_audio(args.audio)
    else:
        samples, sr = synthetic_tone(args.seconds or 10.0), PITCH_SR
    if args.seconds:
        samples = samples[: int(args.seconds * sr)]
    print(f"source: {args.audio or 'synthetic tone'}; cpus={os.cpu_count()} "
          f"torch_threads={torch.get_num_threads()} torch={torch.__version__}")
    for name in args.methods:
        tracks = {}
        for _ in range(args.repeats):
            for batch_size in args.batch_sizes:
                tracks[batch_size] = bench(name, samples, sr, batch_size)
        first = tracks[args.batch_sizes[0]]
        for batch_size, track in tracks.items():
            if batch_size != args.batch_sizes[0]:
                same = np.array_equal(track.f0_hz, first.f0_hz) and np.array_equal(
                    track.voiced, first.voiced)
                print(f"{name}: batch {batch_size} against {args.batch_sizes[0]}: "
                      f"{'the same track' if same else 'a different track'}")


if __name__ == "__main__":
    main()
