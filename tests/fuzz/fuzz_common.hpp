// fuzz_common.hpp - what the libFuzzer targets share: a private scratch folder for the files a loader
// reads by name, and the rule for what counts as a finding.
//
// A finding is a crash, a sanitizer report, a hang (libFuzzer's -timeout), an allocation above
// -rss_limit_mb / -malloc_limit_mb, or an exception other than radiosity::Error: the command line turns
// any std::exception into an error line, but only Error carries a message written for the user, so a
// std::out_of_range or a std::bad_alloc escaping a parser is a bug too.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "radiosity.hpp"

namespace radiosity::fuzz {

// One folder per process under /dev/shm (or $TMPDIR), made on first use.
inline const std::filesystem::path& scratch() {
  static const std::filesystem::path dir = [] {
    std::filesystem::path base = std::filesystem::exists("/dev/shm") ? "/dev/shm" : std::filesystem::temp_directory_path();
    std::filesystem::path d = base / ("radiosity-fuzz-" + std::to_string(getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

inline std::string write_scratch(const std::string& name, std::string_view bytes) {
  const std::filesystem::path p = scratch() / name;
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), std::streamsize(bytes.size()));
  return p.string();
}

// The input split at the first `marker`: the part before it and the part after (empty when absent).
inline std::pair<std::string_view, std::string_view> split_at(std::string_view data, std::string_view marker) {
  const size_t at = data.find(marker);
  if (at == std::string_view::npos) return {data, {}};
  return {data.substr(0, at), data.substr(at + marker.size())};
}

// Runs `fn`; radiosity::Error is the expected way to refuse input, anything else aborts (a finding).
template <class Fn>
int expect_clean(Fn&& fn) {
  try {
    fn();
  } catch (const radiosity::Error&) {
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: exception other than radiosity::Error: %s\n", e.what());
    std::abort();
  }
  return 0;
}

}  // namespace radiosity::fuzz
