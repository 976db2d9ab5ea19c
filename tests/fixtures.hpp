// tests/fixtures.hpp - a small precomputed Cornell box shared by the compression and .radz tests.
#pragma once

#include <map>

#include "radiosity.hpp"
#include "visibility.hpp"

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

}  // namespace radiosity::test
