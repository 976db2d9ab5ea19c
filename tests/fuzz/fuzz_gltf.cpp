// fuzz_gltf.cpp - libFuzzer target: glTF 2.0 (load_scene, formats/gltf.cpp).
// The input format is described at run_gltf in harness.hpp.
#include "fuzz_common.hpp"

RADIOSITY_FUZZ_TARGET(radiosity::fuzz::run_gltf)
