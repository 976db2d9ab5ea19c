// lpv.cpp - light propagation volumes' row (methods/table.hpp): the method's glue around the GL
// runtime's volume (gl/lpv.cpp: injection, propagation, the lookup; Kaplanyan and Dachsbacher,
// "Cascaded Light Propagation Volumes for Real-Time Indirect Illumination", I3D 2010).
#include "methods/table.hpp"
#include "stages/lights.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>

namespace radiosity {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Per frame: shadow maps and RSMs from the lights (the emitters as cosine lights among them),
// injection, propagation; the final image's lookup in the GL pass.
class LpvRun : public MethodRun {
 public:
  LpvRun(const MethodInputs& in, const MethodSettings& s, const gl::LpvOptions& o, uint32_t emitter_samples)
      : ctx_(*in.gl), rays_(in.rays), s_(s), o_(o) {
    emitters_ = emitter_lights(in.scene, emitter_samples, s.seed);
    auto t0 = Clock::now();
    rt_ = std::make_unique<gl::Runtime>(ctx_, in.scene);
    rt_->lpv_configure(o);
    setup_seconds.push_back({"lpv_setup", since(t0)});
    const glm::ivec3 d = rt_->lpv_dims();
    // Three grids (two for the steps, the accumulated one) of 3 x 4 floats per cell, and the
    // geometry volume's 4 floats per corner.
    bytes = {{"lpv", double(d.x) * d.y * d.z * 3 * 48 + double(d.x + 1) * (d.y + 1) * (d.z + 1) * 16}};
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    const std::vector<Light> lit = with_emitters(lights);
    Frame f;
    auto t0 = Clock::now();
    rt_->set_lights(lit);
    ctx_.api().Finish();
    const double t_shadows = since(t0);
    auto t1 = Clock::now();
    rt_->lpv_update();
    ctx_.api().Finish();
    const double t_lpv = since(t1);
    auto t2 = Clock::now();
    f.image = rt_->render(camera, width, height, {}, s_.frame.sky);
    const double t_image = since(t2);
    f.times = {{"shadow_maps", t_shadows}, {"lpv", t_lpv}, {"final_image", t_image}, {"frame", t_shadows + t_lpv + t_image}};
    return f;
  }
  // The direct light by shadow rays at the points (what the shadow maps approximate), the volume's
  // propagated light at them; the LPV bounces no sky: no answer under one.
  std::vector<glm::vec3> irradiance_at(std::span<const Light> lights, std::span<const glm::vec3> points,
                                       std::span<const glm::vec3> normals) override {
    if (s_.frame.sky != glm::vec3(0.0f)) return {};
    const std::vector<Light> lit = with_emitters(lights);
    rt_->set_lights(lit);
    rt_->lpv_update();
    std::vector<glm::vec3> e = rt_->lpv_irradiance(points, normals);
    const std::vector<glm::vec3> direct = direct_at_samples(points, normals, 1, rays_, lit);
    for (size_t i = 0; i < e.size(); ++i) e[i] += direct[i];
    return e;
  }
  std::string summary() const override {
    const glm::ivec3 d = rt_->lpv_dims();
    char b[200];
    std::snprintf(b, sizeof b, "LPV %dx%dx%d cells, %d iterations, %zu lights, on %s", d.x, d.y, d.z, o_.iterations, lights_,
                  ctx_.renderer().c_str());
    return b;
  }

 private:
  // The lights and the emitter samples (a double-sided emitter gives two per sample), which share
  // the runtime's kMaxLights shadow maps: the one check of the light count.
  std::vector<Light> with_emitters(std::span<const Light> lights) {
    std::vector<Light> lit(lights.begin(), lights.end());
    lit.insert(lit.end(), emitters_.begin(), emitters_.end());
    if (lit.size() > size_t(gl::Runtime::kMaxLights))
      throw Error("--method lpv: " + std::to_string(lit.size()) + " lights with the emitter samples, at most " +
                  std::to_string(gl::Runtime::kMaxLights) + " (lower --emitter-samples)");
    lights_ = lit.size();
    return lit;
  }

  gl::Context& ctx_;
  const RayScene& rays_;
  MethodSettings s_;
  gl::LpvOptions o_;
  std::vector<Light> emitters_;
  std::unique_ptr<gl::Runtime> rt_;
  size_t lights_ = 0;
};

}  // namespace

Method lpv_method() {
  Method m;
  m.name = "lpv";
  m.precomputes = "nothing but the geometry volume (light propagation volumes per frame)";
  m.options = {{"lpv-grid", "G"}, {"lpv-iterations", "N"}, {"lpv-rsm", "R"}, {"lpv-occlusion", "0|1"}, {"emitter-samples", "K"}};
  m.accepts = {"gl"};
  m.gl = true;
  m.baseline = true;
  m.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    gl::LpvOptions o;
    o.grid = int(p.integer("lpv-grid", uint64_t(o.grid), 2, 128));
    o.iterations = int(p.integer("lpv-iterations", uint64_t(o.iterations), 0, 1024));
    o.rsm_size = int(p.integer("lpv-rsm", uint64_t(o.rsm_size), 4, 512));
    o.occlusion = p.integer("lpv-occlusion", 1, 0, 1) == 1;
    const uint32_t samples = uint32_t(p.integer("emitter-samples", 16, 1, gl::Runtime::kMaxLights));
    return [s, o, samples](const MethodInputs& in) -> std::unique_ptr<MethodRun> {
      if (!in.gl) throw Error("--method lpv needs a GL context");
      return std::make_unique<LpvRun>(in, s, o, samples);
    };
  };
  // (grid, iterations, emitter samples): the cheapest first, then the default 16 samples.
  m.sweep = [](const SweepContext&) {
    struct Config {
      int grid, iterations;
      uint32_t samples;
    };
    std::vector<SweepRun> runs;
    for (const auto& [grid, iterations, samples] : std::vector<Config>{{8, 8, 4},    {8, 16, 4},   {16, 8, 16},  {16, 16, 16}, {16, 32, 16},
                                                                      {16, 64, 16}, {32, 16, 16}, {32, 32, 16}, {32, 64, 16}})
      runs.push_back({"", "LPV " + std::to_string(grid) + "^3" + (samples == 16 ? "" : " (" + std::to_string(samples) + " emitter samples)"),
                      "iterations " + std::to_string(iterations),
                      "lpv-" + std::to_string(grid) + "-it" + std::to_string(iterations) + "-e" + std::to_string(samples),
                      {{"lpv-grid", std::to_string(grid)}, {"lpv-iterations", std::to_string(iterations)}, {"emitter-samples", std::to_string(samples)}}});
    return runs;
  };
  // Cells 30 and 60 times a 2 mm wall (bench stability's rooms), light propagated twice across the grid.
  m.stress = [] {
    std::vector<SweepRun> runs;
    for (int grid : {16, 32})
      runs.push_back({"", "LPV " + std::to_string(grid) + "^3", std::to_string(2 * grid) + " iterations, 16 emitter samples", "",
                      {{"lpv-grid", std::to_string(grid)}, {"lpv-iterations", std::to_string(2 * grid)}}});
    return runs;
  };
  // Fig. 7: the fastest run and the most accurate.
  m.fig7 = [](std::span<const Outcome> all, std::span<const Outcome>) {
    std::vector<size_t> pick;
    size_t fast = all.size(), best = all.size();
    for (size_t k = 0; k < all.size(); ++k) {
      if (all[k].method != "lpv") continue;
      if (fast == all.size() || all[k].frame_seconds < all[fast].frame_seconds) fast = k;
      if (best == all.size() || all[k].error < all[best].error) best = k;
    }
    if (fast < all.size()) pick = {fast, best};
    return pick;
  };
  return m;
}

}  // namespace radiosity
