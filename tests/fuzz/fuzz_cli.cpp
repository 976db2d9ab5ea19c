// fuzz_cli.cpp - libFuzzer target: the command-line option parser (cli/cli.hpp Args, cli/options.cpp).
// The input format is described at run_cli in harness.hpp.
#include "fuzz_common.hpp"

RADIOSITY_FUZZ_TARGET(radiosity::fuzz::run_cli)
