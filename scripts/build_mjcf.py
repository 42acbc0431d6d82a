"""Write the MuJoCo scene (`mjcf/`) from the Python definitions of body, cello and bow.

    python scripts/build_mjcf.py [--out mjcf]

`tests/test_mjcf.py` fails when the committed files differ from a fresh build.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from elgar_phys.scene.mjcf import build_scene

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "mjcf")
    args = parser.parse_args()
    files = build_scene()
    if (args.out / "assets").exists():
        shutil.rmtree(args.out / "assets")
    for name, text in files.items():
        path = args.out / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    print(f"wrote {len(files)} files to {args.out}")


if __name__ == "__main__":
    main()
