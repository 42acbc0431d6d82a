#!/usr/bin/env bash
# Everything a bare GPU machine without network access needs beside the checkout, put inside
# it (all these folders are git-ignored, so name them when copying the tree over):
#   .cache/elgar-phys/, .cache/pylib/torchcrepe/   geometry cache and the pitch model
#                                                  (scripts/prepare_synth_carry.py)
#   .whl/                                          wheels for Python 3.12: soundfile, cffi,
#                                                  pycparser, mido; pytest for the GPU tests;
#                                                  MuJoCo, trimesh, manifold3d (check, refine)
#                                                  and shapely, rtree, mapbox-earcut (their tests)
#   .whl_warp1/ .whl_warp2/ .whl_warp3/            warp-lang, as .venv has it, in three parts
#                                                  (one call carries 64 MiB with the checkout)
# There, scripts/gpu/env.sh installs the wheels, joins warp and points the package at the cache.
set -euo pipefail
cd "$(dirname "$0")/../.."
.venv/bin/python scripts/prepare_synth_carry.py | tail -1
for d in .whl .whl_warp1 .whl_warp2 .whl_warp3; do
  grep -qx "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >> .git/info/exclude
done
download() {
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
      --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
      --platform manylinux_2_24_x86_64 --platform manylinux_2_17_x86_64 \
      --platform manylinux2014_x86_64 "$@"
}
download -d .whl soundfile cffi pycparser mido pytest pluggy iniconfig packaging
# The same versions as .venv (MuJoCo's replay and the meshes must be the ones the tests expect).
pinned() { for n in "$@"; do echo "$n==$(.venv/bin/python -c "import importlib.metadata as m; print(m.version('$n'))")"; done; }
download -d .whl $(pinned mujoco mujoco-core glfw pyopengl trimesh manifold3d shapely rtree mapbox-earcut)
# Warp's wheel (150 MB) is more than a call carries: its two libraries are recompressed with xz
# (the bundle is about 102 MB), the bundle is cut in three, and each part goes in its own
# folder, carried by one of three calls back to back on one warm machine.
tmp=$(mktemp -d); trap 'rm -rf $tmp' EXIT
download -d $tmp "$(pinned warp-lang)"
( cd $tmp && mkdir u && cd u && unzip -q ../warp_lang-*.whl && rm -rf warp/tests warp/examples \
  && xz -T0 -6 -c warp/bin/warp.so > ../warp.so.xz \
  && tar cf - --exclude=warp/bin/warp.so . | xz -T0 -6 > ../rest.tar.xz )
tar cf $tmp/bundle.tar -C $tmp warp.so.xz rest.tar.xz
# Unequal parts: the first call also carries .whl, .cache/pylib and the f0 cache.
first=${WARP_PART1_MIB:-24}; second=${WARP_PART2_MIB:-50}
rm -rf .whl_warp1 .whl_warp2 .whl_warp3; mkdir .whl_warp1 .whl_warp2 .whl_warp3
part() { dd if=$tmp/bundle.tar of="$1" bs=1M status=none "${@:2}"; }
part .whl_warp1/warp_bundle.part1 count=$first
part .whl_warp2/warp_bundle.part2 skip=$first count=$second
part .whl_warp3/warp_bundle.part3 skip=$((first + second))
for d in .whl_warp1 .whl_warp2 .whl_warp3; do
  sha256sum < $tmp/bundle.tar | cut -d' ' -f1 > $d/warp_bundle.sha256; echo 3 > $d/warp_bundle.count
done
du -sh .cache .whl .whl_warp*
