// fuzz_common.hpp - the libFuzzer entry point of each target (tests/fuzz/fuzz_*.cpp) and the rule for
// what counts as a finding: a crash, a sanitizer report, a hang (libFuzzer's -timeout), an allocation
// above -rss_limit_mb / -malloc_limit_mb, or an exception other than radiosity::Error. The command
// line turns any std::exception into an error line, but only Error carries a message written for the
// user, so a std::out_of_range or a std::bad_alloc escaping a parser is a bug too.
#pragma once

#include <cstdio>
#include <cstdlib>

#include "harness.hpp"

#define RADIOSITY_FUZZ_TARGET(run)                                                        \
  extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {               \
    try {                                                                                 \
      run(std::string_view(reinterpret_cast<const char*>(data), size));                   \
    } catch (const radiosity::Error&) {                                                   \
    } catch (const std::exception& e) {                                                   \
      std::fprintf(stderr, "fuzz: exception other than radiosity::Error: %s\n", e.what()); \
      std::abort();                                                                       \
    }                                                                                     \
    return 0;                                                                             \
  }
