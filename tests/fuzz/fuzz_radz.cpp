// fuzz_radz.cpp - libFuzzer target: the .radz reader (read_radz, formats/radz.cpp), then S x on what it accepts.
// The input format is described at run_radz in harness.hpp.
#include "fuzz_common.hpp"

RADIOSITY_FUZZ_TARGET(radiosity::fuzz::run_radz)
