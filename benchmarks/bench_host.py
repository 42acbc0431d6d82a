"""The host-side work of one generation, the part a fast GPU does not shorten.

    .venv/bin/python benchmarks/bench_host.py --seconds 10

Times, for a synthetic recording of that length: the features without the pitch network
(its activations are computed once and replayed, so what remains is the framing, the spectra,
the Viterbi decoding and the contact columns), `from_model_vector` and `with_targets` (FK and
the contact choice) on random model vectors. Best of --repeats, in milliseconds. On a GPU
machine these run on its host CPU while the GPU waits; benchmarks/bench_generate.py gives the
whole generation.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from timing import add_repeats, add_threads, best_of, set_torch_threads

import elgar_phys.audio.f0 as audio_mod
from elgar_phys.audio.features import features_from_file
from elgar_phys.motion.file import from_model_vector
from elgar_phys.pipeline.generate import (
    f0_from_features,
    load_checkpoint,
    resolve_checkpoint,
    with_targets,
)


def best_ms(fn, repeats: int) -> float:
    return 1e3 * best_of(fn, repeats).wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    add_repeats(ap, 10)
    add_threads(ap)
    args = ap.parse_args()
    set_torch_threads(args.threads)
    from bench_generate import synthetic_recording

    model = load_checkpoint(resolve_checkpoint(None), "cpu")
    spec = model.feature_spec
    with tempfile.TemporaryDirectory() as tmp:
        wav = synthetic_recording(args.seconds, Path(tmp) / "audio.wav")
        network = audio_mod.crepe_activations
        replay: dict[int, np.ndarray] = {}

        def replayed(samples, count, config):  # the network once per frame count
            if count not in replay:
                replay[count] = network(samples, count, config)
            return replay[count].copy()

        audio_mod.crepe_activations = replayed
        try:
            feats = features_from_file(wav, spec)
            features_ms = best_ms(lambda: features_from_file(wav, spec), args.repeats)
        finally:
            audio_mod.crepe_activations = network
    vectors = torch.randn(len(feats), model.denoiser.config.motion_dim,
                          generator=torch.Generator().manual_seed(0))
    pitch = f0_from_features(feats, spec)
    motion = from_model_vector(vectors, fps=spec.fps)
    with_targets(motion, *pitch)
    convert_ms = best_ms(lambda: from_model_vector(vectors, fps=spec.fps), args.repeats)
    targets_ms = best_ms(lambda: with_targets(motion, *pitch), args.repeats)
    total = features_ms + convert_ms + targets_ms
    print(f"{args.seconds:g} s of audio ({len(feats)} frames), {torch.get_num_threads()} "
          f"threads, best of {args.repeats}: features without the pitch network "
          f"{features_ms:.1f} ms, from_model_vector {convert_ms:.1f} ms, with_targets "
          f"{targets_ms:.1f} ms, host total {total:.1f} ms")


if __name__ == "__main__":
    main()
