"""Why a model's samples miss the implied pitch, on a dataset's held-out pieces.

    .venv/bin/python experiments/pitch_misses.py --data DIR [--split all] [--seed 0] \
        [--model NAME=CHECKPOINT ...] [--samples FOLDER] [--overlap FRAMES] \
        [--guidance W]

Each clip is generated as `experiments/model_table.py` generates it (plain, DDIM 50, w 2) and every
voiced frame whose implied pitch is more than 50 cents off the clip's f0 gets one cause:

- no finger touches any string (the bow's open string sounds instead);
- the fingers touch another string than the one the audio's contact says;
- right string, and a finger at the right stop touches it, but another finger nearer the bridge
  touches it too and sets a higher pitch (`implied_pitch`: the stop nearest the bridge counts);
- right string, the finger at the right stop is lifted (beyond the 8-mm touch distance) while
  another finger touches;
- right string, no finger anywhere near the right stop.

Also printed, for the references and for each model's samples: how far over the stopped string
the fingers on the bridge side of the playing one are (the references' playing finger), and the
share of those within the touch distance; the share of voiced frames missed by their distance
to the nearest note change (f0 moving by more than 50 cents, or voicing starting or ending);
and the implied pitch with the motion moved 1 and 2 frames earlier and later against the
audio, which says whether the fingers lead or lag the notes. --samples keeps the generated
motions there, and a later run reads them instead of generating again.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from elgar_phys.core import pitch
from elgar_phys.model.diffusion import GUIDANCE

CAUSES = ("no finger down", "another string", "a bridge-side finger down too",
          "the right finger lifted", "no finger near the stop")


def miss_causes(tips: np.ndarray, series: dict[str, np.ndarray], voiced: np.ndarray, geom,
                touch_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(T,) cause index (`CAUSES`) of each voiced frame the check counts as off pitch, else -1,
    and (T,) the distance (m) to the string of the nearest finger at the right stop (inf where
    none is). `series`: the check's per-frame series of the motion (implied pitch, f0,
    strings)."""
    from elgar_phys.check import metrics

    f0, stop_string = series["f0_hz"], series["stop_string"]
    t = np.arange(len(f0))
    off = ~pitch.within_cents(series["implied_pitch_hz"], f0)
    missed = voiced & (f0 > 0) & off
    string = np.maximum(stop_string, 0)
    dist, frac = (x[t, :, string] for x in metrics.string_geometry(tips, geom.nut, geom.bridge))
    # (T, F): at the right stop
    right = pitch.within_cents(geom.open_pitch_hz[string][:, None] / frac, f0[:, None])
    touch = dist <= touch_m
    cause = np.full(len(f0), -1)
    cause[missed] = 4
    cause[missed & right.any(1) & ~(right & touch).any(1)] = 3
    cause[missed & (right & touch).any(1)] = 2
    cause[missed & (stop_string >= 0) & (stop_string != series["target_string"])] = 1
    cause[missed & (stop_string < 0)] = 0
    return cause, np.where(right, dist, np.inf).min(1)


NEAR_CHANGE = 7  # frames from a note change; farther ones are counted together
LAGS = (-2, -1, 0, 1, 2)


def frames_to_note_change(f0: np.ndarray) -> np.ndarray:
    """(T,) frames from each frame to the nearest note change, capped at NEAR_CHANGE."""

    voiced = f0 > 0
    jump = ~pitch.within_cents(f0[1:], f0[:-1])
    step = (jump & voiced[1:] & voiced[:-1]) | (voiced[1:] != voiced[:-1])
    changes = np.nonzero(step)[0] + 1
    if not len(changes):
        return np.full(len(f0), NEAR_CHANGE)
    frames = np.arange(len(f0))
    nearest = np.abs(frames[:, None] - changes[None]).min(1)
    return np.minimum(nearest, NEAR_CHANGE)


def right_when_moved(implied_hz: np.ndarray, f0: np.ndarray, voiced: np.ndarray
                     ) -> np.ndarray:
    """(len(LAGS), 2) frames right and voiced frames with the motion moved by each lag (a
    positive lag compares frame t + lag of the motion with frame t of the audio)."""

    T, out = len(f0), np.zeros((len(LAGS), 2), int)
    for i, lag in enumerate(LAGS):
        audio = slice(max(0, -lag), T - max(0, lag))
        moved = slice(max(0, lag), T + min(0, lag))
        v = voiced[audio]
        out[i] = int((v & pitch.within_cents(implied_hz[moved], f0[audio])).sum()), int(v.sum())
    return out


def print_moved(moved: np.ndarray) -> None:
    print("  implied pitch with the motion moved (frames): " + ", ".join(
        f"{lag:+d}: {r / max(n, 1):.1%}" for lag, (r, n) in zip(LAGS, moved, strict=True)))


def print_timing(near_missed: np.ndarray, near_voiced: np.ndarray, moved: np.ndarray) -> None:
    share = near_missed / np.maximum(near_voiced, 1)
    print("  missed share by frames to the nearest note change: " + ", ".join(
        f"{d}{'+' if d == NEAR_CHANGE else ''}: {x:.0%}" for d, x in enumerate(share)))
    print_moved(moved)


def bridge_side_heights(tips: np.ndarray, ref_tips: np.ndarray, geom, touch_m: float
                        ) -> np.ndarray:
    """Distance (m) of each stopped frame's nearest bridge-side finger to the reference's
    stopped string, the playing finger being the reference's (nearest the bridge of those
    touching)."""
    from elgar_phys.check import metrics

    _, ref_string = metrics.implied_pitch(ref_tips, geom.nut, geom.bridge, geom.open_pitch_hz,
                                          touch_m)
    frames = np.nonzero(ref_string >= 0)[0]
    s = ref_string[frames]

    def on_string(points):
        rows = np.arange(len(frames))
        dist, frac = metrics.string_geometry(points[frames], geom.nut, geom.bridge)
        return dist[rows, :, s], frac[rows, :, s]

    ref_dist, ref_frac = on_string(ref_tips)
    playing = np.where(ref_dist <= touch_m, ref_frac, np.inf).argmin(1)
    dist, frac = on_string(tips)
    fingers = np.arange(tips.shape[1])[None, :]
    bridge_side = (ref_frac < ref_frac[np.arange(len(frames)), playing][:, None]) \
        & (fingers != playing[:, None])
    heights = np.where(bridge_side, dist, np.inf).min(1)
    return heights[np.isfinite(heights)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--split", default="all")
    parser.add_argument("--model", action="append", default=None, metavar="NAME=CHECKPOINT")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--guidance", type=float, default=GUIDANCE, help="CFG weight w")
    parser.add_argument("--overlap", type=int, default=None,
                        help="frames shared by neighbouring windows (default: the sampler's)")
    parser.add_argument("--samples", type=Path, default=None,
                        help="keep (and reuse) the generated motions in this folder")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from elgar_phys.audio.features import FeatureSpec
    from elgar_phys.audio.targets import targets_from_audio
    from elgar_phys.check.measure import CheckConfig, check_motion
    from elgar_phys.geometry.cello import default_cello
    from elgar_phys.model.checkpoint import load_checkpoint
    from elgar_phys.motion.file import load_motion, save_motion
    from elgar_phys.motion.positions import chunked_positions
    from elgar_phys.pipeline.generate import OVERLAP_FRAMES, default_model_dir, generate

    geom, touch_m = default_cello(), CheckConfig().touch_threshold_m
    manifest = json.loads((args.data / "manifest.json").read_text())
    names = [c["name"] for c in manifest["clips"] if args.split in ("all", c["split"])]
    refs = {n: load_motion(args.data / "clips" / f"{n}.npz") for n in names}
    ref_tips = {n: chunked_positions(m).left_fingertips for n, m in refs.items()}
    heights = np.concatenate([bridge_side_heights(t, t, geom, touch_m)
                              for t in ref_tips.values()])
    print(f"references: bridge-side fingers over the stopped string, p5/p25/p50 "
          f"{np.percentile(heights * 1e3, [5, 25, 50]).round(1)} mm, "
          f"{np.mean(heights <= touch_m):.1%} within {touch_m * 1e3:g} mm")
    ref_moved = np.zeros((len(LAGS), 2), int)
    for name, motion in refs.items():
        targets = targets_from_audio(args.data / "clips" / f"{name}.wav", motion.num_frames,
                                     motion.fps)
        series = check_motion(motion, targets, config=CheckConfig(with_mujoco=False),
                              name=name).series
        ref_moved += right_when_moved(series["implied_pitch_hz"], series["f0_hz"],
                                      voiced_frames(targets, series, motion.num_frames))
    print_moved(ref_moved)
    # The weight is always in a kept sample's name: the default has changed (2 -> 1.5) and a
    # sample kept under the old default must not be read back as one of the new.
    tag = ("" if args.overlap is None else f"_overlap{args.overlap}") + f"_w{args.guidance:g}"
    for spec in args.model or [f"shipped={default_model_dir()}"]:
        label, _, path = spec.rpartition("=")
        model = load_checkpoint(path, "cpu")
        columns = model.feature_spec.dim if model.feature_spec.leads(
            FeatureSpec.from_dict(manifest["feature_spec"])) else None
        counts, voiced_total, heights = np.zeros(len(CAUSES), int), 0, []
        near_missed = np.zeros(NEAR_CHANGE + 1, int)
        near_voiced = np.zeros(NEAR_CHANGE + 1, int)
        moved = np.zeros((len(LAGS), 2), int)
        lifted = []
        for name in names:
            kept = (args.samples / f"{label}_{name}_seed{args.seed}{tag}.npz" if args.samples
                    else None)
            if kept is not None and kept.exists():
                motion = load_motion(kept)
            else:
                features = np.load(args.data / "features" / f"{name}.npy")[:, :columns]
                motion = generate(features=features.astype(np.float32), checkpoint=model,
                                  seed=args.seed, device="cpu", guidance=args.guidance,
                                  overlap=OVERLAP_FRAMES if args.overlap is None else args.overlap)
                if kept is not None:
                    kept.parent.mkdir(parents=True, exist_ok=True)
                    save_motion(motion, kept)
            targets = targets_from_audio(args.data / "clips" / f"{name}.wav", motion.num_frames,
                                         motion.fps)
            series = check_motion(motion, targets, config=CheckConfig(with_mujoco=False),
                                  name=name).series
            tips = chunked_positions(motion).left_fingertips
            voiced = voiced_frames(targets, series, len(tips))
            cause, right_dist = miss_causes(tips, series, voiced, geom, touch_m)
            lifted.append(right_dist[cause == CAUSES.index("the right finger lifted")])
            near = frames_to_note_change(series["f0_hz"])
            near_missed += np.bincount(near[cause >= 0], minlength=NEAR_CHANGE + 1)
            near_voiced += np.bincount(near[voiced], minlength=NEAR_CHANGE + 1)
            moved += right_when_moved(series["implied_pitch_hz"], series["f0_hz"], voiced)
            counts += np.bincount(cause[cause >= 0], minlength=len(CAUSES))
            voiced_total += int(voiced.sum())
            m = min(len(tips), len(ref_tips[name]))
            heights.append(bridge_side_heights(tips[:m], ref_tips[name][:m], geom, touch_m))
        missed = counts.sum()
        print(f"\n{label or path}: {missed} of {voiced_total} voiced frames missed "
              f"({1 - missed / max(voiced_total, 1):.1%} implied pitch), seed {args.seed}, "
              f"w {args.guidance:g}")
        for c, k in zip(CAUSES, counts, strict=True):
            print(f"  {c:32s} {k:5d}  {k / max(missed, 1):6.1%} of the misses")
        h = np.concatenate(heights)
        print(f"  bridge-side fingers over the stopped string, p5/p25/p50 "
              f"{np.percentile(h * 1e3, [5, 25, 50]).round(1)} mm, "
              f"{np.mean(h <= touch_m):.1%} within {touch_m * 1e3:g} mm")
        lift = np.concatenate(lifted) * 1e3
        if len(lift):
            print(f"  the right finger lifted: its height over the string p25/p50/p75 "
                  f"{np.percentile(lift, [25, 50, 75]).round(1)} mm, "
                  f"{np.mean(lift <= 2 * touch_m * 1e3):.0%} within {2 * touch_m * 1e3:g} mm")
        print_timing(near_missed, near_voiced, moved)


def voiced_frames(targets, series: dict[str, np.ndarray], num_frames: int) -> np.ndarray:
    """(num_frames,) frames the audio voices and the check has an f0 for."""
    n = min(num_frames, targets.num_frames)
    voiced = np.zeros(num_frames, dtype=bool)
    voiced[:n] = targets.voiced[:n]
    return voiced & (series["f0_hz"] > 0)


if __name__ == "__main__":
    main()
