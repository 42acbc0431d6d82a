"""Render the demo passage (`performer.demo_passage`) to elgar_phys/data/demo_scale.wav,
the recording `elgar-phys generate` uses when given no audio.

    .venv/bin/python scripts/make_demo_audio.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from elgar_phys.geometry.bow import BowGeometry
from elgar_phys.geometry.cello import default_cello
from elgar_phys.synth.performer import demo_passage, passage_targets
from elgar_phys.synth.sound import SoundControls, render_audio, write_wav

OUT = Path(__file__).resolve().parents[1] / "elgar_phys" / "data" / "demo_scale.wav"
FPS = 30.0


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # --help only
    targets = passage_targets(demo_passage(), fps=FPS)
    string, _, f0 = targets.sounding(default_cello())
    # Bow speed from the planned contact point along the hair; a new note wherever the bowed
    # string, the pitch or the bow direction changes.
    speed = np.gradient(targets.bow_position) * BowGeometry().length * FPS
    direction = np.sign(np.round(speed, 6))
    note_on = np.r_[True, (np.diff(f0) != 0) | (np.diff(string) != 0)
                    | (np.diff(direction) != 0)]
    controls = SoundControls(fps=FPS, f0_hz=f0, string=string,
                             loudness=np.full(len(f0), 0.55), bow_speed=speed, note_on=note_on)
    samples = render_audio(controls, sr=16000, voice="bowed", seed=0)
    write_wav(OUT, samples, 16000)
    print(f"wrote {OUT} ({len(samples) / 16000:.1f} s)")


if __name__ == "__main__":
    main()
