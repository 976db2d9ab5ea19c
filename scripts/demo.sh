#!/usr/bin/env bash
# `make demo`: runs the furthest pipeline stage that exists on the bundled Cornell box.
set -euo pipefail
bin=${1:-build/radiosity}
mkdir -p out
echo "demo: the renderer is not built yet; running the furthest stage that exists (the precompute)."
"$bin" info samples/CornellBox-Original.obj
"$bin" patches samples/CornellBox-Original.obj out/cornell-patches.obj
"$bin" precompute samples/CornellBox-Original.obj out/cornell.radz
"$bin" inspect out/cornell.radz
echo "demo: wrote out/cornell-patches.obj (MeshLab, Blender) and out/cornell.radz"
