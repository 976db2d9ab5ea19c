#!/usr/bin/env bash
# `make demo`: runs the furthest pipeline stage that exists on the bundled Cornell box.
set -euo pipefail
bin=${1:-build/radiosity}
mkdir -p out
echo "demo: the renderer is not built yet; running the furthest stage that exists (form factors)."
"$bin" info samples/CornellBox-Original.obj
"$bin" patches samples/CornellBox-Original.obj out/cornell-patches.obj
"$bin" bench formfactors samples/CornellBox-Original.obj
echo "demo: patches written to out/cornell-patches.obj (open it in MeshLab or Blender)"
