// fuzz_gltf.cpp - libFuzzer target: glTF 2.0 (load_scene, formats/gltf.cpp).
// Input starting with the GLB magic "glTF" is written as scene.glb; anything else is JSON, written as
// scene.gltf, optionally followed by the line "@@BIN@@" and the bytes of the external buffer
// "scene.bin" that the seeds reference (data URIs are inside the JSON itself). A scene that loads is
// also simplified at a small budget.
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace radiosity;
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  std::string path;
  if (input.substr(0, 4) == "glTF") {
    path = fuzz::write_scratch("scene.glb", input);
  } else {
    const auto [json, bin] = fuzz::split_at(input, "\n@@BIN@@\n");
    path = fuzz::write_scratch("scene.gltf", json);
    fuzz::write_scratch("scene.bin", bin);
  }
  return fuzz::expect_clean([&] {
    Scene scene = load_scene(path);
    SimplifyOptions o;
    o.patch_budget = 64;
    simplify(scene, o);
  });
}
