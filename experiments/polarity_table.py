"""How well the polarity feature columns tell the bow direction, per synthetic voice and on the
shared real recording.

    .venv/bin/python experiments/polarity_table.py [--scores 4] [--reference ../shared/reference]

For planned synthetic scores rendered with each voice, and for the real recording against its
captured bow, prints the share of moving-bow frames (|bow speed| > the threshold) where each
polarity column's sign gives the bow direction by the synthetic convention (column 0 negative
on a down-bow, column 1 positive), and the columns' median magnitude there.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONVENTION = np.array([-1.0, 1.0])  # sign of each column on a down-bow


def agreement(columns: np.ndarray, bow_speed: np.ndarray, threshold: float) -> str:
    moving = np.abs(bow_speed) > threshold
    down = np.sign(bow_speed[moving])[:, None]
    hits = np.mean(np.sign(columns[moving]) == down * CONVENTION, axis=0)
    median = np.median(np.abs(columns[moving]), axis=0)
    return (f"column 0: {hits[0]:.1%}, column 1: {hits[1]:.1%} of {moving.sum()} moving frames;"
            f" median |value| {median[0]:.2f}, {median[1]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scores", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--reference", type=Path, default=ROOT.parent / "shared" / "reference")
    args = parser.parse_args()
    from elgar_phys.audio.features import FeatureSpec, frame_centres, polarity_columns
    from elgar_phys.synth.plan import plan_performance
    from elgar_phys.synth.score import ScoreConfig, generate_score
    from elgar_phys.synth.sound import VOICES, render_audio

    sr, width = 16000, FeatureSpec().n_fft
    for voice in VOICES:
        cols, speed = [], []
        for seed in range(args.scores):
            score = generate_score(np.random.default_rng([7, seed]),
                                   ScoreConfig(duration_s=args.seconds))
            controls = plan_performance(score, 30.0).controls
            audio = render_audio(controls, sr, voice, seed)
            cols.append(polarity_columns(audio, frame_centres(0, len(controls), sr, 30.0), width))
            speed.append(np.asarray(controls.bow_speed))
        print(f"{voice}, {args.scores} scores of {args.seconds:.0f} s: "
              + agreement(np.concatenate(cols), np.concatenate(speed), 0.03))
    spd = args.reference / "spd_cello01"
    if not spd.exists():
        print(f"{spd}: not found, real recording skipped")
        return
    from elgar_phys.audio.decode import load_audio
    from elgar_phys.check import metrics
    from elgar_phys.geometry.cello import default_cello
    from elgar_phys.motion.file import load_motion
    from elgar_phys.motion.positions import motion_positions

    real = load_motion(spd / "cello01_smplx.npz",
                       bow=spd / "cello01_bow_contact_instrument_frame.npz")
    positions, _ = motion_positions(real)
    distance = metrics.frog_bridge_distance(positions.frog,
                                            default_cello().bridge[metrics.A_STRING])
    samples, _ = load_audio(spd / "cello01.wav", sr)
    cols = polarity_columns(samples, frame_centres(0, real.num_frames, sr, real.fps), width)
    print("real recording cello01 (bow speed from the captured frog): "
          + agreement(cols, np.gradient(distance) * real.fps, 0.05))


if __name__ == "__main__":
    main()
