// tests/fixtures.hpp - a small precomputed Cornell box shared by the compression and .radz tests.
#pragma once

#include <map>

#include "gl/passes.hpp"
#include "radiosity.hpp"
#include "stages/visibility.hpp"
#include "stages/lights.hpp"

namespace radiosity::test {

struct Precompute {
  Scene scene;
  Patches patches;
  FormFactors f;
  Transport t;
  std::vector<glm::vec3> emitters;  // incident1 from the scene's light
};

// CornellBox-Original at about `budget` patches, exact transport; built once per budget.
inline const Precompute& cornell_precompute(uint32_t budget) {
  static std::map<uint32_t, Precompute> cache;
  auto it = cache.find(budget);
  if (it != cache.end()) return it->second;
  Precompute p;
  p.scene = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  SimplifyOptions so;
  so.patch_budget = budget;
  p.patches = simplify(p.scene, so);
  RayScene rays(p.scene);
  p.f = form_factors(p.patches, rays, {});
  p.t = transport(p.f, p.patches, {});
  p.emitters = direct_from_emitters(p.f, p.patches);
  return cache.emplace(budget, std::move(p)).first->second;
}

// One light's direct irradiance on a scene's patches (about `budget` of them), by ray casting
// (direct_from_lights) and by the GL pass (shadow maps, Runtime::direct_light).
struct DirectLight {
  Patches patches;
  std::vector<glm::vec3> cpu, gpu;
};
inline DirectLight direct_light_cpu_and_gl(const Scene& s, const Light& l, uint32_t budget) {
  SimplifyOptions so;
  so.patch_budget = budget;
  DirectLight out;
  Precomputed d;  // the direct-light pass needs no transport
  d.patches = simplify(s, so);
  RayScene rays(s);
  out.cpu = direct_from_lights(d.patches, rays, std::span<const Light>(&l, 1));
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, s, d);
  rt.set_lights(std::span<const Light>(&l, 1));
  out.gpu = rt.direct_light();
  out.patches = std::move(d.patches);
  return out;
}

}  // namespace radiosity::test
