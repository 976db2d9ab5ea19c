// pathtrace.cpp - the reference: a diffuse path tracer on Embree with next-event estimation for
// emissive triangles and punctual lights, Russian roulette, deterministic per seed. Paths run as
// wavefronts (a tile's paths advance together) so that every ray query is a batch.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>

#include "stages/progress.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "methods/table.hpp"
#include "stages/lights.hpp"
#include "methods/pathtrace.hpp"
#include <chrono>
#include <cstdio>

namespace radiosity {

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

size_t Emitters::pick(double u) const {
  return std::min(size_t(std::lower_bound(cdf.begin(), cdf.end(), u) - cdf.begin()), triangle.size() - 1);
}

namespace {

struct Path {
  glm::vec3 throughput;
  uint32_t slot;  // where its light is summed (a pixel of the tile, a point)
  uint32_t depth;
  Rng rng;
  float bsdf_pdf;  // solid-angle density of the direction that led here (cos / pi), for MIS
};


// Scratch of one wavefront (per task).
struct Wavefront {
  std::vector<Path> paths, next;
  std::vector<Ray> ray, next_ray, shadow;
  std::vector<Hit> hit;
  std::vector<uint8_t> visible;
  std::vector<std::pair<uint32_t, glm::vec3>> pending;  // (slot, contribution if unoccluded)
};

// Runs the paths of `w` (w.paths with their first rays w.ray) to their ends, adding the radiance
// each carries back to sum[slot]: emission reached (in full on the first segment, after a bounce
// weighted against light sampling by MIS), next-event estimation of one emissive triangle by power
// and of every punctual light at each vertex, the sky where a path leaves the scene, Russian
// roulette after 3 bounces. Cosines are taken at the shading normal (Scene::shading_normal);
// visibility, offsets and the side a direction leaves from at the geometric one, so a bounce
// direction or a light below the geometric surface contributes nothing.
void run_paths(const Scene& scene, const RayScene& rays, std::span<const Light> lights, const Emitters& emitters,
               const PathTraceOptions& options, Wavefront& w, std::vector<glm::dvec3>& sum) {
  const float eps = rays.epsilon();
  while (!w.paths.empty()) {
    w.hit.resize(w.ray.size());
    rays.intersect(w.ray, w.hit);
    w.next.clear();
    w.next_ray.clear();
    w.shadow.clear();
    w.pending.clear();
    for (size_t k = 0; k < w.paths.size(); ++k) {
      Path& p = w.paths[k];
      const Hit& h = w.hit[k];
      if (h.triangle == UINT32_MAX) {  // left the scene: the sky's radiance (what the camera sees there too)
        sum[p.slot] += glm::dvec3(p.throughput * options.sky);
        continue;
      }
      const Material& m = scene.materials[scene.triangle_material[h.triangle]];
      const glm::vec3 ng = glm::normalize(scene.cross(h.triangle));
      // Emission reached by this path: in full on its first segment; after a bounce, weighted against
      // the light sampling that could have found the same point (multiple importance sampling).
      const float cos_l = std::abs(glm::dot(ng, w.ray[k].dir));
      auto emitted = [&] {
        if (p.depth == 0) return 1.0f;
        const float light_pdf = emitters.triangle_pdf[h.triangle] * h.t * h.t / std::max(cos_l, 1e-8f);
        return power_heuristic(p.bsdf_pdf, light_pdf);
      };
      // Patches are one-sided, and so is this reference: a back face absorbs. (A double-sided
      // material's back is the front of its twin, Scene::triangle_twin: the ray finds that.)
      if (!h.front) continue;
      if (glm::any(glm::greaterThan(m.emission, glm::vec3(0.0f)))) sum[p.slot] += glm::dvec3(p.throughput * m.emission * emitted());
      const glm::vec3 x = w.ray[k].origin + h.t * w.ray[k].dir;
      const glm::vec3 ns = scene.shading_normal(h.triangle, h.u, h.v);
      // The albedo at the hit point: the material's texture at its uv (the GL pass's per-pixel albedo).
      const glm::vec3 albedo = scene.albedo_at(h.triangle, h.u, h.v);
      const glm::vec3 f = p.throughput * albedo * float(M_1_PI);  // Lambertian BRDF x throughput
      // Next-event estimation: one point on one emissive triangle, chosen by power.
      if (!emitters.empty() && glm::any(glm::greaterThan(albedo, glm::vec3(0.0f)))) {
        const size_t e = emitters.pick(p.rng.uniform());
        const uint32_t t = emitters.triangle[e];
        const float u = p.rng.uniform(), v = p.rng.uniform();
        const glm::vec3 q = sample_triangle(scene.vertex(t, 0), scene.vertex(t, 1), scene.vertex(t, 2), u, v);
        const glm::vec3 ln = glm::normalize(scene.cross(t));
        const glm::vec3 to = q - x;
        const float d2 = glm::dot(to, to);
        const glm::vec3 dir = to / std::sqrt(d2);
        const float cx = glm::dot(ns, dir);
        const Material& lm = scene.materials[scene.triangle_material[t]];
        const float cl = -glm::dot(ln, dir);  // one-sided: a double-sided emitter's twin is sampled too
        if (cx > 0.0f && cl > 0.0f && d2 > 0.0f && glm::dot(ng, dir) > 0.0f) {
          // Area measure: L cos_x cos_l / d^2 / pdf_area, weighted against BSDF sampling; at the
          // path's last vertex (max_depth) no bounce follows to find the emitter the other way, so
          // light sampling takes all of it (a weight below 1 there lost part of the last bounce's
          // light: --pt-bounces K gave less than K bounces' worth; tests/cli_values.sh, the furnace).
          const float light_pdf = emitters.pdf[e] * d2 / cl, bsdf_pdf = cx * float(M_1_PI);
          const float weight = p.depth + 1 >= options.max_depth ? 1.0f : power_heuristic(light_pdf, bsdf_pdf);
          const glm::vec3 c = f * lm.emission * (cx * cl / (d2 * emitters.pdf[e]) * weight);
          w.shadow.push_back(shadow_ray(x, q, eps));
          w.pending.push_back({p.slot, c});
        }
      }
      for (const Light& l : lights) {  // punctual lights, each once (the formulas of direct_from_lights)
        Ray sray;
        const glm::vec3 e = surface_light(l, x, ns, ng, eps, &sray);
        if (e == glm::vec3(0.0f)) continue;
        w.shadow.push_back(sray);
        w.pending.push_back({p.slot, f * e});
      }
      // Bounce: cosine-weighted direction about the shading normal; BRDF cos / pdf = albedo.
      if (p.depth + 1 >= options.max_depth) continue;
      p.throughput *= albedo;
      if (p.depth >= 3) {  // Russian roulette (Arvo & Kirk 1990)
        const float survive = std::min(0.95f, std::max({p.throughput.r, p.throughput.g, p.throughput.b}));
        if (p.rng.uniform() >= survive) continue;
        p.throughput /= survive;
      }
      if (!glm::any(glm::greaterThan(p.throughput, glm::vec3(0.0f)))) continue;
      glm::vec3 t, b;
      basis(ns, t, b);
      const float r = std::sqrt(p.rng.uniform()), phi = 6.28318531f * p.rng.uniform();
      const float lx = r * std::cos(phi), ly = r * std::sin(phi), lz = std::sqrt(std::max(0.0f, 1.0f - r * r));
      const glm::vec3 dir = lx * t + ly * b + lz * ns;
      if (glm::dot(dir, ng) <= 0.0f) continue;  // below the geometric surface: absorbed
      p.depth++;
      p.bsdf_pdf = lz * float(M_1_PI);
      w.next.push_back(p);
      w.next_ray.push_back(Ray{x, dir, eps, 1e30f});
    }
    w.visible.resize(w.shadow.size());
    rays.occluded(w.shadow, w.visible);
    for (size_t k = 0; k < w.pending.size(); ++k)
      if (w.visible[k]) sum[w.pending[k].first] += glm::dvec3(w.pending[k].second);
    std::swap(w.paths, w.next);
    std::swap(w.ray, w.next_ray);
  }
}

}  // namespace

std::vector<float> path_trace(const Scene& scene, const RayScene& rays, std::span<const Light> lights, const Camera& camera,
                              int width, int height, const PathTraceOptions& options) {
  assert(width > 0 && height > 0);
  const Emitters emitters = find_emitters(scene);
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
    Wavefront w;
    for (uint32_t s0 = 0; s0 < options.spp; s0 += round_spp) {
      const uint32_t s1 = std::min(options.spp, s0 + round_spp);
      w.paths.clear();
      w.ray.clear();
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x)
          for (uint32_t s = s0; s < s1; ++s) {
            const uint32_t local = uint32_t((y - y0) * tile + (x - x0));
            Path p{glm::vec3(1.0f), local, 0, Rng(options.seed, (uint64_t(y) * width + x) * 65536ull + s), 0.0f};
            const float u = float(x) + p.rng.uniform(), v = float(y) + p.rng.uniform();
            w.ray.push_back(Ray{camera.eye, cam.dir(u, v), 0.0f, 1e30f});
            w.paths.push_back(p);
          }
      run_paths(scene, rays, lights, emitters, options, w, sum);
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

std::vector<glm::vec3> path_traced_irradiance(const Scene& scene, const RayScene& rays, std::span<const Light> lights,
                                              std::span<const glm::vec3> points, std::span<const glm::vec3> normals,
                                              const PathTraceOptions& options, bool with_lights) {
  assert(points.size() == normals.size());
  const Emitters emitters = find_emitters(scene);
  const float eps = rays.epsilon();
  std::vector<glm::vec3> out(points.size(), glm::vec3(0.0f));
  const uint32_t spp = std::max(1u, options.spp);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 16), [&](const tbb::blocked_range<size_t>& r) {
    std::vector<glm::dvec3> sum(r.size(), glm::dvec3(0.0));
    Wavefront w;
    std::vector<Ray> shadow;
    std::vector<glm::vec3> value;
    std::vector<uint32_t> slot;
    std::vector<uint8_t> visible;
    for (size_t i = r.begin(); i != r.end(); ++i) {
      const uint32_t local = uint32_t(i - r.begin());
      const glm::vec3 n = glm::normalize(normals[i]);
      glm::vec3 t, b;
      basis(n, t, b);
      // E = pi E[L] for cosine-weighted directions: each path starts with throughput pi / spp,
      // its directions stratified on a square grid of the disk (concentric map).
      const uint32_t side = uint32_t(std::ceil(std::sqrt(double(spp))));
      for (uint32_t s = 0; s < spp; ++s) {
        Path p{glm::vec3(float(M_PI) / float(spp)), local, 0, Rng(options.seed, uint64_t(i) * 65536ull + s), 0.0f};
        const float u = 2.0f * (float(s % side) + p.rng.uniform()) / float(side) - 1.0f;
        const float v = 2.0f * (float((s / side) % side) + p.rng.uniform()) / float(side) - 1.0f;
        float rad, phi;
        if (u == 0.0f && v == 0.0f) rad = 0.0f, phi = 0.0f;
        else if (std::abs(u) > std::abs(v)) rad = u, phi = 0.78539816f * (v / u);
        else rad = v, phi = 1.57079633f - 0.78539816f * (u / v);
        const float x = rad * std::cos(phi), y = rad * std::sin(phi), z = std::sqrt(std::max(0.0f, 1.0f - x * x - y * y));
        w.paths.push_back(p);
        w.ray.push_back(Ray{points[i], x * t + y * b + z * n, eps, 1e30f});
      }
      if (with_lights)
        for (const Light& l : lights) {
          Ray ray;
          const glm::vec3 e = light_irradiance(l, points[i], n, eps, &ray);
          if (e == glm::vec3(0.0f)) continue;
          shadow.push_back(ray), value.push_back(e), slot.push_back(local);
        }
    }
    run_paths(scene, rays, lights, emitters, options, w, sum);
    visible.resize(shadow.size());
    rays.occluded(shadow, visible);
    for (size_t k = 0; k < shadow.size(); ++k)
      if (visible[k]) sum[slot[k]] += glm::dvec3(value[k]);
    for (size_t i = r.begin(); i != r.end(); ++i) out[i] = glm::vec3(sum[i - r.begin()]);
  });
  return out;
}


// ---- the row (methods/table.hpp): the reference, paths traced per frame ----

namespace {

class PathTraceRun : public MethodRun {
 public:
  PathTraceRun(const MethodInputs& in, const MethodSettings& s, PathTraceOptions o, uint32_t bounces)
      : scene_(in.scene), rays_(in.rays), o_(o), bounces_(bounces) {
    o_.seed = s.seed;
    o_.progress = s.progress;
    o_.sky = s.frame.sky;
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    Frame f;
    auto t0 = std::chrono::steady_clock::now();
    f.image.width = width, f.image.height = height;
    f.image.rgb = path_trace(scene_, rays_, lights, camera, width, height, o_);
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    f.times = {{"path_trace", t}, {"frame", t}};
    return f;
  }
  std::vector<glm::vec3> irradiance_at(std::span<const Light> lights, std::span<const glm::vec3> points,
                                       std::span<const glm::vec3> normals) override {
    return path_traced_irradiance(scene_, rays_, lights, points, normals, o_, /*with_lights=*/true);
  }
  std::string summary() const override {
    return "path tracer, " + std::to_string(o_.spp) + " spp" + (bounces_ ? ", at most " + std::to_string(bounces_) + " bounces" : std::string()) +
           ", on the CPU";
  }

 private:
  const Scene& scene_;
  const RayScene& rays_;
  PathTraceOptions o_;
  uint32_t bounces_ = 0;
};

}  // namespace

Method pathtrace_method() {
  Method m;
  m.name = "pathtrace";
  m.precomputes = "nothing (the reference: paths traced per frame)";
  m.options = {{"spp", "N"}, {"pt-bounces", "K"}};
  m.help = {"(paths of at most K bounces: a reference for the one-bounce methods)"};
  m.render_command = true;
  m.reference = true;
  m.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    PathTraceOptions o;
    o.spp = uint32_t(p.integer("spp", o.spp, 1, 65536));
    // A path of K bounces has K + 1 vertices, the path tracer's limit of 64 (PathTraceOptions).
    const uint32_t bounces = uint32_t(p.integer("pt-bounces", 0, 1, 63));
    if (bounces) o.max_depth = bounces + 1;  // the camera's hit and K bounces
    return [s, o, bounces](const MethodInputs& in) { return std::make_unique<PathTraceRun>(in, s, o, bounces); };
  };
  // Error against time as the samples double, up to half the reference's (all of them against a
  // given reference); one frame each (a frame is seconds at the most samples).
  m.sweep = [](const SweepContext& c) {
    std::vector<SweepRun> runs;
    for (uint32_t spp = 1; spp <= (c.reference_given ? c.max_spp : c.max_spp / 2); spp *= 2)
      runs.push_back({"", "path tracer", "spp " + std::to_string(spp), "pathtrace-spp" + std::to_string(spp), {{"spp", std::to_string(spp)}}, false});
    return runs;
  };
  return m;
}

}  // namespace radiosity
