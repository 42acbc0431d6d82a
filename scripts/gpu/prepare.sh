#!/usr/bin/env bash
# Everything a bare GPU machine without network access needs beside the checkout, put inside
# it (both folders are git-ignored, so name them when copying the tree over):
#   .cache/elgar-phys/, .cache/pylib/torchcrepe/   geometry cache and the pitch model
#                                                  (scripts/prepare_synth_carry.py)
#   .whl/                                          wheels for Python 3.12: soundfile, cffi,
#                                                  pycparser, mido; pytest for the GPU tests
# There, scripts/gpu/env.sh installs the wheels and points the package at the cache.
set -euo pipefail
cd "$(dirname "$0")/../.."
.venv/bin/python scripts/prepare_synth_carry.py | tail -1
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo /.whl/ >> .git/info/exclude
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
    --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 -d .whl soundfile cffi pycparser mido pytest pluggy iniconfig packaging
du -sh .cache .whl
