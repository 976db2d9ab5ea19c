// vpl.cpp - instant radiosity (Keller 1997), the per-frame baseline of `--method vpl`: light paths
// from the emitters and lights leave virtual point lights, which light the image through shadow rays.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <numeric>

#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "methods/table.hpp"
#include "stages/lights.hpp"
#include "methods/vpl.hpp"
#include <chrono>
#include <cstdio>

namespace radiosity {

namespace {

float brightest(glm::vec3 c) { return std::max({c.r, c.g, c.b}); }

// A light path's start: where, which way, and with what flux.
struct PathStart {
  glm::vec3 origin, dir, flux;
};

glm::vec3 cosine_direction(glm::vec3 n, Rng& rng) {
  glm::vec3 t, b;
  basis(n, t, b);
  const float r = std::sqrt(rng.uniform()), phi = 6.28318531f * rng.uniform();
  return r * std::cos(phi) * t + r * std::sin(phi) * b + std::sqrt(std::max(0.0f, 1.0f - r * r)) * n;
}

// Emitted power used to share the paths (brightest channel), and a start drawn from it with the
// flux of one of `count` paths.
float light_power(const Light& l, float diag) {
  const float i = brightest(l.intensity);
  switch (l.type) {
    case Light::Type::kPoint: return 4.0f * float(M_PI) * i;
    case Light::Type::kSpot: return 2.0f * float(M_PI) * (1.0f - std::cos(l.outer_cone)) * i;
    case Light::Type::kDirectional: return i * float(M_PI) * 0.25f * diag * diag;
    case Light::Type::kCosine: return float(M_PI) * i;
  }
  return 0.0f;
}

PathStart light_start(const Light& l, uint32_t count, const Bounds& bounds, Rng& rng) {
  const float diag = bounds.diagonal();
  const glm::vec3 axis = glm::length(l.direction) > 0.0f ? glm::normalize(l.direction) : glm::vec3(0, 0, -1);
  PathStart s{l.position, axis, glm::vec3(0.0f)};
  switch (l.type) {
    case Light::Type::kPoint: {  // uniform on the sphere
      const float z = 1.0f - 2.0f * rng.uniform(), phi = 6.28318531f * rng.uniform(), r = std::sqrt(std::max(0.0f, 1.0f - z * z));
      s.dir = {r * std::cos(phi), r * std::sin(phi), z};
      s.flux = l.intensity * (4.0f * float(M_PI) / float(count));
      break;
    }
    case Light::Type::kSpot: {  // uniform in the outer cone, weighted by the falloff
      const float co = std::cos(l.outer_cone), ci = std::cos(l.inner_cone);
      const float cd = 1.0f - rng.uniform() * (1.0f - co), phi = 6.28318531f * rng.uniform(), sd = std::sqrt(std::max(0.0f, 1.0f - cd * cd));
      glm::vec3 t, b;
      basis(axis, t, b);
      s.dir = sd * std::cos(phi) * t + sd * std::sin(phi) * b + cd * axis;
      float f = ci > co ? std::clamp((cd - co) / (ci - co), 0.0f, 1.0f) : 1.0f;
      f = f * f * (3.0f - 2.0f * f);
      s.flux = l.intensity * (f * 2.0f * float(M_PI) * (1.0f - co) / float(count));
      break;
    }
    case Light::Type::kDirectional: {  // a disk of radius diag / 2 across the bounds, upstream
      glm::vec3 t, b;
      basis(axis, t, b);
      const float r = 0.5f * diag * std::sqrt(rng.uniform()), phi = 6.28318531f * rng.uniform();
      s.origin = 0.5f * (bounds.lo + bounds.hi) - axis * diag + r * (std::cos(phi) * t + std::sin(phi) * b);
      s.flux = l.intensity * (float(M_PI) * 0.25f * diag * diag / float(count));
      break;
    }
    case Light::Type::kCosine:
      s.dir = cosine_direction(axis, rng);
      s.flux = l.intensity * (float(M_PI) / float(count));
      break;
  }
  return s;
}

}  // namespace

Vpls trace_vpls(const Scene& scene, const RayScene& rays, std::span<const Light> lights, const VplOptions& o) {
  Vpls v;
  const float diag = scene.bounds.diagonal();
  v.clamp = o.clamp < 0.0f ? 0.02f * diag : o.clamp;
  // Share the paths by power: the emitters as one source, then each light.
  double emitter_power = 0.0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    const Material& m = scene.materials[scene.triangle_material[t]];
    emitter_power += M_PI * double(scene.area(t)) * brightest(m.emission);  // one side (twins count themselves)
  }
  std::vector<double> power = {emitter_power};
  for (const Light& l : lights) power.push_back(light_power(l, diag));
  const double total = std::accumulate(power.begin(), power.end(), 0.0);
  std::vector<uint32_t> share(power.size(), 0);
  if (total > 0.0 && o.paths > 0) {
    uint32_t given = 0;
    for (size_t k = 0; k < power.size(); ++k) {
      if (power[k] <= 0.0) continue;
      share[k] = std::max<uint32_t>(1, uint32_t(std::floor(double(o.paths) * power[k] / total)));
      given += share[k];
    }
    // Hand out what rounding left to the most powerful source.
    const size_t top = size_t(std::max_element(power.begin(), power.end()) - power.begin());
    if (given < o.paths) share[top] += o.paths - given;
  }
  std::vector<PathStart> starts;
  // Emitter paths start at the emitter samples, which are also the direct light.
  const std::vector<Light> samples = emitter_lights(scene, share[0], o.seed);
  uint64_t stream = 0;
  for (const Light& l : samples) {
    Rng rng(o.seed, stream++);
    // A double-sided emitter's point gives two lights: each carries its face's flux.
    starts.push_back(light_start(l, 1, scene.bounds, rng));
  }
  v.direct = samples;
  for (size_t k = 0; k < lights.size(); ++k) {
    v.direct.push_back(lights[k]);
    for (uint32_t j = 0; j < share[k + 1]; ++j) {
      Rng rng(o.seed, stream++);
      starts.push_back(light_start(lights[k], share[k + 1], scene.bounds, rng));
    }
  }

  // Walk the paths one bounce at a time, all of them as one batch of rays per bounce.
  const float eps = rays.epsilon();
  struct Walk {
    glm::vec3 flux;
    Rng rng;
  };
  std::vector<Walk> walks;
  std::vector<Ray> ray;
  for (size_t k = 0; k < starts.size(); ++k) {
    walks.push_back({starts[k].flux, Rng(o.seed ^ 0x5bd1e995u, k)});
    ray.push_back(Ray{starts[k].origin, starts[k].dir, eps, 1e30f});
  }
  std::vector<Hit> hit;
  for (uint32_t bounce = 1; bounce <= o.max_bounces && !walks.empty(); ++bounce) {
    hit.resize(ray.size());
    rays.intersect(ray, hit);
    std::vector<Walk> next;
    std::vector<Ray> next_ray;
    for (size_t k = 0; k < walks.size(); ++k) {
      const Hit& h = hit[k];
      if (h.triangle == UINT32_MAX || !h.front) continue;  // left the scene, or a back face absorbs
      const glm::vec3 rho = scene.albedo_at(h.triangle, h.u, h.v);  // the texture at the hit
      const float survive = std::min(1.0f, brightest(rho));
      if (survive <= 0.0f) continue;
      const glm::vec3 n = glm::normalize(scene.cross(h.triangle));
      const glm::vec3 x = ray[k].origin + h.t * ray[k].dir;
      Walk w = walks[k];
      v.position.push_back(x);
      v.normal.push_back(n);
      v.flux.push_back(w.flux * rho);
      if (w.rng.uniform() >= survive) continue;  // Russian roulette by albedo
      w.flux *= rho / survive;
      next_ray.push_back(Ray{x, cosine_direction(n, w.rng), eps, 1e30f});
      next.push_back(w);
    }
    walks.swap(next);
    ray.swap(next_ray);
  }
  return v;
}

namespace {

// Irradiance at (p, n) from the direct lights and every VPL, each with a shadow ray; one per thread
// (it keeps its ray batch between calls).
class Gather {
 public:
  Gather(const Vpls& v, const RayScene& rays) : v_(v), rays_(rays), eps_(rays.epsilon()) {}
  // Cosines at the shading normal n; nothing from behind the geometric surface ng.
  glm::vec3 operator()(glm::vec3 p, glm::vec3 n, glm::vec3 ng) {
    shadow_.clear();
    value_.clear();
    for (const Light& l : v_.direct) {
      Ray r;
      const glm::vec3 e = surface_light(l, p, n, ng, eps_, &r);
      if (e == glm::vec3(0.0f)) continue;
      shadow_.push_back(r);
      value_.push_back(e);
    }
    const float c2 = v_.clamp * v_.clamp;
    for (size_t j = 0; j < v_.size(); ++j) {
      const glm::vec3 to = v_.position[j] - p;
      const float d2 = glm::dot(to, to);
      if (!(d2 > 0.0f)) continue;
      const glm::vec3 w = to / std::sqrt(d2);
      const float cr = glm::dot(n, w), cs = -glm::dot(v_.normal[j], w);
      if (cr <= 0.0f || cs <= 0.0f || glm::dot(ng, w) <= 0.0f) continue;
      shadow_.push_back(shadow_ray(p, v_.position[j], eps_));
      value_.push_back(v_.flux[j] * (cs * cr / (float(M_PI) * std::max(d2, c2))));
    }
    visible_.resize(shadow_.size());
    rays_.occluded(shadow_, visible_);
    glm::vec3 e(0.0f);
    for (size_t k = 0; k < shadow_.size(); ++k)
      if (visible_[k]) e += value_[k];
    return e;
  }

 private:
  const Vpls& v_;
  const RayScene& rays_;
  float eps_;
  std::vector<Ray> shadow_;
  std::vector<glm::vec3> value_;
  std::vector<uint8_t> visible_;
};

}  // namespace

std::vector<glm::vec3> vpl_irradiance(const Vpls& v, const RayScene& rays, std::span<const glm::vec3> points,
                                      std::span<const glm::vec3> normals) {
  assert(points.size() == normals.size());
  std::vector<glm::vec3> e(points.size(), glm::vec3(0.0f));
  tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 16), [&](const tbb::blocked_range<size_t>& r) {
    Gather gather(v, rays);
    for (size_t i = r.begin(); i != r.end(); ++i) e[i] = gather(points[i], glm::normalize(normals[i]), glm::normalize(normals[i]));
  });
  return e;
}

std::vector<float> render_vpl(const Scene& scene, const RayScene& rays, const Vpls& v, const Camera& camera, int width, int height,
                              const VplOptions& o) {
  assert(width > 0 && height > 0 && o.spp > 0);
  const float aspect = camera.aspect > 0.0f ? camera.aspect : float(width) / float(height);
  const PixelRays cam(camera.eye, camera.target, camera.up, camera.yfov, aspect, width, height);
  uint32_t strata = uint32_t(std::lround(std::sqrt(double(o.spp))));
  if (strata * strata != o.spp) strata = 1;
  std::vector<float> image(size_t(width) * height * 3, 0.0f);
  const int tile = 8;
  const int tiles_x = (width + tile - 1) / tile, tiles_y = (height + tile - 1) / tile;
  tbb::parallel_for(0, tiles_x * tiles_y, [&](int tile_index) {
    const int x0 = (tile_index % tiles_x) * tile, y0 = (tile_index / tiles_x) * tile;
    const int x1 = std::min(width, x0 + tile), y1 = std::min(height, y0 + tile);
    std::vector<Ray> primary;
    std::vector<Hit> hit;
    std::vector<size_t> pixel;
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x) {
        Rng rng(o.seed, uint64_t(y) * width + x);
        for (uint32_t s = 0; s < o.spp; ++s) {
          // Jittered on an m x m grid when spp = m^2 (stratified), else uniformly in the pixel.
          const float cu = float(s % strata), cv = float(s / strata % strata);
          const float u = float(x) + (cu + rng.uniform()) / float(strata), v = float(y) + (cv + rng.uniform()) / float(strata);
          primary.push_back(Ray{camera.eye, cam.dir(u, v), 0.0f, 1e30f});
          pixel.push_back(size_t(y) * width + x);
        }
      }
    hit.resize(primary.size());
    rays.intersect(primary, hit);
    Gather gather(v, rays);
    for (size_t k = 0; k < primary.size(); ++k) {
      const Hit& h = hit[k];
      glm::vec3 radiance = o.sky;  // where the camera sees no surface
      if (h.triangle != UINT32_MAX) {
        const Material& m = scene.materials[scene.triangle_material[h.triangle]];
        radiance = glm::vec3(0.0f);
        if (h.front) {  // a back face is black (a double-sided surface's back is its twin's front)
          radiance = m.emission;
          const glm::vec3 albedo = scene.albedo_at(h.triangle, h.u, h.v);
          if (glm::any(glm::greaterThan(albedo, glm::vec3(0.0f)))) {
            const glm::vec3 ng = glm::normalize(scene.cross(h.triangle));
            radiance += albedo * float(M_1_PI) *
                        gather(primary[k].origin + h.t * primary[k].dir, scene.shading_normal(h.triangle, h.u, h.v), ng);
          }
        }
      }
      for (int c = 0; c < 3; ++c) image[pixel[k] * 3 + c] += radiance[c] / float(o.spp);
    }
  });
  return image;
}


// ---- the row (methods/table.hpp): instant radiosity, the light paths traced per frame ----

namespace {

// Trace the light paths, then gather from every VPL per pixel (all on the CPU).
class VplRun : public MethodRun {
 public:
  VplRun(const MethodInputs& in, const VplOptions& o) : scene_(in.scene), rays_(in.rays), o_(o) {}
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    using Clock = std::chrono::steady_clock;
    auto since = [](Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); };
    Frame f;
    auto t0 = Clock::now();
    const Vpls v = trace_vpls(scene_, rays_, lights, o_);
    const double t_trace = since(t0);
    auto t1 = Clock::now();
    f.image.width = width, f.image.height = height;
    f.image.rgb = render_vpl(scene_, rays_, v, camera, width, height, o_);
    const double t_gather = since(t1);
    f.times = {{"trace_vpls", t_trace}, {"gather", t_gather}, {"frame", t_trace + t_gather}};
    direct_ = v.direct.size(), vpls_ = v.size(), clamp_ = v.clamp;
    bytes = {{"vpls", double(v.size() + v.direct.size()) * 36}};  // position, normal, flux
    return f;
  }
  // The VPLs light nothing with the sky: no answer under one.
  std::vector<glm::vec3> irradiance_at(std::span<const Light> lights, std::span<const glm::vec3> points,
                                       std::span<const glm::vec3> normals) override {
    if (o_.sky != glm::vec3(0.0f)) return {};
    const Vpls v = trace_vpls(scene_, rays_, lights, o_);
    direct_ = v.direct.size(), vpls_ = v.size(), clamp_ = v.clamp;
    return vpl_irradiance(v, rays_, points, normals);
  }
  std::string summary() const override {
    char b[160];
    std::snprintf(b, sizeof b, "instant radiosity: %zu direct lights, %zu VPLs (clamp %.3g), %u spp, on the CPU", direct_, vpls_, clamp_, o_.spp);
    return b;
  }

 private:
  const Scene& scene_;
  const RayScene& rays_;
  VplOptions o_;
  size_t direct_ = 0, vpls_ = 0;
  float clamp_ = 0.0f;
};

}  // namespace

Method vpl_method() {
  Method m;
  m.name = "vpl";
  m.precomputes = "nothing (instant radiosity: light paths traced per frame)";
  m.options = {{"vpls", "PATHS"}, {"vpl-clamp", "D"}, {"spp", "N"}};
  m.baseline = true;
  m.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    VplOptions o;
    o.paths = uint32_t(p.integer("vpls", o.paths, 1, 1u << 20));
    o.clamp = p.number("vpl-clamp", o.clamp);
    if (p.has("vpl-clamp") && !(o.clamp >= 0.0f)) throw Error("--vpl-clamp must be a distance >= 0 (0: no clamping)");
    o.spp = uint32_t(p.integer("spp", o.spp, 1, 65536));  // its own default: 4 stratified samples
    o.seed = s.seed;
    o.sky = s.frame.sky;
    return [o](const MethodInputs& in) { return std::make_unique<VplRun>(in, o); };
  };
  m.sweep = [](const SweepContext&) {
    std::vector<SweepRun> runs;
    for (uint32_t paths : {16u, 64u, 256u, 1024u})
      runs.push_back({"", "instant radiosity (VPL)", "paths " + std::to_string(paths), "vpl-" + std::to_string(paths), {{"vpls", std::to_string(paths)}}});
    return runs;
  };
  // Few and many paths, each clamped (the default) and not: where a VPL's spike shows.
  m.stress = [] {
    std::vector<SweepRun> runs;
    for (uint32_t paths : {256u, 1024u})
      for (bool clamp : {true, false}) {
        SweepRun r{"", "VPL", std::to_string(paths) + " paths, 4 spp" + (clamp ? ", clamped" : ", not clamped"), "", {{"vpls", std::to_string(paths)}, {"spp", "4"}}};
        if (!clamp) r.options["vpl-clamp"] = "0";
        runs.push_back(r);
      }
    return runs;
  };
  // Fig. 7: the run closest in time to the most accurate LPV (picked before it), as in the paper.
  m.fig7 = [](std::span<const Outcome> all, std::span<const Outcome> picked) {
    std::vector<size_t> best;
    if (picked.empty() || picked.back().method != "lpv") return best;
    const double t = picked.back().frame_seconds;
    for (size_t k = 0; k < all.size(); ++k)
      if (all[k].method == "vpl" &&
          (best.empty() || std::abs(std::log(all[k].frame_seconds / t)) < std::abs(std::log(all[best[0]].frame_seconds / t))))
        best = {k};
    return best;
  };
  return m;
}

}  // namespace radiosity
