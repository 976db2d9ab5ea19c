// fuzz_obj.cpp - libFuzzer target: an OBJ file and the MTL file it names (load_scene, formats/obj.cpp).
// Input: OBJ text, then optionally the line "@@MTL@@" and the MTL text, written as scene.obj and
// scene.mtl in a scratch folder (the seeds say `mtllib scene.mtl`). A scene that loads is also
// simplified at a small budget, so the loader's output is checked by the stage that consumes it.
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace radiosity;
  const auto [obj, mtl] = fuzz::split_at({reinterpret_cast<const char*>(data), size}, "\n@@MTL@@\n");
  const std::string path = fuzz::write_scratch("scene.obj", obj);
  fuzz::write_scratch("scene.mtl", mtl);
  return fuzz::expect_clean([&] {
    Scene scene = load_scene(path);
    SimplifyOptions o;
    o.patch_budget = 64;
    simplify(scene, o);
  });
}
