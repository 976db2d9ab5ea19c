// tests/test_fuzz_regressions.cpp - every input that fuzzing found (tests/fuzz/regressions/TARGET/),
// replayed through the same harness as its libFuzzer target (tests/fuzz/harness.hpp): each must now
// be refused with radiosity::Error or accepted, never crash or throw anything else. Under
// `make sanitize` this also holds with ASan + UBSan watching. RESULTS.md "Fuzzing" lists them.
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "fuzz/harness.hpp"

using namespace radiosity;
using Catch::Matchers::Contains;

namespace {

std::string bytes_of(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return std::move(s).str();
}

const std::filesystem::path kRegressions = std::filesystem::path(RADIOSITY_SOURCE) / "tests" / "fuzz" / "regressions";

// The message of the Error the input is refused with, or "" when it is accepted.
template <class Run>
std::string outcome(Run run, const std::string& input) {
  try {
    run(input);
    return "";
  } catch (const Error& e) {
    return e.what();
  }
}

}  // namespace

TEST_CASE("every input fuzzing found is refused with an error or accepted, never a crash", "[scene][radz][fuzz]") {
  const std::pair<const char*, void (*)(std::string_view)> targets[] = {
      {"obj", fuzz::run_obj}, {"gltf", fuzz::run_gltf}, {"radz", fuzz::run_radz}, {"cli", fuzz::run_cli}};
  size_t replayed = 0;
  for (const auto& [name, run] : targets) {
    const std::filesystem::path dir = kRegressions / name;
    if (!std::filesystem::exists(dir)) continue;
    for (const auto& entry : std::filesystem::directory_iterator(dir)) {
      CAPTURE(entry.path().string());
      CHECK_NOTHROW(outcome(run, bytes_of(entry.path())));
      ++replayed;
    }
  }
  CHECK(replayed >= 1);
}

TEST_CASE("glTF indices of a signed component type are refused (fuzzing found -512 cast to unsigned)", "[scene][fuzz]") {
  CHECK_THAT(outcome(fuzz::run_gltf, bytes_of(kRegressions / "gltf" / "signed-short-indices")),
             Contains("indices must be unsigned integers"));
}
