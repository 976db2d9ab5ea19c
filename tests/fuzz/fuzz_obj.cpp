// fuzz_obj.cpp - libFuzzer target: an OBJ file and the MTL file it names (load_scene, formats/obj.cpp).
// The input format is described at run_obj in harness.hpp.
#include "fuzz_common.hpp"

RADIOSITY_FUZZ_TARGET(radiosity::fuzz::run_obj)
