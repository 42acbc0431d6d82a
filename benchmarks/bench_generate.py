"""Generation speed: seconds of motion per wall-clock second for 10, 60 and 180 s of audio.

    .venv/bin/python benchmarks/bench_generate.py                      # CPU, + CUDA when present
    .venv/bin/python benchmarks/bench_generate.py --devices cpu --lengths 10 60
    .venv/bin/python benchmarks/bench_generate.py --devices cpu --precision float32 bfloat16

Each (device, length) runs in its own process so the memory peak is that run's: resident set
(VmHWM, the loaded model and libraries included) on CPU, torch's allocator peak on CUDA.
Time splits into features (decode, log-mel, chroma, CREPE f0, contact candidates), sampling
(long-form DDIM with CFG) and the rest (model vectors to a motion, FK and contact targets).
CPU runs the default model (the shipped one, or a freshly initialised "compact" denoiser of
the same size when none is shipped: speed does not depend on the weights); CUDA the "paper"
configuration (~55 M parameters). Both use DDIM 50 steps and guidance 2 unless told otherwise,
and the denoiser's precision that `generate` picks (`GenerateConfig.precision`, "auto").
With --warm each process times its second pass, as a service that keeps the model loaded would
see it; without, the first (CUDA's and CREPE's start-up inside the features' time).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from timing import add_threads, resident_peak_mb


def synthetic_recording(seconds: float, path: Path, seed: int = 0) -> Path:
    """Half-second notes wandering over the four strings, bow direction alternating."""
    from elgar_phys.synth.sound import SoundControls, render_audio, write_wav

    fps, sr = 30.0, 16000
    rng = np.random.default_rng(seed)
    frames = int(round(seconds * fps))
    note = np.arange(frames) // 15
    count = int(note[-1]) + 1
    strings = rng.integers(0, 4, count)
    semis = rng.integers(0, 8, count)
    open_hz = np.array([65.41, 98.0, 146.83, 220.0])
    f0 = (open_hz[strings] * 2.0 ** (semis / 12.0))[note]
    speed = np.where(note % 2 == 0, 0.3, -0.3)
    controls = SoundControls(fps=fps, f0_hz=f0, string=strings[note],
                             loudness=np.full(frames, 0.55), bow_speed=speed,
                             note_on=np.r_[True, np.diff(note) > 0])
    return write_wav(path, render_audio(controls, sr=sr), sr)


def load_model(device: str, config: str, checkpoint: str | None):
    import torch

    from elgar_phys.audio.features import FeatureSpec
    from elgar_phys.model.checkpoint import LoadedModel, load_checkpoint
    from elgar_phys.model.denoiser import Denoiser, DenoiserConfig
    from elgar_phys.model.diffusion import Diffusion, DiffusionConfig
    from elgar_phys.model.normalizer import Normalizer
    from elgar_phys.motion.file import load_motion, to_model_vector
    from elgar_phys.pipeline.generate import default_model_dir, package_data

    path = Path(checkpoint) if checkpoint else default_model_dir()
    if (path / "config.json").is_file() and (checkpoint or config == "default"):
        return load_checkpoint(path, device), str(path)
    name = "compact" if config == "default" else config
    spec = FeatureSpec()
    torch.manual_seed(0)
    denoiser = Denoiser(DenoiserConfig.named(name, audio_dim=spec.dim)).to(device).eval()
    # Motion statistics at the demo performance, so the untrained samples are poses with a bow.
    demo = to_model_vector(load_motion(package_data("demo_scale.npz"))).numpy()
    motion_norm = Normalizer(demo.mean(0), np.ones(demo.shape[1]))
    model = LoadedModel(denoiser, Diffusion(DiffusionConfig()), spec, motion_norm,
                        Normalizer.identity(spec.dim), {}, Path("."), "model")
    return model, f"{name} (freshly initialised)"


def run_one(wav: Path, seconds: float, device: str, config: str, checkpoint: str | None,
            steps: int, guidance: float, precision: str = "auto", warm: bool = False,
            cuda_graphs: bool = True, batch_windows: int | None = None) -> dict:
    import torch

    from elgar_phys.audio.features import features_from_file
    from elgar_phys.motion.file import from_model_vector
    from elgar_phys.pipeline.generate import (
        GenerateConfig,
        f0_from_features,
        sample_motion_vectors,
        with_targets,
    )

    torch.set_num_threads(max(1, torch.get_num_threads()))
    model, source = load_model(device, config, checkpoint)
    gen_config = GenerateConfig(steps=steps, guidance=guidance, device=device,
                                precision=precision, cuda_graphs=cuda_graphs,
                                batch_windows=batch_windows)
    def one_pass() -> list[float]:
        """Clock readings around the features, the sampling and the rest."""
        clock = [time.perf_counter()]
        feats = features_from_file(wav, model.feature_spec, device=device)
        clock.append(time.perf_counter())
        vectors = sample_motion_vectors(model, feats, gen_config)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        clock.append(time.perf_counter())
        motion = from_model_vector(vectors, fps=model.feature_spec.fps)
        with_targets(motion, *f0_from_features(feats, model.feature_spec))
        clock.append(time.perf_counter())
        return clock

    if warm:  # one untimed pass of every stage first: a loaded service's steady state
        one_pass()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    t0, t1, t2, t3 = one_pass()
    peak_mb = (torch.cuda.max_memory_allocated() / 2**20 if device.startswith("cuda")
               else resident_peak_mb())
    return {"seconds": seconds, "device": device, "model": source, "steps": steps,
            "guidance": guidance, "precision": str(gen_config.compute_dtype()).split(".")[-1],
            "features_s": t1 - t0, "sampling_s": t2 - t1,
            "rest_s": t3 - t2, "total_s": t3 - t0,
            "motion_s_per_s": seconds / (t3 - t0), "peak_mb": peak_mb,
            "threads": torch.get_num_threads(), "warm": warm,
            "cuda_graphs": cuda_graphs and device.startswith("cuda"),
            "batch_windows": gen_config.windows_at_once()[1]}


def main() -> None:
    from elgar_phys.model.diffusion import GUIDANCE

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lengths", type=float, nargs="+", default=[10, 60, 180])
    parser.add_argument("--devices", nargs="+", default=None, help="default: cpu (+ cuda)")
    parser.add_argument("--cpu-config", default="default",
                        help="default (shipped model, else compact) or a DenoiserConfig name")
    parser.add_argument("--cuda-config", default="paper")
    parser.add_argument("--checkpoint", default=None, help="benchmark this checkpoint instead")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--guidance", type=float, default=GUIDANCE)
    add_threads(parser)
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    parser.add_argument("--one", type=float, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--wav", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--device", default="cpu", help=argparse.SUPPRESS)
    parser.add_argument("--precision", nargs="+", default=["auto"],
                        help="auto | float32 | bfloat16 (several: each in turn, per length)")
    parser.add_argument("--config", default="default", help=argparse.SUPPRESS)
    parser.add_argument("--warm", action="store_true",
                        help="time a second pass in each process (model loaded, kernels warm)")
    parser.add_argument("--cuda-graphs", nargs="+", default=["on"], choices=("on", "off"),
                        help="CUDA-graph replay of the denoiser (several: each in turn)")
    parser.add_argument("--batch-windows", type=int, nargs="+", default=[0],
                        help="windows per forward pass (0: GenerateConfig's default; several: "
                        "each in turn)")
    args = parser.parse_args()
    if args.one is not None:  # worker: one measurement, one JSON line
        import torch

        if args.threads:
            torch.set_num_threads(args.threads)
        print(json.dumps(run_one(args.wav, args.one, args.device, args.config,
                                 args.checkpoint, args.steps, args.guidance,
                                 args.precision[0], args.warm, args.cuda_graphs[0] == "on",
                                 args.batch_windows[0] or None)))
        return
    import torch

    devices = args.devices or (["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"])
    rows = []
    print(f"{'device':<6} {'audio s':>8} {'features s':>11} {'sampling s':>11} {'rest s':>7} "
          f"{'total s':>8} {'motion s/s':>11} {'peak MB':>9}  model")
    tmp = tempfile.TemporaryDirectory()
    # The recordings are rendered here, not in the measuring process, so its memory peak is
    # generation's alone.
    wavs = {s: synthetic_recording(s, Path(tmp.name) / f"audio_{s:g}.wav") for s in args.lengths}
    for device in devices:
        config = args.cuda_config if device.startswith("cuda") else args.cpu_config
        graph_modes = args.cuda_graphs if device.startswith("cuda") else ["off"]
        runs = [(s, p, g, b) for s in args.lengths for p in args.precision for g in graph_modes
                for b in args.batch_windows]
        for seconds, precision, graphs, batch in runs:
            cmd = [sys.executable, __file__, "--one", str(seconds), "--wav", str(wavs[seconds]),
                   "--device", device,
                   "--config", config, "--steps", str(args.steps), "--guidance",
                   str(args.guidance), "--precision", precision, "--cuda-graphs", graphs,
                   "--batch-windows", str(batch)]
            if args.checkpoint:
                cmd += ["--checkpoint", args.checkpoint]
            if args.threads:
                cmd += ["--threads", str(args.threads)]
            if args.warm:
                cmd.append("--warm")
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{device} {seconds:g} s failed:\n{out.stderr[-2000:]}", file=sys.stderr)
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(r)
            print(f"{device:<6} {seconds:>8g} {r['features_s']:>11.2f} {r['sampling_s']:>11.2f} "
                  f"{r['rest_s']:>7.2f} {r['total_s']:>8.2f} {r['motion_s_per_s']:>11.2f} "
                  f"{r['peak_mb']:>9.0f}  {r['model']}, DDIM {r['steps']}, w {r['guidance']:g}"
                  f", {r['precision']}, {r['threads']} threads, {r['batch_windows']} a pass"
                  f"{', warm' if r['warm'] else ''}"
                  f"{', CUDA graphs' if r.get('cuda_graphs') else ''}", flush=True)
    tmp.cleanup()
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
