// lights.cpp - the direct light on the patches (the incident1 of paper 3.2 steps 1-2, by ray casting on
// the CPU): the emitters' first flight through F, and the punctual lights with shadow rays.
#include "radiosity.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <sys/resource.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <chrono>
#include <cassert>
#include <cmath>
#include <fstream>
#include <sstream>
#include <numeric>
#include <tuple>

#include "gl/shading.hpp"
#include "stages/linalg.hpp"
#include "stages/progress.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "stages/form_factors.hpp"
#include "stages/lights.hpp"

namespace radiosity {

// =============================================================================================
// Direct light on patches (CPU reference)
// =============================================================================================

std::vector<glm::vec3> direct_from_emitters(const FormFactors& f, const Patches& patches) {
  const uint32_t n = f.n;
  std::vector<glm::vec3> h(n, glm::vec3(0.0f));
  std::vector<uint32_t> emitters;
  for (uint32_t j = 0; j < n; ++j)
    if (glm::any(glm::greaterThan(patches.emission[j], glm::vec3(0.0f)))) emitters.push_back(j);
  // Summed as blocked_sum adds (stages/form_factors.hpp: each block of kSumBlock columns, then the
  // blocks' parts in order; a block without emitters adds 0), so that the distributed form
  // factors' sum (dist::direct_from_emitters) gives the same bits.
  tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
    glm::dvec3 sum(0.0), part(0.0);
    uint32_t block = emitters.empty() ? 0 : emitters[0] / kSumBlock;
    for (uint32_t j : emitters) {
      if (j / kSumBlock != block) sum += part, part = glm::dvec3(0.0), block = j / kSumBlock;
      part += double(f(i, j)) * glm::dvec3(patches.emission[j]);
    }
    sum += part;
    h[i] = glm::vec3(sum * M_PI);
  });
  return h;
}

std::vector<glm::vec3> fixed_irradiance(const Precomputed& d, glm::vec3 sky) {
  assert(d.sky_visibility.size() == d.emitter_irradiance.size());
  std::vector<glm::vec3> h = d.emitter_irradiance;
  for (size_t i = 0; i < h.size(); ++i) h[i] += float(M_PI) * d.sky_visibility[i] * sky;
  return h;
}

int light_type_code(Light::Type type) {
  switch (type) {
    case Light::Type::kSpot: return shading::kLightSpot;
    case Light::Type::kDirectional: return shading::kLightDirectional;
    case Light::Type::kCosine: return shading::kLightCosine;
    case Light::Type::kPoint: break;
  }
  return shading::kLightPoint;
}

PreparedLight prepare_light(const Light& l) {
  PreparedLight p;
  p.type = light_type_code(l.type);
  p.position = l.position;
  p.direction = glm::length(l.direction) > 0.0f ? glm::normalize(l.direction) : glm::vec3(0.0f, 0.0f, -1.0f);
  p.range = l.range;
  p.cos_outer = std::cos(l.outer_cone);
  p.cos_inner = std::cos(l.inner_cone);
  p.intensity = l.intensity;
  return p;
}

glm::vec3 light_irradiance(const PreparedLight& l, glm::vec3 p, glm::vec3 n, float eps, Ray* shadow) {
  // The formula is gl/shading.glsl's light_unshadowed, which the GL passes run too.
  const glm::vec4 e = shading::light_unshadowed(l.type, l.position, l.direction, l.range, l.intensity, l.cos_outer, l.cos_inner, p, n);
  const glm::vec3 irradiance(e);
  if (irradiance == glm::vec3(0.0f)) return irradiance;
  if (l.type == shading::kLightDirectional) *shadow = Ray{p, -l.direction, eps, 1e30f};
  else *shadow = shadow_ray(p, l.position, eps);
  return irradiance;
}

glm::vec3 light_irradiance(const Light& l, glm::vec3 p, glm::vec3 n, float eps, Ray* shadow) {
  return light_irradiance(prepare_light(l), p, n, eps, shadow);
}

glm::vec3 surface_light(const PreparedLight& l, glm::vec3 p, glm::vec3 ns, glm::vec3 ng, float eps, Ray* shadow) {
  const glm::vec3 e = light_irradiance(l, p, ns, eps, shadow);
  return e == glm::vec3(0.0f) || glm::dot(ng, shadow->dir) <= 0.0f ? glm::vec3(0.0f) : e;
}

glm::vec3 surface_light(const Light& l, glm::vec3 p, glm::vec3 ns, glm::vec3 ng, float eps, Ray* shadow) {
  return surface_light(prepare_light(l), p, ns, ng, eps, shadow);
}

std::vector<Light> emitter_lights(const Scene& scene, uint32_t count, uint64_t seed) {
  std::vector<uint32_t> tri;
  std::vector<double> cdf;
  double total = 0.0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    const glm::vec3 le = scene.materials[scene.triangle_material[t]].emission;
    const double w = double(scene.area(t)) * std::max({le.r, le.g, le.b});
    if (!(w > 0.0)) continue;
    tri.push_back(t);
    total += w;
    cdf.push_back(total);
  }
  std::vector<Light> lights;
  if (tri.empty() || count == 0) return lights;
  const float eps = 1e-4f * scene.bounds.diagonal();
  Rng rng(seed, 0x656d6974);  // one Cranley-Patterson rotation of the whole point set
  const float shift_u = rng.uniform(), shift_v = rng.uniform();
  for (uint32_t k = 0; k < count; ++k) {
    // Stratified in the power CDF (first dimension), radical inverse in the second (Hammersley).
    double u = (double(k) + shift_u) / double(count);
    float v = radical_inverse2(k) + shift_v;
    v -= std::floor(v);
    const size_t e = std::min(size_t(std::upper_bound(cdf.begin(), cdf.end(), u * total) - cdf.begin()), tri.size() - 1);
    const double lo = e == 0 ? 0.0 : cdf[e - 1];
    const float ut = float(std::clamp((u * total - lo) / (cdf[e] - lo), 0.0, 1.0 - 1e-7));  // reused inside the triangle
    const uint32_t t = tri[e];
    const glm::vec3 q = sample_triangle(scene.vertex(t, 0), scene.vertex(t, 1), scene.vertex(t, 2), ut, v);
    const Material& m = scene.materials[scene.triangle_material[t]];
    const glm::vec3 n = glm::normalize(scene.cross(t));
    // p(x) = (w_t / total) / A_t, so I = L / (count p) = L A_t total / (count w_t).
    const double w_t = cdf[e] - lo;
    const glm::vec3 intensity = m.emission * float(double(scene.area(t)) * total / (double(count) * w_t));
    // One-sided: a double-sided emitter's other side is its twin triangle, sampled in its own right.
    Light l;
    l.type = Light::Type::kCosine;
    l.name = "emitter sample";
    l.direction = n;
    l.position = q + eps * l.direction;
    l.intensity = intensity;
    lights.push_back(l);
  }
  return lights;
}

std::vector<glm::vec3> direct_at_samples(std::span<const glm::vec3> points, std::span<const glm::vec3> normals, uint32_t m,
                                         const RayScene& rays, std::span<const Light> light_list, std::vector<uint8_t>* seen) {
  assert(m > 0 && points.size() % m == 0 && normals.size() == points.size());
  std::vector<PreparedLight> lights;
  for (const Light& l : light_list) lights.push_back(prepare_light(l));
  const uint32_t n = uint32_t(points.size() / m);
  std::vector<glm::vec3> h(n, glm::vec3(0.0f));
  const float eps = rays.epsilon();
  if (seen) seen->assign(size_t(n) * lights.size(), 0);
  // The shadow rays of a range of elements in one query: an element's m rays alone would fill
  // Embree's 16-wide packets by halves (m = 8), and a frame casts them for every receiver.
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    std::vector<Ray> shadow;
    std::vector<glm::vec3> value;
    std::vector<uint32_t> element, light;
    std::vector<uint8_t> visible;
    for (uint32_t i = r.begin(); i != r.end(); ++i)
      for (size_t q = size_t(i) * m; q < size_t(i + 1) * m; ++q)
        for (size_t l = 0; l < lights.size(); ++l) {
          Ray ray;
          const glm::vec3 e_irr = light_irradiance(lights[l], points[q], normals[q], eps, &ray);
          if (e_irr == glm::vec3(0.0f)) continue;
          shadow.push_back(ray);
          value.push_back(e_irr);
          element.push_back(i), light.push_back(uint32_t(l));
        }
    visible.resize(shadow.size());
    rays.occluded(shadow, visible, /*coherent=*/true);  // neighbouring elements' rays towards the same lights
    for (size_t k = 0; k < shadow.size(); ++k) {
      if (visible[k]) h[element[k]] += value[k];
      if (seen) (*seen)[size_t(element[k]) * lights.size() + light[k]] |= visible[k] ? kLightSeen : kLightHidden;
    }
    for (uint32_t i = r.begin(); i != r.end(); ++i) h[i] /= float(m);
  });
  return h;
}

uint32_t back_facing_directions(glm::vec3 position, const RayScene& rays) {
  std::vector<Ray> around(kEnclosureDirections);
  for (uint32_t k = 0; k < kEnclosureDirections; ++k) {
    // Fibonacci sphere: z uniform in (-1, 1), the golden angle between consecutive azimuths.
    const float z = 1.0f - 2.0f * (float(k) + 0.5f) / float(kEnclosureDirections), r = std::sqrt(std::max(0.0f, 1.0f - z * z));
    const float phi = 2.39996323f * float(k);
    around[k] = Ray{position, glm::vec3(r * std::cos(phi), r * std::sin(phi), z), 0.0f, 1e30f};
  }
  std::vector<Hit> hit(around.size());
  rays.intersect(around, hit);
  return uint32_t(std::count_if(hit.begin(), hit.end(), [](const Hit& h) { return h.triangle != UINT32_MAX && !h.front; }));
}

bool inside_solid(const Light& l, const RayScene& rays) {
  if (l.type == Light::Type::kDirectional) return false;
  return 4 * back_facing_directions(l.position, rays) >= 3 * kEnclosureDirections;
}

std::vector<Light> lights_in_the_open(std::span<const Light> lights, const RayScene& rays) {
  std::vector<Light> out;
  for (const Light& l : lights)
    if (!inside_solid(l, rays)) out.push_back(l);
  return out;
}

std::vector<glm::vec3> direct_from_lights(const Patches& patches, const RayScene& rays, std::span<const Light> lights) {
  // Every patch has the same number of sample points (simplify, read_radz).
  const uint32_t m = patches.size() ? patches.sample_begin[1] : 1;
  return direct_at_samples(patches.sample_point, patches.sample_normal, m, rays, lights);
}

}  // namespace radiosity
