// pathtrace.cpp - the reference: a diffuse path tracer on Embree with next-event estimation for
// emissive triangles and punctual lights, Russian roulette, deterministic per seed. Paths run as
// wavefronts (a tile's paths advance together) so that every ray query is a batch.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>

#include "progress.hpp"
#include "radiosity.hpp"
#include "sampling.hpp"
#include "visibility.hpp"

namespace radiosity {

namespace {

// Emissive triangles, chosen in proportion to area times brightest channel (their power).
struct Emitters {
  std::vector<uint32_t> triangle;
  std::vector<double> cdf;         // cumulative weight, normalised to 1
  std::vector<float> pdf;          // probability of choosing each, divided by its area: the area density
  std::vector<float> triangle_pdf;  // the same by scene triangle (0: not an emitter), for MIS
  bool empty() const { return triangle.empty(); }
};

Emitters find_emitters(const Scene& scene) {
  Emitters e;
  double total = 0.0;
  std::vector<double> w;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    const glm::vec3 le = scene.materials[scene.triangle_material[t]].emission;
    const double weight = double(scene.area(t)) * std::max({le.r, le.g, le.b});
    if (weight <= 0.0) continue;
    e.triangle.push_back(t);
    w.push_back(weight);
    total += weight;
  }
  double cum = 0.0;
  for (size_t k = 0; k < w.size(); ++k) {
    cum += w[k] / total;
    e.cdf.push_back(cum);
    e.pdf.push_back(float(w[k] / total / scene.area(e.triangle[k])));
  }
  if (!e.cdf.empty()) e.cdf.back() = 1.0;
  e.triangle_pdf.assign(scene.triangle_count(), 0.0f);
  for (size_t k = 0; k < e.triangle.size(); ++k) e.triangle_pdf[e.triangle[k]] = e.pdf[k];
  return e;
}

struct Path {
  glm::vec3 throughput;
  uint32_t pixel;
  uint32_t depth;
  Rng rng;
  float bsdf_pdf;  // solid-angle density of the direction that led here (cos / pi), for MIS
};

// Power heuristic with beta = 2 (Veach 1997, sec. 9.2).
inline float power_heuristic(float a, float b) { return a * a / (a * a + b * b); }

}  // namespace

std::vector<float> path_trace(const Scene& scene, const RayScene& rays, std::span<const Light> lights, const Camera& camera,
                              int width, int height, const PathTraceOptions& options) {
  assert(width > 0 && height > 0);
  const Emitters emitters = find_emitters(scene);
  const float eps = rays.epsilon();
  const float aspect = camera.aspect > 0.0f ? camera.aspect : float(width) / float(height);
  const PixelRays cam(camera.eye, camera.target, camera.up, camera.yfov, aspect, width, height);
  std::vector<float> image(size_t(width) * height * 3, 0.0f);
  const int tile = 16;
  const int tiles_x = (width + tile - 1) / tile, tiles_y = (height + tile - 1) / tile;
  Progress progress("path tracing", uint64_t(tiles_x) * tiles_y, options.progress);
  // Samples of a pixel run in rounds so a tile's wavefront stays small.
  const uint32_t round_spp = std::min<uint32_t>(options.spp, 64);

  tbb::parallel_for(0, tiles_x * tiles_y, [&](int tile_index) {
    const int x0 = (tile_index % tiles_x) * tile, y0 = (tile_index / tiles_x) * tile;
    const int x1 = std::min(width, x0 + tile), y1 = std::min(height, y0 + tile);
    std::vector<glm::dvec3> sum(size_t(tile) * tile, glm::dvec3(0.0));
    std::vector<Path> paths, next;
    std::vector<Ray> ray, shadow;
    std::vector<Hit> hit;
    std::vector<uint8_t> visible;
    std::vector<std::pair<uint32_t, glm::vec3>> pending;  // (local pixel, contribution if unoccluded)
    for (uint32_t s0 = 0; s0 < options.spp; s0 += round_spp) {
      const uint32_t s1 = std::min(options.spp, s0 + round_spp);
      paths.clear();
      ray.clear();
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x)
          for (uint32_t s = s0; s < s1; ++s) {
            const uint32_t local = uint32_t((y - y0) * tile + (x - x0));
            Path p{glm::vec3(1.0f), local, 0, Rng(options.seed, (uint64_t(y) * width + x) * 65536ull + s), 0.0f};
            const float u = float(x) + p.rng.uniform(), v = float(y) + p.rng.uniform();
            ray.push_back(Ray{camera.eye, cam.dir(u, v), 0.0f, 1e30f});
            paths.push_back(p);
          }
      while (!paths.empty()) {
        hit.resize(ray.size());
        rays.intersect(ray, hit);
        next.clear();
        shadow.clear();
        pending.clear();
        std::vector<Ray> next_ray;
        next_ray.reserve(ray.size());
        for (size_t k = 0; k < paths.size(); ++k) {
          Path& p = paths[k];
          const Hit& h = hit[k];
          if (h.triangle == UINT32_MAX) {  // left the scene: the sky's radiance after a bounce
            // (the camera's own misses stay black, as in the GL image; only BSDF sampling finds it)
            if (p.depth > 0) sum[p.pixel] += glm::dvec3(p.throughput * options.sky);
            continue;
          }
          const Material& m = scene.materials[scene.triangle_material[h.triangle]];
          glm::vec3 n = glm::normalize(scene.cross(h.triangle));
          // Emission reached by this path: in full from the camera; after a bounce, weighted against
          // the light sampling that could have found the same point (multiple importance sampling).
          const float cos_l = std::abs(glm::dot(n, ray[k].dir));
          auto emitted = [&] {
            if (p.depth == 0) return 1.0f;
            const float light_pdf = emitters.triangle_pdf[h.triangle] * h.t * h.t / std::max(cos_l, 1e-8f);
            return power_heuristic(p.bsdf_pdf, light_pdf);
          };
          // Patches are one-sided, and so is this reference: a back face absorbs. (A double-sided
          // material's back is the front of its twin, Scene::triangle_twin: the ray finds that.)
          if (!h.front) continue;
          if (glm::any(glm::greaterThan(m.emission, glm::vec3(0.0f)))) sum[p.pixel] += glm::dvec3(p.throughput * m.emission * emitted());
          const glm::vec3 x = ray[k].origin + h.t * ray[k].dir;
          // The albedo at the hit point: the material's texture at its uv (the GL pass's per-pixel albedo).
          const glm::vec3 albedo = scene.albedo_at(h.triangle, h.u, h.v);
          const glm::vec3 f = p.throughput * albedo * float(M_1_PI);  // Lambertian BRDF x throughput
          // Next-event estimation: one point on one emissive triangle, chosen by power.
          if (!emitters.empty() && glm::any(glm::greaterThan(albedo, glm::vec3(0.0f)))) {
            const double u = p.rng.uniform();
            const size_t e = std::min(size_t(std::lower_bound(emitters.cdf.begin(), emitters.cdf.end(), u) - emitters.cdf.begin()),
                                      emitters.triangle.size() - 1);
            const uint32_t t = emitters.triangle[e];
            const float r1 = std::sqrt(p.rng.uniform()), r2 = p.rng.uniform();
            const glm::vec3 q = (1.0f - r1) * scene.vertex(t, 0) + r1 * (1.0f - r2) * scene.vertex(t, 1) + r1 * r2 * scene.vertex(t, 2);
            const glm::vec3 ln = glm::normalize(scene.cross(t));
            const glm::vec3 to = q - x;
            const float d2 = glm::dot(to, to);
            const glm::vec3 w = to / std::sqrt(d2);
            const float cx = glm::dot(n, w);
            const Material& lm = scene.materials[scene.triangle_material[t]];
            const float cl = -glm::dot(ln, w);  // one-sided: a double-sided emitter's twin is sampled too
            if (cx > 0.0f && cl > 0.0f && d2 > 0.0f) {
              // Area measure: L cos_x cos_l / d^2 / pdf_area, weighted against BSDF sampling.
              const float light_pdf = emitters.pdf[e] * d2 / cl, bsdf_pdf = cx * float(M_1_PI);
              const glm::vec3 c = f * lm.emission * (cx * cl / (d2 * emitters.pdf[e]) * power_heuristic(light_pdf, bsdf_pdf));
              shadow.push_back(Ray{x, to, eps, 1.0f - 1e-4f});
              pending.push_back({p.pixel, c});
            }
          }
          for (const Light& l : lights) {  // punctual lights, each once (the formulas of direct_from_lights)
            Ray sray;
            const glm::vec3 e = light_irradiance(l, x, n, eps, &sray);
            if (e == glm::vec3(0.0f)) continue;
            shadow.push_back(sray);
            pending.push_back({p.pixel, f * e});
          }
          // Bounce: cosine-weighted direction; BRDF cos / pdf = albedo.
          if (p.depth + 1 >= options.max_depth) continue;
          p.throughput *= albedo;
          if (p.depth >= 3) {  // Russian roulette (Arvo & Kirk 1990)
            const float survive = std::min(0.95f, std::max({p.throughput.r, p.throughput.g, p.throughput.b}));
            if (p.rng.uniform() >= survive) continue;
            p.throughput /= survive;
          }
          if (!glm::any(glm::greaterThan(p.throughput, glm::vec3(0.0f)))) continue;
          glm::vec3 t, b;
          basis(n, t, b);
          const float r = std::sqrt(p.rng.uniform()), phi = 6.28318531f * p.rng.uniform();
          const float lx = r * std::cos(phi), ly = r * std::sin(phi), lz = std::sqrt(std::max(0.0f, 1.0f - r * r));
          p.depth++;
          p.bsdf_pdf = lz * float(M_1_PI);
          next.push_back(p);
          next_ray.push_back(Ray{x, lx * t + ly * b + lz * n, eps, 1e30f});
        }
        visible.resize(shadow.size());
        rays.occluded(shadow, visible);
        for (size_t k = 0; k < pending.size(); ++k)
          if (visible[k]) sum[pending[k].first] += glm::dvec3(pending[k].second);
        std::swap(paths, next);
        std::swap(ray, next_ray);
      }
    }
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x) {
        const glm::dvec3 v = sum[size_t((y - y0) * tile + (x - x0))] / double(options.spp);
        for (int c = 0; c < 3; ++c) image[(size_t(y) * width + x) * 3 + c] = float(v[c]);
      }
    progress.advance();
  });
  return image;
}

}  // namespace radiosity
