"""Time the f0 estimators per second of audio on this machine.

    python scripts/bench_f0.py [AUDIO] [--seconds S] [--methods crepe-tiny crepe-full pyin]

Without AUDIO it times a synthetic 10 s bowed-string-like tone (glide plus vibrato). Weight
loading is timed apart from inference; the cache is not used.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from elgar_phys.audio import PITCH_SR, PitchConfig, crepe_model, estimate_f0, load_audio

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


def bench(name: str, samples: np.ndarray, sr: int) -> None:
    config = METHODS[name]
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("audio", nargs="?", help="audio file (default: synthetic 10 s tone)")
    parser.add_argument("--seconds", type=float, default=None, help="use only the first S seconds")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    args = parser.parse_args()

    if args.audio:
        samples, sr = load_audio(args.audio)
    else:
        samples, sr = synthetic_tone(args.seconds or 10.0), PITCH_SR
    if args.seconds:
        samples = samples[: int(args.seconds * sr)]
    print(f"source: {args.audio or 'synthetic tone'}; cpus={os.cpu_count()} "
          f"torch_threads={torch.get_num_threads()} torch={torch.__version__}")
    for name in args.methods:
        bench(name, samples, sr)


if __name__ == "__main__":
    main()
