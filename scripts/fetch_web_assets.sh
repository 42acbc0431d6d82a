#!/usr/bin/env bash
# Fetch the pinned three.js release from the npm registry (curl + tar, no node needed), check its
# sha256 and copy the few files the web view embeds, with three.js's MIT licence, into
# elgar_phys/data/web/ (ignored by git). Run by scripts/setup.sh; safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION="0.160.1"
SHA256="d462f9bb4a53d0a75f5ebba49ec1c69847f166cd1bd6cbfdd98ce0b5b7988609"
URL="https://registry.npmjs.org/three/-/three-${VERSION}.tgz"
DEST="elgar_phys/data/web"
CACHE=".cache/web"
FILES=(build/three.module.min.js examples/jsm/loaders/GLTFLoader.js
       examples/jsm/utils/BufferGeometryUtils.js examples/jsm/controls/OrbitControls.js LICENSE)

if [ -f "$DEST/three-VERSION" ] && [ "$(cat "$DEST/three-VERSION")" = "$VERSION" ]; then
  echo "three.js $VERSION is in $DEST"
  exit 0
fi
mkdir -p "$CACHE" "$DEST"
tarball="$CACHE/three-${VERSION}.tgz"
if [ ! -f "$tarball" ] || ! echo "$SHA256  $tarball" | sha256sum -c --quiet - 2>/dev/null; then
  curl -sSfL --retry 3 -o "$tarball.part" "$URL"
  mv "$tarball.part" "$tarball"
fi
if ! echo "$SHA256  $tarball" | sha256sum -c --quiet -; then
  rm -f "$tarball"
  echo "fetch_web_assets: $URL does not have the pinned sha256" >&2
  exit 1
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
tar -xzf "$tarball" -C "$tmp" "${FILES[@]/#/package/}"
for f in "${FILES[@]}"; do
  name="$(basename "$f")"
  [ "$name" = "LICENSE" ] && name="three-LICENSE.txt"
  cp "$tmp/package/$f" "$DEST/$name"
done
echo "$VERSION" > "$DEST/three-VERSION"
echo "three.js $VERSION -> $DEST"
