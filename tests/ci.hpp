// tests/ci.hpp - nothing skipped silently in CI (issue 31, point 8). A test that needs something
// the machine may lack (../shared's Sponza, the AVX2 or AVX-512 kernels) skips with a warning on a
// developer's machine, but where the environment says CI=true (or 1) it must run or fail, unless
// RADIOSITY_ALLOW_SKIP names it: a comma-separated list of "sponza", "mpi", "avx2", "avx512"
// (tests/ci_lib.sh is the same rule for the scripts).
#pragma once

#include <cstdlib>
#include <sstream>
#include <string>

namespace radiosity::test {

inline bool running_in_ci() {
  const char* ci = std::getenv("CI");
  if (!ci) return false;
  const std::string v(ci);
  return v == "true" || v == "TRUE" || v == "True" || v == "1";
}

// Whether RADIOSITY_ALLOW_SKIP lists `what`.
inline bool skip_allowed(const std::string& what) {
  const char* allow = std::getenv("RADIOSITY_ALLOW_SKIP");
  if (!allow) return false;
  std::stringstream list(allow);
  for (std::string item; std::getline(list, item, ',');)
    if (item == what) return true;
  return false;
}

// True where a missing `what` must fail the test: in CI, not opted out.
inline bool must_run(const std::string& what) { return running_in_ci() && !skip_allowed(what); }

}  // namespace radiosity::test
