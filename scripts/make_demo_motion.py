"""Perform the built-in demo passage with the IK performer and store it in the package.

    python scripts/make_demo_motion.py

`elgar-phys demo` and the check's fault tests read `elgar_phys/data/demo_scale.npz`, so they need
no IK solve at run time. The passage: a D-major scale over the D and A strings in first
position, 4 frames a note, open strings included, alternating bows.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from elgar_phys.motion.file import save_motion
from elgar_phys.synth.performer import Note, PerformerConfig, passage_targets, perform

ROOT = Path(__file__).resolve().parents[1]
D, A = 2, 3
SCALE = [Note(D, 0, 0, 4), Note(D, 2, 1, 4), Note(D, 4, 3, 4), Note(D, 5, 4, 4),
         Note(A, 0, 0, 4), Note(A, 2, 1, 4), Note(A, 4, 3, 4), Note(A, 5, 4, 4),
         Note(A, 0, 0, 4)]


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # --help only
    # The stored demo was played with the exact SDF (the CPU's default when it was made).
    motion = perform(passage_targets(SCALE), PerformerConfig(sdf="warp"))
    out = save_motion(motion, ROOT / "elgar_phys" / "data" / "demo_scale.npz")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
