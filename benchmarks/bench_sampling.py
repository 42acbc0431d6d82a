"""Parameter counts of the named denoiser configs and CPU sampling speed.

    .venv/bin/python benchmarks/bench_sampling.py --config compact --threads 1 --long 10

Times DDIM sampling with classifier-free guidance of one 5-s window (150 frames) and, with
--long SECONDS, long-form sampling of that much audio (windows every second, 4 s overlap).
Weights are random: speed does not depend on them. Prints wall time and the process's CPU
time: on a machine others are loading, the CPU time is the steadier figure. --compare-key-cache
times the window with and without the cached cross-attention keys, alternating, as a ratio.
--compare-attention times the window with the CPU attention (`denoiser.softmax_attention`)
and with PyTorch's fused kernel, in float32 and in bfloat16, alternating. --compare-softmax
times the bfloat16 window with the softmax in bfloat16 and from a float32 copy, alternating.
"""

from __future__ import annotations

import argparse
import time

import torch
from timing import add_repeats, add_threads, best_of, set_torch_threads

from elgar_phys.audio.features import FeatureSpec
from elgar_phys.model.denoiser import Denoiser, DenoiserConfig, count_parameters
from elgar_phys.model.diffusion import GUIDANCE, Diffusion
from elgar_phys.model.longform import sample_long


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="compact")
    add_threads(ap, 1)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--guidance", type=float, default=GUIDANCE)
    add_repeats(ap, 3)
    ap.add_argument("--long", type=float, default=0.0, help="seconds of long-form audio to time")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--compare-attention", action="store_true")
    ap.add_argument("--compare-softmax", action="store_true")
    ap.add_argument("--compare-key-cache", action="store_true",
                    help="also time the window with the keys recomputed at every step")
    args = ap.parse_args()
    set_torch_threads(args.threads)
    audio_dim = FeatureSpec().dim
    for name in ("paper", "compact"):
        with torch.device("meta"):
            n = count_parameters(Denoiser(DenoiserConfig.named(name, audio_dim=audio_dim)))
        print(f"{name}: {n / 1e6:.2f} M parameters (audio_dim {audio_dim})")
    torch.manual_seed(0)
    cfg = DenoiserConfig.named(args.config, audio_dim=audio_dim)
    model = Denoiser(cfg).to(args.device).eval()
    for p in model.parameters():
        torch.nn.init.normal_(p, std=0.02)
    diffusion = Diffusion()
    audio = torch.randn(1, cfg.window, audio_dim, device=args.device)
    gen = torch.Generator(args.device)
    diffusion.ddim_sample(model, audio, steps=2, guidance=args.guidance, generator=gen)  # warm-up
    best = best_of(lambda: diffusion.ddim_sample(model, audio, steps=args.steps,
                                                 guidance=args.guidance,
                                                 generator=gen.manual_seed(0)), args.repeats)
    seconds = cfg.window / 30.0
    print(f"{args.config}, {args.threads} thread(s), {args.device}: one {seconds:.0f}-s window, "
          f"DDIM-{args.steps}, CFG w={args.guidance} (best of {args.repeats}): "
          f"wall {best.wall:.2f} s ({seconds / best.wall:.1f}x real time), "
          f"CPU {best.cpu:.2f} s ({seconds / best.cpu:.1f}x real time)")
    if args.compare_key_cache:
        compare_key_cache(model, diffusion, audio, gen, args)
    if args.compare_attention:
        compare_attention(model, diffusion, audio, gen, args)
    if args.compare_softmax:
        compare_softmax(model, diffusion, audio, gen, args)
    if args.long > 0:
        feats = torch.randn(int(args.long * 30), audio_dim, device=args.device)
        t0, c0 = time.perf_counter(), time.process_time()
        sample_long(model, diffusion, feats, steps=args.steps, guidance=args.guidance,
                    generator=gen.manual_seed(0))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f"long-form, {args.long:.0f} s of audio (every frame in 5 windows): wall "
              f"{wall:.2f} s ({args.long / wall:.2f}x real time), CPU {cpu:.2f} s "
              f"({args.long / cpu:.2f}x real time)")


def compare_attention(model: Denoiser, diffusion: Diffusion, audio: torch.Tensor,
                      gen: torch.Generator, args: argparse.Namespace) -> None:
    """CPU time of the window with the plain softmax product and with the fused kernel, in
    float32 and bfloat16, runs interleaved."""
    from elgar_phys.model.denoiser import Attention

    for dtype in (torch.float32, torch.bfloat16):
        times: dict[bool, list[float]] = {True: [], False: []}
        with model.computing_in(dtype) as m:  # on the CPU, bfloat16 is a bfloat16 copy
            for _ in range(args.repeats):
                for plain in (True, False):
                    Attention.plain_on_cpu = plain
                    c0 = time.process_time()
                    diffusion.ddim_sample(m, audio, steps=args.steps,
                                          guidance=args.guidance, generator=gen.manual_seed(0))
                    times[plain].append(time.process_time() - c0)
        plain, fused = min(times[True]), min(times[False])
        print(f"attention, {str(dtype).split('.')[-1]}: CPU {plain:.2f} s with the plain "
              f"softmax product, {fused:.2f} s with the fused kernel ({fused / plain:.2f}x)")
    Attention.plain_on_cpu = True


def _softmax_from_float32(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor,
                          dropout: float = 0.0) -> torch.Tensor:
    """The attention with its softmax taken from a float32 copy of the scores (the former
    `softmax_attention`), for comparison."""
    scores = (q @ k.transpose(-1, -2)) * q.shape[-1] ** -0.5
    return torch.softmax(scores.float(), dim=-1).to(v.dtype) @ v


def compare_softmax(model: Denoiser, diffusion: Diffusion, audio: torch.Tensor,
                    gen: torch.Generator, args: argparse.Namespace) -> None:
    """CPU time of bfloat16 sampling with the softmax in bfloat16 and from a float32 copy,
    runs interleaved: the window, or with --long that much long-form audio (16 windows a
    forward pass, as `generate` on the CPU)."""
    import elgar_phys.model.denoiser as denoiser

    feats = torch.randn(int(args.long * 30), audio.shape[-1], device=args.device)

    def sample(m: Denoiser) -> None:
        if args.long > 0:
            sample_long(m, diffusion, feats, steps=args.steps, guidance=args.guidance,
                        generator=gen.manual_seed(0), chunk_windows=64, batch_windows=16)
        else:
            diffusion.ddim_sample(m, audio, steps=args.steps, guidance=args.guidance,
                                  generator=gen.manual_seed(0))

    own = denoiser.softmax_attention
    cpu: dict[bool, list[float]] = {True: [], False: []}
    wall: dict[bool, list[float]] = {True: [], False: []}
    with model.computing_in(torch.bfloat16) as m:
        for _ in range(args.repeats):
            for native in (True, False):
                denoiser.softmax_attention = own if native else _softmax_from_float32
                t0, c0 = time.perf_counter(), time.process_time()
                sample(m)
                cpu[native].append(time.process_time() - c0)
                wall[native].append(time.perf_counter() - t0)
    denoiser.softmax_attention = own
    what = f"{args.long:g} s long-form" if args.long > 0 else "the window"
    for label, t in (("CPU", cpu), ("wall", wall)):
        native, copy = min(t[True]), min(t[False])
        print(f"bfloat16 softmax, {what}: {label} {native:.2f} s in bfloat16, {copy:.2f} s from "
              f"a float32 copy ({copy / native:.2f}x)")


def compare_key_cache(model: Denoiser, diffusion: Diffusion, audio: torch.Tensor,
                      gen: torch.Generator, args: argparse.Namespace) -> None:
    """CPU time of the window with and without `Denoiser.cache_keys`, runs interleaved."""
    cache_keys = model.cache_keys
    times: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(args.repeats):
        for cached in (True, False):
            model.cache_keys = cache_keys if cached else (lambda enc: enc)
            c0 = time.process_time()
            diffusion.ddim_sample(model, audio, steps=args.steps, guidance=args.guidance,
                                  generator=gen.manual_seed(0))
            times[cached].append(time.process_time() - c0)
    model.cache_keys = cache_keys
    on, off = min(times[True]), min(times[False])
    print(f"cross-attention keys cached: CPU {on:.2f} s, recomputed per step: {off:.2f} s "
          f"({off / on:.2f}x)")


if __name__ == "__main__":
    main()
