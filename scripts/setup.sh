#!/usr/bin/env bash
# Idempotent set-up: installs the Debian 12 packages radiosity builds against, if any is missing.
# With --test (`make test`), also what the suite's viewer check needs (tests/cli_bake_viewer.sh):
# Chromium (and npm, when the machine has none) from Debian and tests/viewer's npm packages
# (three.js and playwright-core, the versions of its package-lock.json). Called by `make demo` and
# `make test` before configuring; safe to run again.
set -eu
pkgs="cmake g++ make pkg-config libembree-dev libtbb-dev libtinyobjloader-dev libtinygltf-dev
nlohmann-json3-dev libstb-dev libglm-dev libopenimageio-dev openimageio-tools libosmesa6-dev
libegl-dev libegl-mesa0 libgl1-mesa-dri libgl-dev catch2 libsquish-dev zlib1g-dev libopenblas-dev liblapacke-dev librsvg2-bin
clang libclang-rt-14-dev python3 python3-numpy openmpi-bin libopenmpi-dev libscalapack-openmpi-dev"
testing=0
[ "${1:-}" = "--test" ] && testing=1
if [ $testing = 1 ]; then
  pkgs="$pkgs chromium"
  command -v npm >/dev/null 2>&1 || pkgs="$pkgs npm"
fi
missing=""
for p in $pkgs; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
here=$(cd "$(dirname "$0")/.." && pwd)
viewer() {  # the glTF viewer the bake is checked with (tests/cli_bake_viewer.sh)
  [ $testing = 1 ] || return 0
  [ -f "$here/tests/viewer/node_modules/three/package.json" ] && [ -f "$here/tests/viewer/node_modules/playwright-core/package.json" ] && return 0
  command -v npm >/dev/null 2>&1 || { echo "setup: error: npm is missing (the viewer check needs Node.js and npm)" >&2; exit 1; }
  # npm's registry (the one network this set-up uses besides Debian's mirrors).
  echo "setup: installing tests/viewer's npm packages"
  npm ci --prefix "$here/tests/viewer" --no-audit --no-fund --loglevel=error
}
[ -z "$missing" ] && { viewer; exit 0; }
echo "setup: installing missing packages:$missing"
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO=sudo; else
    echo "setup: error: packages missing ($missing) and not root; run as root or install them" >&2
    exit 1
  fi
else SUDO=""; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
# shellcheck disable=SC2086
$SUDO apt-get install -y -q --no-install-recommends $missing
viewer
