#!/usr/bin/env bash
# Create .venv with the CPU build of torch and elgar-phys (editable) and its tools.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# Pinned first, so nothing later pulls a multi-GB CUDA build of torch.
.venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[dev,export,usd]"
# torchcrepe ships its weights; its torchaudio dependency would pull CUDA, so no deps here.
.venv/bin/python -m pip install -q --no-deps "torchcrepe==0.0.24"
# three.js for the web view of `elgar-phys export --html` (optional: the page is not written without it).
scripts/fetch_web_assets.sh || echo "three.js not fetched: export --html is unavailable" >&2
echo "elgar-phys is set up in .venv"
