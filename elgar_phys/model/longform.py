"""Long-form sampling: any length from overlapping 5-s windows sampled together.

Windows of `window` frames start every `window - overlap` frames (150 and 120 by default: a
1-s hop, 4 s of overlap, as ELGAR); the last one runs past the end on padded features. All
windows of a chunk are denoised in one DDIM loop on a shared timeline: at every step each
window predicts x0 for its frames, the predictions are fused frame by frame with weights that
rise and fall linearly across each window (a window's overlap with its neighbours counts less
the nearer it lies to the window's edge), and the fused x0 is written back into every window
before the DDIM update. So each window's overlap is in-painted from its neighbours' current
estimate at every step, x_t stays consistent across windows, and the last step's fusion is
the linearly decaying weighted blend of the windows.

Memory: windows are sampled in chunks of `chunk_windows` (the model sees `batch_windows` at a
time). Frames that every window covering them has seen are final; the next chunk starts with
the windows that reach past them and in-paints those final frames as known, so a 30-minute
input needs the memory of one chunk, not of the whole recording.

Guidance: `x0_guidance` steps every chunk's fused x̂0 with one callable; `chunk_guidance` is a
factory called once per chunk with the chunk's place in the clip (first frame, timeline
length), so costs that depend on where the frames lie (the audio's targets) can be given the
right frames. Timelines run past the clip's end by up to a window on padded features.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from elgar_phys.model.cuda_graph import GraphedPredictor
from elgar_phys.model.denoiser import Denoiser
from elgar_phys.model.diffusion import GUIDANCE, Diffusion, X0Guidance

# (first frame of a chunk's timeline in the clip, timeline length) -> that chunk's x0 guidance
# (None: leave the chunk unguided).
ChunkGuidance = Callable[[int, int], X0Guidance | None]


def window_starts(num_frames: int, window: int, hop: int) -> list[int]:
    """Start frames of windows covering 0..num_frames-1, every `hop`; the last may run past."""
    if window < 1 or not 1 <= hop <= window:
        raise ValueError(f"need window >= 1 and 1 <= hop <= window, got {window}, {hop}")
    if num_frames < 1:
        raise ValueError("nothing to sample: num_frames < 1")
    starts = [0]
    while starts[-1] + window < num_frames:
        starts.append(starts[-1] + hop)
    return starts


def blend_weights(window: int, overlap: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(window,) weights rising linearly over the first `overlap` frames and falling over the
    last `overlap` (a tent where they meet); positive everywhere."""
    i = torch.arange(window, device=device, dtype=dtype)
    ramp = float(max(overlap, 0) + 1)
    return torch.minimum(torch.minimum((i + 1) / ramp, (window - i) / ramp),
                         torch.ones((), device=device, dtype=dtype))


class _Timeline:
    """Windows on a shared timeline: extraction and weighted fusion. `offsets` are the windows'
    first frames on it; a frame is fused from the windows that cover it only, so timelines of
    several recordings laid end to end stay apart."""

    def __init__(self, offsets: list[int], length: int, window: int, overlap: int, device,
                 dtype):
        self.offsets = torch.tensor(offsets, device=device)
        self.length = length
        self.index = self.offsets[:, None] + torch.arange(window, device=device)[None]  # (K, W)
        self.weights = blend_weights(window, overlap, device, dtype)
        norm = torch.zeros(self.length, device=device, dtype=dtype)
        norm.index_add_(0, self.index.reshape(-1), self.weights.repeat(len(offsets)))
        self.norm = norm

    def windows(self, x: torch.Tensor) -> torch.Tensor:
        """(1, L, D) timeline -> (K, W, D) windows."""
        return x[0, self.index]

    def fuse(self, per_window: torch.Tensor) -> torch.Tensor:
        """(K, W, D) window estimates -> (1, L, D) weighted average per frame."""
        K, W, D = per_window.shape
        out = torch.zeros(self.length, D, device=per_window.device, dtype=per_window.dtype)
        out.index_add_(0, self.index.reshape(-1),
                       (per_window * self.weights[None, :, None]).reshape(K * W, D))
        return (out / self.norm[:, None])[None]


def _padded(features: torch.Tensor, length: int) -> torch.Tensor:
    """(length, A): past the end the audio repeats its last frame, as training windows were
    padded."""
    extra = length - features.shape[0]
    return torch.cat([features, features[-1:].expand(extra, -1)]) if extra > 0 else features


def sample_long(model: Denoiser, diffusion: Diffusion, features: torch.Tensor,
                window: int = 150, overlap: int = 120, steps: int = 50, guidance: float = GUIDANCE,
                eta: float = 0.0, generator: torch.Generator | None = None,
                x0_guidance: X0Guidance | None = None, x0_guidance_scale: float = 1.0,
                chunk_windows: int = 256, batch_windows: int = 64, progress=None,
                chunk_guidance: ChunkGuidance | None = None, cuda_graphs: bool = False
                ) -> torch.Tensor:
    """(T, motion_dim) normalised motion for (T, audio_dim) normalised features, any T >= 1.

    x0_guidance, when given, sees each chunk's fused timeline (1, L, motion_dim) at every step;
    chunk_guidance(first_frame, L) instead gives each chunk its own (see the module's notes).
    `progress(done_windows, total_windows)` is called after each chunk. cuda_graphs: on a
    GPU, each chunk's window predictor is captured once and replayed (`GraphedPredictor`).
    """
    if x0_guidance is not None and chunk_guidance is not None:
        raise ValueError("give x0_guidance or chunk_guidance, not both")
    if features.ndim != 2:
        raise ValueError(f"features must be (T, A), got {tuple(features.shape)}")
    if not 0 <= overlap < window:
        raise ValueError(f"overlap must be in [0, window), got {overlap}")
    T = features.shape[0]
    hop = window - overlap
    starts = window_starts(T, window, hop)
    # A chunk re-samples the windows that reach into the previous chunk's unfinished frames.
    reach = math.ceil(window / hop)
    if chunk_windows <= reach:
        raise ValueError(f"chunk_windows must exceed window / hop = {reach}")
    padded_len = starts[-1] + window
    feats = _padded(features, padded_len)
    dev, dtype = features.device, features.dtype
    out = torch.zeros(padded_len, model.config.motion_dim, device=dev, dtype=dtype)
    was_training = model.training
    model.eval()
    try:
        first, known_end = 0, None
        while True:
            chunk = starts[first:first + chunk_windows]
            done = first + len(chunk)
            guide = x0_guidance if chunk_guidance is None else chunk_guidance(
                chunk[0], chunk[-1] - chunk[0] + window)
            _sample_chunk(model, diffusion, feats, out, chunk, window, overlap, steps, guidance,
                          eta, generator, guide, x0_guidance_scale, batch_windows, known_end,
                          cuda_graphs)
            if progress is not None:
                progress(done, len(starts))
            if done >= len(starts):
                break
            # Frames before the next window's start have seen every window that covers them:
            # they are final. The next chunk starts at the first window reaching past them.
            known_end = starts[done]
            first = next(j for j in range(first, done) if starts[j] + window > known_end)
    finally:
        model.train(was_training)
    return out[:T]


def _sample_chunk(model: Denoiser, diffusion: Diffusion, feats: torch.Tensor, out: torch.Tensor,
                  starts: list[int], window: int, overlap: int, steps: int, guidance: float,
                  eta: float, generator, x0_guidance, x0_guidance_scale: float,
                  batch_windows: int, known_end: int | None, cuda_graphs: bool = False
                  ) -> None:
    """Sample the windows at `starts` together and write the fused result into `out`; frames
    before `known_end` are final in `out` already and are in-painted as known."""
    dev, dtype = feats.device, feats.dtype
    s0 = starts[0]
    line = _Timeline([s - s0 for s in starts], starts[-1] - s0 + window, window, overlap, dev,
                     dtype)
    chunk_feats = feats[s0:s0 + line.length]
    with torch.no_grad():
        predict = _fused_predictor(model, diffusion, line, chunk_feats, guidance, batch_windows,
                                   cuda_graphs)
        known = known_mask = None
        if known_end is not None:
            known = out[s0:s0 + line.length][None]
            known_mask = torch.zeros(1, line.length, 1, device=dev, dtype=dtype)
            known_mask[:, :known_end - s0] = 1.0
        x0 = diffusion.ddim_loop(predict, (1, line.length, model.config.motion_dim), steps, eta,
                                 generator, known, known_mask, x0_guidance, x0_guidance_scale,
                                 dev, dtype)
    out[s0:s0 + line.length] = x0[0]


def _fused_predictor(model: Denoiser, diffusion: Diffusion, line: _Timeline,
                     line_feats: torch.Tensor, guidance: float, batch_windows: int,
                     cuda_graphs: bool) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """x_t of the timeline (1, L, D) -> its fused x0 estimate: every window through the model in
    batches of `batch_windows`, with the audio of each batch encoded once for all steps."""
    # Gathered per batch: (K, W, A) at once would be large for wide features (Jukebox).
    encoded = [diffusion.encode_condition(
        model, line_feats[line.index[b:b + batch_windows]], guidance)
        for b in range(0, len(line.offsets), batch_windows)]

    def predict(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        wins = line.windows(x_t)
        preds = []
        for j, condition in enumerate(encoded):
            xb = wins[j * batch_windows:(j + 1) * batch_windows]
            tb = t[:1].expand(xb.shape[0])
            preds.append(diffusion.guided_x0(model, xb, tb, condition, guidance))
        return line.fuse(torch.cat(preds))

    if cuda_graphs and line_feats.device.type == "cuda":
        return GraphedPredictor(predict)
    return predict


def windows_needed(num_frames: int, window: int = 150, overlap: int = 120) -> int:
    """How many windows `sample_long` samples for `num_frames` frames."""
    return len(window_starts(num_frames, window, window - overlap))


def sample_many(model: Denoiser, diffusion: Diffusion, features: list[torch.Tensor],
                generators: list[torch.Generator], window: int = 150, overlap: int = 120,
                steps: int = 50, guidance: float = GUIDANCE, batch_windows: int = 64,
                cuda_graphs: bool = False) -> list[torch.Tensor]:
    """`sample_long` of several recordings in one DDIM loop: their timelines laid end to end,
    every window of all of them through the model together, so short recordings fill the
    batches one alone would leave nearly empty.

    Each recording must fit one chunk of `sample_long` (its whole timeline sampled at once) and
    gets its own generator: its x_T is the draw `sample_long` would make with it, and DDIM with
    eta = 0 draws nothing else, so each result is that recording's `sample_long` up to the
    rounding of other batch shapes.
    """
    if len(features) != len(generators):
        raise ValueError(f"{len(features)} recordings but {len(generators)} generators")
    if not features:
        return []
    if not 0 <= overlap < window:
        raise ValueError(f"overlap must be in [0, window), got {overlap}")
    hop = window - overlap
    dev, dtype = features[0].device, features[0].dtype
    dim = model.config.motion_dim
    offsets: list[int] = []
    padded, noise, spans = [], [], []
    base = 0
    for f, g in zip(features, generators, strict=True):
        if f.ndim != 2:
            raise ValueError(f"features must be (T, A), got {tuple(f.shape)}")
        starts = window_starts(f.shape[0], window, hop)
        length = starts[-1] + window
        padded.append(_padded(f, length))
        noise.append(torch.randn((1, length, dim), generator=g, device=dev, dtype=dtype))
        offsets += [base + s for s in starts]
        spans.append((base, f.shape[0]))
        base += length
    line = _Timeline(offsets, base, window, overlap, dev, dtype)
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            predict = _fused_predictor(model, diffusion, line, torch.cat(padded), guidance,
                                       batch_windows, cuda_graphs)
            x0 = diffusion.ddim_loop(predict, (1, base, dim), steps, 0.0, None, device=dev,
                                     dtype=dtype, initial=torch.cat(noise, dim=1))
    finally:
        model.train(was_training)
    return [x0[0, b:b + n] for b, n in spans]
