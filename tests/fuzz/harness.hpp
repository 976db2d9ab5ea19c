// harness.hpp - what each libFuzzer target does with one input, shared with the Catch2 test that
// replays every input fuzzing found (tests/test_fuzz_regressions.cpp, tests/fuzz/regressions/).
// Each function may throw radiosity::Error (the expected refusal); anything else is a bug.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

#include "cli/cli.hpp"
#include "formats/radz_prt.hpp"
#include "radiosity.hpp"
#include "formats/scene.hpp"
#include "stages/receivers.hpp"
#include "methods/prt.hpp"

namespace radiosity::fuzz {

// One folder per process under /dev/shm (or the temp folder), made on first use: loaders read by name.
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

// A scene that loads is also simplified at a small budget: the loader's output is checked by the
// stage that consumes it.
inline void load_and_simplify(const std::string& path) {
  Scene scene = load_scene(path);
  SimplifyOptions o;
  o.patch_budget = 64;
  simplify(scene, o);
}

// OBJ text, then optionally the line "@@MTL@@" and the text of scene.mtl (the seeds say
// `mtllib scene.mtl`).
inline void run_obj(std::string_view input) {
  const auto [obj, mtl] = split_at(input, "\n@@MTL@@\n");
  const std::string path = write_scratch("scene.obj", obj);
  write_scratch("scene.mtl", mtl);
  load_and_simplify(path);
}

// Starting with the GLB magic: scene.glb. Else JSON as scene.gltf, optionally followed by the line
// "@@BIN@@" and the bytes of the external buffer scene.bin.
inline void run_gltf(std::string_view input) {
  std::string path;
  if (input.substr(0, 4) == "glTF") {
    path = write_scratch("scene.glb", input);
  } else {
    const auto [json, bin] = split_at(input, "\n@@BIN@@\n");
    path = write_scratch("scene.gltf", json);
    write_scratch("scene.bin", bin);
  }
  load_and_simplify(path);
}

// A .radz file; one the reader accepts must be safe to use, so S x then runs with both kernels,
// the receivers' light and the transfer lookup; last, PRT's optional section (PRTT): its reader,
// and on what it accepts the per-frame dot products (most inputs have no PRTT: an Error, the
// expected refusal, after everything else has run).
inline void run_radz(std::string_view input) {
  const std::string path = write_scratch("in.radz", input);
  const Precomputed d = read_radz(path);
  const size_t n = d.patches.size();
  std::vector<glm::vec3> x(n, glm::vec3(1.0f)), y(n);
  multiply(d.transport, x, y, Kernel::kPortable);
  multiply(d.transport, x, y, Kernel::kAuto);
  // The transfer: the receivers' light, and the lookup on the first triangles at receivers' centres
  // and at a point far outside the grid.
  const Receivers& r = d.receivers;
  const std::vector<glm::vec3> e = receiver_light(r, std::vector<glm::vec3>(r.size(), glm::vec3(1.0f)), y, glm::vec3(0.5f));
  const uint32_t triangles = uint32_t(r.pieces.begin.size() - 1);
  for (uint32_t t = 0; t < std::min(triangles, 8u); ++t)
    for (const glm::vec3 p : {r.center[t % r.size()], glm::vec3(1e30f, -1e30f, 0.0f)}) {
      const LookupWeights w = transfer_at(r, t, p, r.normal[t % r.size()]);
      for (uint32_t k = 0; k < w.count; ++k) (void)e.at(w.receiver[k]);
    }
  const PrtVectors prt = read_radz_prt(path, d);
  (void)prt_irradiance(prt, sh_light(prt.order, glm::vec3(1.0f), {}), nullptr);
}

// One argument per line. The first line picks a command's option set (render, precompute, bench,
// patches; anything else: the one-shot form, which takes both), the rest are parsed as main.cpp
// does before any file is opened: --light values taken out, then Args, then every settings function.
inline void run_cli(std::string_view input) {
  using namespace radiosity::cli;
  std::vector<std::string> words;
  while (!input.empty()) {
    const size_t nl = input.find('\n');
    words.emplace_back(input.substr(0, nl));
    input = nl == std::string_view::npos ? std::string_view() : input.substr(nl + 1);
  }
  if (words.empty()) return;
  const std::string command = words[0];
  std::vector<char*> argv;
  for (size_t i = 1; i < words.size(); ++i) argv.push_back(words[i].data());
  int argc = int(argv.size());
  std::vector<std::string> allowed = render_options();
  if (command == "precompute" || command == "bench" || command == "patches") allowed = kPrecomputeOptions;
  else if (command != "render") allowed.insert(allowed.end(), kPrecomputeOptions.begin(), kPrecomputeOptions.end());
  if (command == "bench") allowed.insert(allowed.end(), {"threads", "gl", "spp", "subdivide", "counts"});
  const std::vector<std::string> lights = take_lights(argc, argv.data());
  const Args args(argc, argv.data(), allowed, {"quiet"});
  if (command == "bench") patch_counts(args, {1000});
  if (command != "precompute" && command != "patches") render_settings(args, lights);
  if (command != "render") precompute_settings(args);
}

}  // namespace radiosity::fuzz
