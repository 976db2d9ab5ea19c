// fuzz_cli.cpp - libFuzzer target: the command-line option parser (cli.hpp Args, options.cpp).
// Input: one argument per line. The first line picks the option set of a command (render, precompute,
// bench, patches; anything else: the one-shot form, which takes both), the rest are its arguments,
// parsed the way main.cpp does before any file is opened: --light values taken out, then Args, then
// every settings function. Refusals must be radiosity::Error.
#include <vector>

#include "cli.hpp"
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace radiosity;
  using namespace radiosity::cli;
  std::vector<std::string> words;
  std::string_view rest(reinterpret_cast<const char*>(data), size);
  while (!rest.empty()) {
    const size_t nl = rest.find('\n');
    words.emplace_back(rest.substr(0, nl));
    rest = nl == std::string_view::npos ? std::string_view() : rest.substr(nl + 1);
  }
  if (words.empty()) return 0;
  const std::string command = words[0];
  std::vector<char*> argv;
  for (size_t i = 1; i < words.size(); ++i) argv.push_back(words[i].data());
  int argc = int(argv.size());
  return fuzz::expect_clean([&] {
    std::vector<std::string> allowed = kRenderOptions;
    if (command == "precompute" || command == "bench" || command == "patches") allowed = kPrecomputeOptions;
    else if (command != "render") allowed.insert(allowed.end(), kPrecomputeOptions.begin(), kPrecomputeOptions.end());
    if (command == "bench") allowed.insert(allowed.end(), {"threads", "gl", "spp", "subdivide", "counts"});
    const std::vector<std::string> lights = take_lights(argc, argv.data());
    const Args args(argc, argv.data(), allowed, {"quiet"});
    if (command == "bench") patch_counts(args, {1000});
    if (command != "precompute" && command != "patches") render_settings(args, lights);
    if (command != "render") precompute_settings(args);
  });
}
