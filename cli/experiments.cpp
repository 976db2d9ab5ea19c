// experiments.cpp - the experiments behind RESULTS.md that are not benchmarks of a stage: where
// methods fail (`radiosity bench stability`: albedo, the thin wall, patch counts) and the energy
// audit of the transfer to the pixels (`radiosity bench transfer`, against the path tracer), random
// views (`bench views`) and what the precompute buys on one view (`bench oneshot`).
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <unistd.h>
#include <immintrin.h>

#include <algorithm>
#include <atomic>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "cli/cli.hpp"
#include "stages/frame.hpp"
#include "gl/passes.hpp"
#include "stages/linalg.hpp"
#include "stages/progress.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "formats/files.hpp"
#include "stages/simplify.hpp"
#include "stages/lights.hpp"
#include "stages/receivers.hpp"
#include "methods/prt.hpp"
#include "methods/table.hpp"
#include "stages/transport.hpp"
#include "methods/metrics.hpp"

namespace radiosity::cli {

// The experiments reach the baselines through the method table (methods/table.hpp), as compare
// does: the reference row at a sample count, and each row's stress runs.

// The table's reference (the path tracer) with `spp` paths per pixel or audited point, a seed and a sky.
std::unique_ptr<MethodRun> reference_run(const Scene& scene, const RayScene& rays, uint32_t spp, uint64_t seed, glm::vec3 sky) {
  MethodSettings s;
  s.seed = seed;
  s.frame.sky = sky;
  for (const Method& m : methods())
    if (m.reference) return m.create(MethodInputs(scene, rays), s, Parameters({{"spp", std::to_string(spp)}}));
  throw Error("the method table has no reference method");
}

// Each row's stress runs (Method::stress) made on the scene in turn, each handed to `study` with
// its label and freed before the next (a 256^3 voxel grid is large).
void each_stress_run(const Scene& scene, const RayScene& rays, gl::Context* ctx, uint64_t seed, glm::vec3 sky,
                     const std::function<void(const std::string& label, MethodRun& run)>& study) {
  MethodSettings s;
  s.seed = seed;
  s.frame.sky = sky;
  for (const Method& m : methods()) {
    if (!m.stress || (m.gl && !ctx)) continue;
    for (const SweepRun& r : m.stress()) {
      const std::unique_ptr<MethodRun> run = m.create(MethodInputs(scene, rays, ctx), s, Parameters(r.options));
      study(r.series + ", " + r.param, *run);
    }
  }
}

// ---- radiosity bench stability: where methods fail ----

// Mean over patches (area-weighted) of one channel of B = E pi + rho H.
double mean_radiosity(const Patches& p, const std::vector<glm::vec3>& h, const std::function<bool(uint32_t)>& keep = nullptr) {
  double num = 0.0, den = 0.0;
  for (uint32_t i = 0; i < p.size(); ++i) {
    if (keep && !keep(i)) continue;
    num += p.area[i] * (M_PI * p.emission[i].g + p.albedo[i].g * h[i].g);
    den += p.area[i];
  }
  return den > 0.0 ? num / den : 0.0;
}

int cmd_bench_stability(const Args& args) {
  const uint64_t seed = args.integer("seed", 1, 0, UINT64_MAX);
  const uint32_t spp = uint32_t(args.integer("spp", 1024, 1, 65536));
  auto ctx = gl::create_context(gl::Backend::kOsmesa);

  // A scene solved at about `budget` patches: H = H1 + S H1 with the exact dense S and compressed.
  struct Solved {
    Patches p;
    std::unique_ptr<RayScene> rays;
    FormFactors f;
    Transport t;
    std::vector<glm::vec3> h1, dense, compressed;
  };
  auto solve = [&](const Scene& s, uint32_t budget, uint32_t rays_per_patch) {
    Solved r;
    PrecomputeSettings ps;
    ps.so.patch_budget = budget;
    ps.fo.seed = seed;
    ps.fo.rays_per_patch = rays_per_patch;
    r.rays = std::make_unique<RayScene>(s);
    PrecomputeHooks hooks;
    hooks.receivers = false;
    hooks.keep_form_factors = &r.f, hooks.keep_transport = &r.t;
    Precomputed d = precompute(s, *r.rays, ps, hooks);
    r.p = std::move(d.patches);
    r.h1 = std::move(d.emitter_irradiance);
    const uint32_t n = r.f.n;
    std::vector<glm::vec3> y(n);
    multiply_dense(r.t, r.h1, y);
    r.dense.resize(n);
    for (uint32_t i = 0; i < n; ++i) r.dense[i] = r.h1[i] + y[i];
    multiply(d.transport, r.h1, y);
    r.compressed.resize(n);
    for (uint32_t i = 0; i < n; ++i) r.compressed[i] = r.h1[i] + y[i];
    return r;
  };

  // A. High albedo in a closed box (furnace): K-bounce deficit against the exact solve, and the
  // exact and compressed solutions against B = E / (1 - rho).
  std::printf("A. closed unit box, uniform albedo rho, emitted radiance 1 (B = pi / (1 - rho)), 150 patches\n");
  for (float rho : {0.95f, 0.99f}) {
    Scene s;
    s.materials.push_back(Material{"m", glm::vec3(rho), glm::vec3(1.0f), false});
    add_box(s, glm::vec3(0.0f), glm::vec3(1.0f), 0, /*inward=*/true);
    finish_scene(s, "closed box");
    const Solved sol = solve(s, 150, 16384);
    const Patches& p = sol.p;
    const FormFactors& f = sol.f;
    const Transport& t = sol.t;
    const std::vector<glm::vec3>& h1 = sol.h1;
    const double exact = mean_radiosity(p, sol.dense), analytic = M_PI / (1.0 - rho);
    const double compressed = mean_radiosity(p, sol.compressed);
    std::printf("  rho %.2f: spectral radius %.5f; exact solve B/analytic %.5f, compressed %.5f\n", rho, t.spectral_radius[1],
                exact / analytic, compressed / analytic);
    for (uint32_t k : {1u, 4u, 16u, 64u, 256u}) {
      const std::vector<glm::vec3> hk = classic_bounces(f, p, h1, k);
      // K passes after the direct light hold emission and K + 1 reflections: B_K = B (1 - rho^(K+2)).
      std::printf("    classic %3u bounces: B/exact %.4f (deficit %.1f%%; analytic rho^(K+2) %.1f%%)\n", k, mean_radiosity(p, hk) / exact,
                  100.0 * (1.0 - mean_radiosity(p, hk) / exact), 100.0 * std::pow(rho, k + 2));
    }
  }

  // B. A wall much thinner than a voxel between a lit and a dark room: light leaking through.
  {
    Scene s;
    s.materials = {Material{"white", glm::vec3(0.75f), glm::vec3(0.0f), false}, Material{"lamp", glm::vec3(0.0f), glm::vec3(10.0f), false}};
    const float wall = 0.002f;
    add_box(s, {0, 0, 0}, {2, 1, 1}, 0, true);                              // the two rooms' shell
    add_box(s, {1.0f - wall / 2, 0, 0}, {1.0f + wall / 2, 1, 1}, 0, false);  // the 2 mm wall between them
    add_quad(s, {0.3f, 0.999f, 0.3f}, {0.3f, 0.999f, 0.7f}, {0.7f, 0.999f, 0.7f}, {0.7f, 0.999f, 0.3f}, 1);  // lamp in room A, facing down
    finish_scene(s, "thin wall");
    const Solved sol = solve(s, 1500, 0);
    const Patches& p = sol.p;
    const RayScene& rays = *sol.rays;
    const uint32_t n = sol.f.n;
    const std::vector<glm::vec3>& hd = sol.dense;
    const std::vector<glm::vec3>& hc = sol.compressed;
    auto room_a = [&](uint32_t i) { return p.center[i].x < 1.0f - wall && p.emission[i].g == 0.0f; };
    auto room_b = [&](uint32_t i) { return p.center[i].x > 1.0f + wall; };
    std::printf("B. two rooms 2 x 1 x 1 split by a %.0f mm wall, lamp in room A, %u patches (cell %.0f mm)\n", wall * 1e3, n, p.grid.cell * 1e3);
    std::printf("  radiosity in room B / room A: dense S %.2e, compressed %.2e (light leak)\n", mean_radiosity(p, hd, room_b) / mean_radiosity(p, hd, room_a),
                mean_radiosity(p, hc, room_b) / mean_radiosity(p, hc, room_a));
    // The per-frame baselines on the same scene (the table's stress runs, the lamp taken as each
    // takes an emitter), their irradiance just above the patch centres: a volume's cells are many
    // times thicker than the wall; shadow rays from virtual lights see it exactly.
    std::vector<glm::vec3> at(n);
    for (uint32_t i = 0; i < n; ++i) at[i] = p.center[i] + 1e-4f * p.normal[i];
    each_stress_run(s, rays, ctx.get(), seed, glm::vec3(0.0f), [&](const std::string& label, MethodRun& run) {
      const std::vector<glm::vec3> h = run.irradiance_at({}, at, p.normal);
      if (h.empty()) return;
      std::printf("  %s: radiosity B / A %.2e (%s)\n", label.c_str(), mean_radiosity(p, h, room_b) / mean_radiosity(p, h, room_a),
                  run.summary().c_str());
    });
  }

  // C and D: images against the path tracer at very few and very many patches, and with an
  // emitter touching a wall.
  const int w = 96, hgt = 96;
  Camera cam;
  cam.eye = {0, 1, 6.8f};
  cam.target = {0, 1, 0};
  cam.yfov = glm::radians(19.5f);
  auto image_study = [&](const Scene& scene, const std::vector<uint32_t>& budgets, const char* label) {
    const RayScene rays(scene);
    const std::vector<float> ref = reference_run(scene, rays, spp, seed, glm::vec3(0.0f))->render({}, cam, w, hgt).image.rgb;
    std::printf("%s (96 x 96, reference: path tracer %u spp)\n", label, spp);
    for (uint32_t budget : budgets) {
      PrecomputeSettings ps;
      ps.so.patch_budget = budget;
      ps.fo.seed = seed;
      Transport t;
      double pre = 0.0;  // simplify to the compressed S (the receivers apart)
      PrecomputeHooks hooks;
      hooks.keep_transport = &t;
      hooks.after = [&](const char* stage, double seconds) { pre += std::string(stage) == "receivers" ? 0.0 : seconds; };
      const Precomputed d = precompute(scene, rays, ps, hooks);
      const uint32_t n = uint32_t(d.patches.size());
      FrameRenderer fr(scene, d, ctx.get(), rays, FrameSettings{});
      const Frame fc = fr.render({}, cam, w, hgt, fr.compressed_cpu());
      const Frame fd = fr.render({}, cam, w, hgt, [&](std::span<const glm::vec3> x) {
        std::vector<glm::vec3> y(n);
        multiply_dense(t, x, y);
        return y;
      });
      float hmax = 0.0f;
      bool finite = true;
      for (uint32_t i = 0; i < n; ++i) {
        const glm::vec3 light = fc.direct[i] + fc.indirect[i];
        hmax = std::max(hmax, light.g);
        finite = finite && std::isfinite(light.r + light.g + light.b);
      }
      const ImageError e = image_error(fc.image.rgb, ref, w, hgt), ed = image_error(fd.image.rgb, ref, w, hgt);
      std::printf("  %5u patches: block error compressed %.4f, dense %.4f (full resolution %.4f); precompute %.2f s; max patch irradiance %.3g%s\n",
                  n, e.blocks, ed.blocks, e.full, pre, hmax, finite ? "" : " NON-FINITE");
    }
    return ref;
  };
  // The same images by the per-frame baselines: their errors, and where they overshoot most.
  // The worst 8 x 8 block: largest ratio of block means, image / reference (blocks the reference
  // lights at all), where a virtual light's spike or a volume's leak shows.
  auto worst_block = [&](const std::vector<float>& img, const std::vector<float>& ref) {
    double worst = 0.0;
    for (int by = 0; by + 8 <= hgt; by += 8)
      for (int bx = 0; bx + 8 <= w; bx += 8) {
        double a = 0.0, b = 0.0;
        for (int y = by; y < by + 8; ++y)
          for (int x = bx; x < bx + 8; ++x) a += img[(size_t(y) * w + x) * 3 + 1], b += ref[(size_t(y) * w + x) * 3 + 1];
        if (b > 64 * 1e-3) worst = std::max(worst, a / b);
      }
    return worst;
  };
  // The worst pixel: largest ratio image / reference over pixels the reference shows as lit
  // surfaces (0.01 < L < 1: not the emitters, which are brighter), where single spikes show.
  auto worst_pixel = [&](const std::vector<float>& img, const std::vector<float>& ref) {
    double worst = 0.0;
    for (size_t k = 1; k < ref.size(); k += 3)
      if (ref[k] > 0.01f && ref[k] < 1.0f) worst = std::max(worst, double(img[k]) / ref[k]);
    return worst;
  };
  auto baseline_study = [&](const Scene& scene, const std::vector<float>& ref) {
    const RayScene rays(scene);
    each_stress_run(scene, rays, ctx.get(), seed, glm::vec3(0.0f), [&](const std::string& label, MethodRun& run) {
      const std::vector<float> img = run.render({}, cam, w, hgt).image.rgb;
      const ImageError e = image_error(img, ref, w, hgt);
      std::printf("  %s: block error %.4f (full %.4f); worst block %.2fx the reference, worst pixel %.2fx\n", label.c_str(), e.blocks, e.full,
                  worst_block(img, ref), worst_pixel(img, ref));
    });
  };
  const Scene cornell = load_scene(RADIOSITY_SAMPLES_DIR "/CornellBox-Original.obj");
  const std::vector<float> cornell_ref = image_study(cornell, {30, 100, 300, 1000, 3000, 6000}, "C. CornellBox-Original at very few and very many patches");
  baseline_study(cornell, cornell_ref);
  {
    // The Cornell box with a second emitter flush on the back wall, touching the floor: the floor
    // patches next to its lower edge see it at grazing distance (the form factor's singularity).
    Scene s = cornell;
    const uint32_t lamp = uint32_t(s.materials.size());
    s.materials.push_back(Material{"wall lamp", glm::vec3(0.0f), glm::vec3(4.0f, 4.0f, 4.0f), false});
    const float z = -1.039f;  // 1 mm in front of the back wall
    add_quad(s, {0.3f, 0.0f, z}, {0.8f, 0.0f, z}, {0.8f, 0.4f, z}, {0.3f, 0.4f, z}, lamp);
    s.warnings.clear();
    finish_scene(s, "wall lamp");
    const std::vector<float> ref = image_study(s, {300, 1500, 4000}, "D. CornellBox-Original with an emitter touching the back wall and the floor");
    baseline_study(s, ref);
  }
  {
    // E. The LPV against a closed form: an 8 x 8 floor of albedo 0.5 under a directional light of
    // irradiance 1 (radiosity B = 0.5); irradiance at height h on the axis facing down, from the
    // square: E = B F, F = (2 / pi) (2 A / sqrt(1 + A^2)) atan(A / sqrt(1 + A^2)), A = 4 / h.
    Scene s;
    s.materials.push_back(Material{"floor", glm::vec3(0.5f), glm::vec3(0.0f), false});
    add_quad(s, {-4, 0, -4}, {-4, 0, 4}, {4, 0, 4}, {4, 0, -4}, 0);
    const float e = 1e-3f;  // a speck 8 above: the bounds, and so the grid, a cube
    add_quad(s, {-4, 8, -4}, {-4 + e, 8, -4}, {-4 + e, 8, -4 + e}, {-4, 8, -4 + e}, 0);
    finish_scene(s, "lit floor");
    gl::Runtime rt(*ctx, s);
    Light sun;
    sun.type = Light::Type::kDirectional;
    sun.direction = {0, -1, 0};
    std::vector<glm::vec3> pts, nrm;
    const float heights[4] = {0.5f, 1.0f, 2.0f, 4.0f};
    for (float h : heights) pts.push_back({0, h, 0}), nrm.push_back({0, -1, 0});
    rt.set_lights(std::span<const Light>(&sun, 1));
    std::printf("E. LPV on an 8 x 8 floor of radiosity 0.5 (directional light): irradiance above its centre / the closed form\n");
    for (int grid : {16, 32})
      for (int iterations : {grid, 2 * grid, 4 * grid}) {
        gl::LpvOptions lo;
        lo.grid = grid, lo.iterations = iterations, lo.rsm_size = 128;
        rt.lpv_configure(lo);
        rt.lpv_update();
        const std::vector<glm::vec3> got = rt.lpv_irradiance(pts, nrm);
        std::printf("  grid %d (cell %.2f), %3d iterations:", grid, rt.lpv_cell(), iterations);
        for (size_t k = 0; k < pts.size(); ++k) {
          const double a = 4.0 / heights[k], q = a / std::sqrt(1.0 + a * a);
          const double exact = 0.5 * (2.0 / M_PI) * 2.0 * q * std::atan(q);
          std::printf("  h %.1f: %.2f", heights[k], got[k].g / exact);
        }
        std::printf("\n");
      }
  }
  {
    // F. The thin wall under the sky (the distant-light methods): two rooms 2 x 1 x 1 split by a
    // 2 mm wall, room A open to a uniform sky of radiance 1 through its missing ceiling, room B
    // closed. PRT's transfer sees the wall exactly (its rays), so room B's light should be zero.
    Scene s;
    s.materials = {Material{"white", glm::vec3(0.75f), glm::vec3(0.0f), false}};
    const float wall = 0.002f;
    add_quad(s, {0, 0, 0}, {0, 0, 1}, {2, 0, 1}, {2, 0, 0}, 0);  // floor, facing up
    add_quad(s, {1, 1, 0}, {2, 1, 0}, {2, 1, 1}, {1, 1, 1}, 0);  // room B's ceiling, facing down
    add_quad(s, {0, 0, 0}, {0, 1, 0}, {0, 1, 1}, {0, 0, 1}, 0);  // x = 0, facing +x
    add_quad(s, {2, 0, 0}, {2, 0, 1}, {2, 1, 1}, {2, 1, 0}, 0);  // x = 2, facing -x
    add_quad(s, {0, 0, 0}, {2, 0, 0}, {2, 1, 0}, {0, 1, 0}, 0);  // z = 0, facing +z
    add_quad(s, {0, 0, 1}, {0, 1, 1}, {2, 1, 1}, {2, 0, 1}, 0);  // z = 1, facing -z
    add_box(s, {1.0f - wall / 2, 0, 0}, {1.0f + wall / 2, 1, 1}, 0, false);
    finish_scene(s, "thin wall under the sky");
    const RayScene rays(s);
    SimplifyOptions so;
    so.patch_budget = 1500;
    const Patches p = simplify(s, so);
    TransferOptions reused;  // PRT's passes below reuse the rows (gather_rays)
    reused.rays = kGatherRaysReused;
    const Receivers rc = make_receivers(s, p, rays, std::vector<glm::vec3>(p.size(), glm::vec3(0.0f)), std::vector<float>(p.size(), 0.0f), reused);
    std::printf("F. two rooms 2 x 1 x 1 split by a %.0f mm wall, room A open to a uniform sky (radiance 1), room B closed; %zu receivers\n",
                wall * 1e3, rc.size());
    {
      // The sky seen directly, no bounce (pi x each receiver's open share, its own gather rays):
      // what a method that bounces the lights' light but not the sky's, as the cone tracer, can reach.
      double a = 0.0, b = 0.0, wa = 0.0, wb = 0.0;
      for (size_t i = 0; i < rc.size(); ++i) {
        if (rc.center[i].x < 1.0f - wall) a += M_PI * rc.sky[i], wa += 1.0;
        if (rc.center[i].x > 1.0f + wall) b += M_PI * rc.sky[i], wb += 1.0;
      }
      std::printf("  the sky seen directly (ray traced, %u rays per receiver, no bounce): mean receiver irradiance room A %.4f, room B %.3g\n",
                  rc.rays, a / wa, b / wb);
    }
    for (uint32_t order : {3u, 4u}) {
      PrtOptions po;
      po.order = order;
      const std::vector<glm::vec3> e = prt_irradiance(prt_transfer(rc, rays, po), sh_light(order, glm::vec3(1.0f), {}));
      double a = 0.0, b = 0.0, wa = 0.0, wb = 0.0;
      for (size_t i = 0; i < rc.size(); ++i) {
        if (rc.center[i].x < 1.0f - wall) a += e[i].g, wa += 1.0;
        if (rc.center[i].x > 1.0f + wall) b += e[i].g, wb += 1.0;
      }
      std::printf("  PRT order %u (16 bounces): mean receiver irradiance room A %.4f, room B %.3g (B / A %.2e)\n", order, a / wa, b / wb,
                  (b / wb) / (a / wa));
    }
    // The baselines' stress runs under the same sky (those that light points under one): cones
    // see the sky where they leave the voxel grid unblocked (the sky's direct light only: the cone
    // tracer bounces the lights' light, not the sky's).
    each_stress_run(s, rays, ctx.get(), 1, glm::vec3(1.0f), [&](const std::string& label, MethodRun& run) {
      const std::vector<glm::vec3> e = run.irradiance_at({}, rc.center, rc.normal);
      if (e.empty()) return;
      double a = 0.0, b = 0.0, wa = 0.0, wb = 0.0;
      for (size_t i = 0; i < rc.size(); ++i) {
        if (rc.center[i].x < 1.0f - wall) a += e[i].g, wa += 1.0;
        if (rc.center[i].x > 1.0f + wall) b += e[i].g, wb += 1.0;
      }
      std::printf("  %s: mean receiver irradiance room A %.4f, room B %.3g (B / A %.2e)\n", label.c_str(), a / wa, b / wb, (b / wb) / (a / wa));
    });
  }
  return 0;
}

// ---- radiosity bench transfer: where the light goes, stage by stage, against the path tracer ----

namespace {

// Per channel, sum w a / sum w b over elements (area-weighted means' ratio).
glm::dvec3 weighted_ratio(std::span<const float> w, std::span<const glm::vec3> a, std::span<const glm::vec3> b) {
  glm::dvec3 na(0.0), nb(0.0);
  for (size_t i = 0; i < w.size(); ++i) na += double(w[i]) * glm::dvec3(a[i]), nb += double(w[i]) * glm::dvec3(b[i]);
  return {nb.x > 0 ? na.x / nb.x : 0.0, nb.y > 0 ? na.y / nb.y : 0.0, nb.z > 0 ? na.z / nb.z : 0.0};
}

// `count` of each element's m sample points, evenly spread over its strata (count <= m).
void first_samples(const std::vector<glm::vec3>& point, const std::vector<glm::vec3>& normal, uint32_t m, size_t n, uint32_t count,
                   std::vector<glm::vec3>& p, std::vector<glm::vec3>& nn) {
  p.clear(), nn.clear();
  for (size_t i = 0; i < n; ++i)
    for (uint32_t q = 0; q < count; ++q) p.push_back(point[i * m + q * m / count]), nn.push_back(normal[i * m + q * m / count]);
}

// The mean over each element's `count` consecutive values.
std::vector<glm::vec3> per_element(const std::vector<glm::vec3>& v, uint32_t count) {
  std::vector<glm::vec3> out(v.size() / count, glm::vec3(0.0f));
  for (size_t k = 0; k < v.size(); ++k) out[k / count] += v[k] / float(count);
  return out;
}

}  // namespace

int cmd_bench_transfer(int argc, char** argv) {
  std::vector<std::string> lights_args = take_lights(argc, argv);
  const Args args(argc, argv, {"light", "camera", "fov", "size", "sky", "counts", "spp", "image-spp", "seed", "gather-rays", "gather-subdivision", "gather-bounces",
                               "gather-cells", "maps"});
  // --maps DIR: per count and transfer, the pixels' irradiance as images (EXR, linear): the path
  // tracer's at each pixel's own point, the transferred light + direct, and the own receiver's
  // light + direct, to find where the two part (a ratio of two maps is the audit's per pixel).
  const std::string maps = args.has("maps") ? args.options.at("maps") : "";
  if (!maps.empty()) std::filesystem::create_directories(maps);
  if (args.positional.size() != 1) throw Error("bench transfer needs SCENE");
  RenderSettings r = render_settings(args, lights_args);
  if (!args.has("size")) r.width = 160, r.height = 90;
  const uint32_t spp = uint32_t(args.integer("spp", 64, 1, 65536));               // paths per audited point
  const uint32_t image_spp = uint32_t(args.integer("image-spp", 512, 1, 65536));  // the reference image
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  const Camera cam = choose_camera(scene, r, nullptr);  // the view from +z its figures were measured from
  const RayScene rays(scene);
  const int w = r.width, h = r.height;
  auto t0 = Clock::now();
  const std::vector<float> reference = reference_run(scene, rays, image_spp, r.seed + 1000, r.sky)->render(lights, cam, w, h).image.rgb;
  std::printf("scene %s, %zu light(s), sky %g %g %g, %dx%d; reference: path tracer %u spp (%.1f s); audited points: %u paths each\n",
              scene.source.c_str(), lights.size(), r.sky.r, r.sky.g, r.sky.b, w, h, image_spp, seconds_since(t0), spp);
  const std::unique_ptr<MethodRun> audit_reference = reference_run(scene, rays, spp, r.seed + 2000, r.sky);
  const std::vector<uint32_t> counts = patch_counts(args, {1000, 4000, 8000});
  for (uint32_t count : counts) {
    PrecomputeSettings ps = precompute_settings(args);
    ps.so.patch_budget = count;
    ps.so.progress = ps.fo.progress = ps.to.progress = ps.co.progress = ps.tr.progress = false;
    ps.fo.patch_transfer_too = true;  // the patch transfer below takes the same S
    FormFactors f;
    Transport t;
    PrecomputeHooks hooks;
    hooks.compress = false, hooks.receivers = false;  // the exact S; the receivers below, per transfer
    hooks.keep_form_factors = &f, hooks.keep_transport = &t;
    Precomputed d = precompute(scene, rays, ps, hooks);
    const Patches& p = d.patches;
    const uint32_t n = uint32_t(p.size()), m = p.sample_begin[1];
    // The frame on the patches, exact S (the compression's error is bench compression's subject).
    std::vector<glm::vec3> xl = lights.empty() ? std::vector<glm::vec3>(n, glm::vec3(0.0f)) : direct_from_lights(p, rays, lights);
    const std::vector<glm::vec3> fixed = fixed_irradiance(d, r.sky);
    std::vector<glm::vec3> x(n), y(n), total(n);
    for (uint32_t i = 0; i < n; ++i) x[i] = xl[i] + fixed[i];
    multiply_dense(t, x, y);
    for (uint32_t i = 0; i < n; ++i) total[i] = x[i] + y[i];
    std::printf("\n%u patches (cell %.3g):\n", n, p.grid.cell);
    // 1. The patches' irradiance H = x + S x against the path tracer at 4 of each patch's sample
    // points, and the share of the patch area that is buried.
    const uint32_t audit = std::min(4u, m);
    std::vector<glm::vec3> pts, nrm;
    first_samples(p.sample_point, p.sample_normal, m, n, audit, pts, nrm);
    const std::vector<glm::vec3> h_pt = per_element(audit_reference->irradiance_at(lights, pts, nrm), audit);
    const std::vector<uint8_t> buried = buried_points(rays, pts, nrm);
    double buried_area = 0.0, area = 0.0;
    std::vector<float> visible_area(n);
    for (uint32_t i = 0; i < n; ++i) {
      uint32_t b = 0;
      for (uint32_t q = 0; q < audit; ++q) b += buried[i * audit + q];
      buried_area += p.area[i] * b / double(audit);
      area += p.area[i];
      visible_area[i] = p.area[i] * float(audit - b) / float(audit);
    }
    const glm::dvec3 patch_ratio = weighted_ratio(p.area, total, h_pt);
    std::printf("  patches   H (x + S x) / path tracer at their sample points (area-weighted): %.3f %.3f %.3f; buried: %.1f%% of the area\n",
                patch_ratio.x, patch_ratio.y, patch_ratio.z, 100.0 * buried_area / area);
    for (TransferKind kind : {TransferKind::kPatches, TransferKind::kGather}) {
      TransferOptions to = ps.tr;
      to.kind = kind;
      // The rows serve 1 to 3 bounces below: the reused rows' count, unless asked (gather_rays).
      if (to.rays == 0) to.rays = kGatherRaysReused;
      auto tr0 = Clock::now();
      d.receivers = make_receivers(scene, p, rays, d.emitter_irradiance, d.sky_visibility, to);
      const double t_receivers = seconds_since(tr0);
      Receivers& rc = d.receivers;
      const uint32_t nr = uint32_t(rc.size());
      const std::vector<glm::vec3> rdirect = kind == TransferKind::kGather && !lights.empty()
                                                 ? direct_at_samples(rc.sample_point, rc.sample_normal, rc.samples, rays, lights)
                                                 : std::vector<glm::vec3>(nr, glm::vec3(0.0f));
      // 2. Receivers: the path tracer at 4 of their sample points (and the lights' direct light there).
      std::vector<glm::vec3> rp, rn;
      const uint32_t ra = std::min(4u, rc.samples);
      first_samples(rc.sample_point, rc.sample_normal, rc.samples, nr, ra, rp, rn);
      const std::vector<glm::vec3> direct_r = lights.empty() ? std::vector<glm::vec3>(nr, glm::vec3(0.0f))
                                                             : direct_at_samples(rp, rn, ra, rays, lights);
      const std::vector<glm::vec3> e_pt = per_element(audit_reference->irradiance_at(lights, rp, rn), ra);
      // 3. Pixels (one ray through each pixel's centre): their own points, receivers and transfer.
      const float aspect = cam.aspect > 0.0f ? cam.aspect : float(w) / float(h);
      const PixelRays pr(cam.eye, cam.target, cam.up, cam.yfov, aspect, w, h);
      std::vector<Ray> primary;
      for (int yy = 0; yy < h; ++yy)
        for (int xx = 0; xx < w; ++xx) primary.push_back(Ray{cam.eye, pr.dir(float(xx) + 0.5f, float(yy) + 0.5f), 0.0f, 1e30f});
      std::vector<Hit> hits(primary.size());
      rays.intersect(primary, hits, true);
      struct PixelPoint {
        uint32_t own;
        LookupWeights transfer;
      };
      std::vector<PixelPoint> px;
      std::vector<glm::vec3> px_point, px_normal;
      std::vector<uint32_t> px_pixel;  // each audited point's pixel
      size_t surface = 0, none = 0;
      for (size_t k = 0; k < hits.size(); ++k) {
        const Hit& hh = hits[k];
        if (hh.triangle == UINT32_MAX || !hh.front) continue;
        ++surface;
        const glm::vec3 a = scene.vertex(hh.triangle, 0);
        const glm::vec3 q = a + hh.u * (scene.vertex(hh.triangle, 1) - a) + hh.v * (scene.vertex(hh.triangle, 2) - a);
        const uint32_t o = rc.pieces.at(rc.grid, hh.triangle, q);
        const LookupWeights tw = transfer_at(rc, hh.triangle, q, scene.cross(hh.triangle));
        if (o == UINT32_MAX || tw.count == 0) {
          ++none;
          continue;
        }
        px.push_back({o, tw});
        px_point.push_back(q), px_normal.push_back(glm::normalize(scene.cross(hh.triangle)));
        px_pixel.push_back(uint32_t(k));
      }
      const std::vector<glm::vec3> px_direct = lights.empty() ? std::vector<glm::vec3>(px_point.size(), glm::vec3(0.0f))
                                                              : direct_at_samples(px_point, px_normal, 1, rays, lights);
      const std::vector<glm::vec3> px_pt = audit_reference->irradiance_at(lights, px_point, px_normal);
      const std::vector<uint32_t> variants = kind == TransferKind::kGather ? std::vector<uint32_t>{1, 2, 3} : std::vector<uint32_t>{1};
      for (uint32_t bounces : variants) {
        rc.bounces = bounces;
        const std::vector<glm::vec3> e = receiver_light(rc, rdirect, y, r.sky);
        std::vector<glm::vec3> e_all(nr);
        for (uint32_t i = 0; i < nr; ++i) e_all[i] = e[i] + direct_r[i];
        std::vector<float> unit(nr, 1.0f);
        const glm::dvec3 receiver_ratio = weighted_ratio(unit, e_all, e_pt);
        glm::dvec3 transferred(0.0), own(0.0);
        std::vector<glm::vec3> px_rad(px.size());
        for (size_t k = 0; k < px.size(); ++k) {
          own += glm::dvec3(e[px[k].own]);
          glm::vec3 here(0.0f);
          for (uint32_t j = 0; j < px[k].transfer.count; ++j) here += px[k].transfer.weight[j] * e[px[k].transfer.receiver[j]];
          transferred += glm::dvec3(here);
          px_rad[k] = here + px_direct[k];
        }
        std::vector<float> ones(px.size(), 1.0f);
        const glm::dvec3 pixel_ratio = weighted_ratio(ones, px_rad, px_pt);
        if (!maps.empty()) {
          std::vector<float> pt(size_t(w) * h * 3, 0.0f), tr(pt.size(), 0.0f), ow(pt.size(), 0.0f);
          for (size_t k = 0; k < px.size(); ++k)
            for (int ch = 0; ch < 3; ++ch) {
              const size_t at = size_t(px_pixel[k]) * 3 + ch;
              pt[at] = px_pt[k][ch], tr[at] = px_rad[k][ch], ow[at] = e[px[k].own][ch] + px_direct[k][ch];
            }
          const std::string stem = maps + "/n" + std::to_string(n) + "-" + (kind == TransferKind::kGather ? "gather" + std::to_string(bounces) : "patches");
          if (bounces == variants.back()) write_image(maps + "/n" + std::to_string(n) + "-pathtraced.exr", w, h, pt, 0.0f);
          write_image(stem + "-transferred.exr", w, h, tr, 0.0f);
          write_image(stem + "-own.exr", w, h, ow, 0.0f);
        }
        // 4. The image against the reference.
        FrameSettings fs;
        fs.sky = r.sky;
        fs.direct = fs.image = FrameSettings::Where::kCpu;
        FrameRenderer fr(scene, d, nullptr, rays, fs);
        const Frame frame = fr.render(lights, cam, w, h, [&](std::span<const glm::vec3>) { return y; });
        const ImageError ie = image_error(frame.image.rgb, reference, w, h);
        double mi[3] = {0, 0, 0}, mr[3] = {0, 0, 0};
        for (size_t k = 0; k < reference.size(); ++k) mi[k % 3] += frame.image.rgb[k], mr[k % 3] += reference[k];
        const std::string name = kind == TransferKind::kGather ? "gather/" + std::to_string(bounces) : "patches";
        std::printf("  %-9s %6u receivers (%.2f s, %.1f MB, buried parts left out: %.1f%% of the area): light / path tracer at their points %.3f %.3f %.3f\n",
                    name.c_str(), nr, t_receivers, double(rc.bytes()) * 1e-6, 100.0 * rc.buried, receiver_ratio.x, receiver_ratio.y, receiver_ratio.z);
        std::printf("            pixels: irradiance / path tracer at their points %.3f %.3f %.3f, transferred / own receiver's %.3f %.3f %.3f,"
                    " no receiver %.2f%%\n",
                    pixel_ratio.x, pixel_ratio.y, pixel_ratio.z, own.x > 0 ? transferred.x / own.x : 0.0, own.y > 0 ? transferred.y / own.y : 0.0,
                    own.z > 0 ? transferred.z / own.z : 0.0, surface ? 100.0 * double(none) / double(surface) : 0.0);
        std::printf("            image mean / reference %.3f %.3f %.3f, block error %.2f%% (full %.2f%%)\n", mr[0] > 0 ? mi[0] / mr[0] : 0.0,
                    mr[1] > 0 ? mi[1] / mr[1] : 0.0, mr[2] > 0 ? mi[2] / mr[2] : 0.0, 100.0 * ie.blocks, 100.0 * ie.full);
        std::fflush(stdout);
      }
    }
    (void)visible_area;
  }
  return 0;
}

// ---- radiosity bench views: the image from views nobody tuned for ----

namespace {

// A camera where a visitor would stand: a point drawn uniformly in the bounds (shrunk by 5% on each
// side) drops onto the floor below it (the first surface down must face up, within 45 degrees),
// and the eye stands 3-5% of the scene's diagonal above it (1.2-2 m in Sponza), on any floor, the
// upper galleries too; `height` keeps only floors in the lowest share of the bounds. Yaw uniform,
// pitch uniform in [pitch_lo, pitch_hi] (radians). Kept only in open space that sees the scene
// and that light reaches (below). cam.yfov and cam.aspect are the view's. Deterministic per seed
// and index.
bool random_view(const Scene& scene, const RayScene& rays, std::span<const Light> lights, glm::vec3 sky, uint64_t seed, uint32_t index,
                 float pitch_lo, float pitch_hi, float height, Camera& cam) {
  Rng rng(seed, index);
  const Bounds& b = scene.bounds;
  const float diag = b.diagonal();
  const glm::vec3 lo = b.lo + 0.05f * b.extent(), hi = b.hi - 0.05f * b.extent();
  for (int attempt = 0; attempt < 10000; ++attempt) {
    const glm::vec3 drop = lo + glm::vec3(rng.uniform(), rng.uniform(), rng.uniform()) * (hi - lo);
    const float above = (0.03f + 0.02f * rng.uniform()) * diag;
    const float yaw = 6.28318531f * rng.uniform(), pitch = pitch_lo + (pitch_hi - pitch_lo) * rng.uniform();
    std::vector<Ray> down{Ray{drop, glm::vec3(0.0f, -1.0f, 0.0f), 0.0f, 1e30f}};
    std::vector<Hit> floor(1);
    rays.intersect(down, floor);
    if (floor[0].triangle == UINT32_MAX || !floor[0].front) continue;
    if (glm::normalize(scene.cross(floor[0].triangle)).y < 0.7071f) continue;
    const glm::vec3 eye = drop - glm::vec3(0.0f, floor[0].t - above, 0.0f);
    if (eye.y - above > b.lo.y + height * b.extent().y) continue;
    const glm::vec3 dir(std::cos(pitch) * std::cos(yaw), std::sin(pitch), std::cos(pitch) * std::sin(yaw));
    // Open space: none of 26 rays around the eye meets the back of a surface or a surface within
    // 1% of the diagonal (inside masonry, or squeezed under a ledge).
    std::vector<Ray> r;
    for (const glm::vec3& d : cube_directions()) r.push_back(Ray{eye, d, 0.0f, 1e30f});
    // And the view itself: an 8 x 6 grid of its rays sees no back face and nothing nearer than 2% of
    // the diagonal (a camera against a wall shows one texel), and at least half of them hit the scene.
    Camera c;
    c.eye = eye, c.target = eye + dir, c.up = glm::vec3(0.0f, 1.0f, 0.0f), c.yfov = cam.yfov, c.aspect = cam.aspect;
    const PixelRays view(c.eye, c.target, c.up, c.yfov, c.aspect, 8, 6);
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 8; ++i) r.push_back(Ray{eye, view.dir(float(i) + 0.5f, float(j) + 0.5f), 0.0f, 1e30f});
    std::vector<Hit> h(r.size());
    rays.intersect(r, h);
    bool open = true;
    int hits = 0;
    for (size_t k = 0; k < h.size(); ++k) {
      if (h[k].triangle == UINT32_MAX) continue;
      if (!h[k].front || h[k].t < (k < 26 ? 0.01f : 0.02f) * diag) open = false;
      hits += k >= 26;
    }
    if (!open || hits < 24) continue;
    // And light reaches what it sees: a quick path-traced image (16 x 12, 4 paths a pixel) finds
    // light for at least half of its pixels. Inside enclosed geometry whose faces point inwards
    // (Sponza's corners below the floors: the tests above pass it) no path finds a light, and
    // such a view's reference is black. NOTE: stricter than "light reaches it" where the only light
    // is bounced sunlight: under the sun alone, 4 paths a pixel in Sponza's upper galleries find
    // the sun for fewer than half the pixels and the eye is refused; with the sky it passes
    // (RESULTS.md, "Random views, the fix").
    const std::vector<float> img =
        reference_run(scene, rays, 4, seed * 1000003u + index * 10007u + uint64_t(attempt), sky)->render(lights, c, 16, 12).image.rgb;
    int lit = 0;
    for (size_t k = 0; k < img.size(); k += 3) lit += img[k] + img[k + 1] + img[k + 2] > 0.0f;
    if (2 * lit < 16 * 12) continue;
    cam = c;
    return true;
  }
  return false;
}

}  // namespace

int cmd_bench_views(int argc, char** argv) {
  std::vector<std::string> lights_args = take_lights(argc, argv);
  std::vector<std::string> allowed = kPrecomputeOptions;
  allowed.insert(allowed.end(), {"light", "fov", "size", "sky", "spp", "view-seed", "views", "pitch", "height", "out", "cameras", "noise", "pixel-gather", "gather-spacing", "gather-radius", "gather-window", "gather-emitters", "gather-near", "radz", "refs"});
  const Args args(argc, argv, allowed, {"noise"});
  if (args.positional.size() != 1) throw Error("bench views needs SCENE");
  RenderSettings r = render_settings(args, lights_args);
  if (!args.has("size")) r.width = 192, r.height = 144;
  const float yfov = args.has("fov") ? r.camera.yfov : glm::radians(60.0f);
  const uint32_t views = uint32_t(args.integer("views", 10, 0, 1000));
  const uint32_t spp = uint32_t(args.integer("spp", 1024, 1, 1 << 20));
  const uint64_t view_seed = args.integer("view-seed", 1, 0, UINT64_MAX);
  // --noise: a second reference from other seeds; the reference is the two's mean, and the noise
  // column its own block error against the converged image (half the one between the two).
  const bool noise = args.has("noise");
  float pitch_lo = -0.2f, pitch_hi = 0.6f;
  if (args.has("pitch")) {
    const std::vector<float> p = numbers(args.options.at("pitch"), 2, "--pitch");
    pitch_lo = p[0], pitch_hi = p[1];
    if (!(pitch_lo <= pitch_hi) || std::abs(pitch_lo) > 1.5f || std::abs(pitch_hi) > 1.5f) throw Error("--pitch needs -1.5 <= LO <= HI <= 1.5 (radians)");
  }
  const float height = args.has("height") ? numbers(args.options.at("height"), 1, "--height")[0] : 1.0f;
  if (!(height > 0.0f && height <= 1.0f)) throw Error("--height must be in (0, 1]: the share of the bounds, from the bottom, whose floors the eye may stand on");
  // --cameras EX,EY,EZ,TX,TY,TZ;...: named views after the random ones (c0, c1, ...), up +y.
  std::vector<Camera> named;
  if (args.has("cameras")) {
    const std::string text = args.options.at("cameras");
    for (size_t at = 0; at <= text.size();) {
      const size_t semi = text.find(';', at);
      const std::vector<float> c = numbers(text.substr(at, semi == std::string::npos ? std::string::npos : semi - at), 6, "--cameras");
      Camera cam;
      cam.eye = {c[0], c[1], c[2]}, cam.target = {c[3], c[4], c[5]}, cam.up = {0.0f, 1.0f, 0.0f};
      if (!(glm::length(cam.target - cam.eye) > 0.0f)) throw Error("--cameras: a camera's target is its eye");
      named.push_back(cam);
      if (semi == std::string::npos) break;
      at = semi + 1;
    }
  }
  if (views + named.size() == 0) throw Error("bench views: no views (--views 0 and no --cameras)");
  const std::string out = args.has("out") ? args.options.at("out") : "";
  if (!out.empty()) std::filesystem::create_directories(out);
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  const RayScene rays(scene);
  // The default precompute (or the one the options ask for), once; every view a frame of it.
  PrecomputeSettings ps = precompute_settings(args);
  ps.so.progress = ps.fo.progress = ps.to.progress = ps.co.progress = ps.tr.progress = false;
  double pre = 0.0;
  PrecomputeHooks hooks;
  hooks.after = [&](const char*, double seconds) { pre += seconds; };
  // --radz FILE: the precompute read from FILE when it exists, else made and written there (a
  // second run of the views, another frame setting, skips the precompute).
  const std::string radz = args.has("radz") ? args.options.at("radz") : "";
  const bool reuse = !radz.empty() && std::filesystem::exists(radz);
  const Precomputed d = reuse ? read_radz(radz) : precompute(scene, rays, ps, hooks);
  if (!radz.empty() && !reuse) write_radz(radz, d);
  FrameSettings fs = r.frame;
  fs.direct = fs.image = FrameSettings::Where::kCpu;
  if (args.has("gather-radius")) fs.pixel_gather_radius = numbers(args.options.at("gather-radius"), 1, "--gather-radius")[0];
  fs.pixel_gather_window = uint32_t(args.integer("gather-window", fs.pixel_gather_window, 1, 64));
  fs.pixel_gather_emitter_rays = uint32_t(args.integer("gather-emitters", fs.pixel_gather_emitter_rays, 0, 4096));
  FrameRenderer fr(scene, d, nullptr, rays, fs);
  if (fs.pixel_gather) std::printf("the first bounce gathered per pixel: %u rays from every %u-th pixel along each axis\n", fs.pixel_gather, fs.pixel_gather_spacing);
  if (fs.pixel_gather) std::printf("the lights' direct light at the gather rays' hits, with shadow rays; the emitters' at the pixels, %u rays\n", fs.pixel_gather_emitter_rays);
  if (fs.pixel_gather) std::printf("interpolated within %g of the harmonic mean distance, at most %u anchors away\n", fs.pixel_gather_radius, fs.pixel_gather_window);
  std::printf("scene %s: %zu patches, %zu receivers, precompute %.1f s; %u random views (seed %llu, pitch %.2f..%.2f, fov %g, %dx%d) and %zu named, "
              "reference: path tracer %u spp\n",
              scene.source.c_str(), d.patches.size(), d.receivers.size(), pre, views, (unsigned long long)view_seed, pitch_lo, pitch_hi,
              glm::degrees(yfov), r.width, r.height, named.size(), spp);
  std::printf("view  eye                      target                   blocks    full     mean R/G/B (of the path tracer's)   reference mean   frame ms%s\n",
              noise ? "   reference noise" : "");
  struct Row {
    std::string name;
    double blocks = 0.0, reference = 0.0, image = 0.0;
    glm::dvec3 mean{0.0};
  };
  std::vector<Row> rows;
  for (uint32_t v = 0; v < views + named.size(); ++v) {
    Camera cam;
    cam.yfov = yfov, cam.aspect = float(r.width) / float(r.height);
    if (v < views) {
      if (!random_view(scene, rays, lights, r.sky, view_seed, v, pitch_lo, pitch_hi, height, cam))
        throw Error("bench views: no open place that light reaches found for a camera");
    } else {
      const Camera& c = named[v - views];
      cam.eye = c.eye, cam.target = c.target, cam.up = c.up;
    }
    const auto t0 = Clock::now();
    const Frame f = fr.render(lights, cam, r.width, r.height, fr.compressed_cpu());
    const double frame_ms = 1e3 * seconds_since(t0);
    // The references: the table's reference row (the path tracer) at `spp` and a seed per view.
    struct RefOptions {
      uint32_t spp;
      uint64_t seed;
    };
    const RefOptions po{spp, view_seed * 7919 + v};
    // --refs DIR: each reference kept as raw floats under a key of everything it depends on (the
    // scene's path, the lights, the sky, the camera, the size, the count and the seed), so a rerun
    // with other frame settings renders only our frames.
    auto render_reference = [&](const RefOptions& o) {
      return reference_run(scene, rays, o.spp, o.seed, r.sky)->render(lights, cam, r.width, r.height).image.rgb;
    };
    auto reference = [&](const RefOptions& o) {
      if (!args.has("refs")) return render_reference(o);
      uint64_t key = 0xcbf29ce484222325ull;
      auto add = [&](const void* p, size_t bytes) {
        for (size_t k = 0; k < bytes; ++k) key = (key ^ static_cast<const uint8_t*>(p)[k]) * 0x100000001b3ull;
      };
      add(scene.source.data(), scene.source.size());
      for (const std::string& l : lights_args) add(l.data(), l.size());
      add(&r.sky, sizeof r.sky), add(&cam.eye, sizeof cam.eye), add(&cam.target, sizeof cam.target), add(&cam.yfov, sizeof cam.yfov);
      add(&r.width, sizeof r.width), add(&r.height, sizeof r.height), add(&o.spp, sizeof o.spp), add(&o.seed, sizeof o.seed);
      char name[32];
      std::snprintf(name, sizeof name, "/ref-%016llx.f32", (unsigned long long)key);
      const std::string path = args.options.at("refs") + name;
      std::vector<float> img(size_t(r.width) * r.height * 3);
      std::ifstream in(path, std::ios::binary);
      if (in.read(reinterpret_cast<char*>(img.data()), std::streamsize(img.size() * sizeof(float)))) return img;
      img = render_reference(o);
      std::filesystem::create_directories(args.options.at("refs"));
      std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(img.data()), std::streamsize(img.size() * sizeof(float)));
      return img;
    };
    std::vector<float> ref = reference(po);
    std::string noise_text;
    if (noise) {
      // Two references from different seeds; the view's reference is their mean, whose own error
      // against the converged image is the block error between them over 2 (each has the variance
      // s^2 of one, their difference 2 s^2, their mean s^2 / 2).
      RefOptions p2 = po;
      p2.seed = po.seed + 0x9e3779b9ull;
      const std::vector<float> ref2 = reference(p2);
      char buf[64];
      std::snprintf(buf, sizeof buf, "   %6.2f%%", 50.0 * image_error(ref2, ref, r.width, r.height).blocks);
      noise_text = buf;
      for (size_t k = 0; k < ref.size(); ++k) ref[k] = 0.5f * (ref[k] + ref2[k]);
    }
    const ImageError e = image_error(f.image.rgb, ref, r.width, r.height);
    glm::dvec3 sum_img(0.0), sum_ref(0.0);
    for (size_t k = 0; k < ref.size(); k += 3)
      sum_img += glm::dvec3(f.image.rgb[k], f.image.rgb[k + 1], f.image.rgb[k + 2]), sum_ref += glm::dvec3(ref[k], ref[k + 1], ref[k + 2]);
    Row row;
    row.name = v < views ? std::to_string(v) : "c" + std::to_string(v - views);
    row.reference = (sum_ref.r + sum_ref.g + sum_ref.b) / double(ref.size());
    row.image = (sum_img.r + sum_img.g + sum_img.b) / double(ref.size());
    row.blocks = e.blocks;
    row.mean = glm::dvec3(sum_ref.r > 0 ? sum_img.r / sum_ref.r : 0.0, sum_ref.g > 0 ? sum_img.g / sum_ref.g : 0.0,
                          sum_ref.b > 0 ? sum_img.b / sum_ref.b : 0.0);
    std::printf("%4s  %6.2f,%6.2f,%6.2f      %6.2f,%6.2f,%6.2f      %6.2f%%  %6.2f%%   %.3f / %.3f / %.3f   %10.3g   %8.1f%s\n", row.name.c_str(),
                cam.eye.x, cam.eye.y, cam.eye.z, cam.target.x, cam.target.y, cam.target.z, 100.0 * e.blocks, 100.0 * e.full, row.mean.r,
                row.mean.g, row.mean.b, row.reference, frame_ms, noise_text.c_str());
    std::fflush(stdout);
    rows.push_back(row);
    if (!out.empty()) {
      write_image(out + "/view" + row.name + "-radiosity.exr", r.width, r.height, f.image.rgb, 0.0f);
      write_image(out + "/view" + row.name + "-reference.exr", r.width, r.height, ref, 0.0f);
    }
  }
  // A view whose reference is near black (its mean under 1% of the median view's: no light reaches
  // what it sees, or almost none) has no relative error worth taking; what our image holds there is
  // reported in absolute terms, against a lit view's level.
  std::vector<double> level;
  for (const Row& row : rows) level.push_back(row.reference);
  std::sort(level.begin(), level.end());
  const double typical = level[level.size() / 2];
  std::vector<double> blocks;
  glm::dvec3 lo(INFINITY), hi(-INFINITY);
  size_t within = 0;
  for (const Row& row : rows) {
    if (!(row.reference > 0.01 * typical)) {
      std::printf("view %s: reference near black (mean %.3g, %.2g of the median view's %.3g); this image's mean %.3g (%.2g of the median view's)\n",
                  row.name.c_str(), row.reference, row.reference / typical, typical, row.image, row.image / typical);
      continue;
    }
    blocks.push_back(row.blocks);
    lo = glm::min(lo, row.mean), hi = glm::max(hi, row.mean);
    within += glm::all(glm::lessThanEqual(glm::abs(row.mean - 1.0), glm::dvec3(0.05)));
  }
  if (blocks.empty()) throw Error("bench views: every view's reference is near black");
  std::vector<double> sorted = blocks;
  std::sort(sorted.begin(), sorted.end());
  const double median = sorted.size() % 2 ? sorted[sorted.size() / 2] : 0.5 * (sorted[sorted.size() / 2 - 1] + sorted[sorted.size() / 2]);
  std::printf("block error over %zu views (%zu more near black): median %.2f%%, worst %.2f%%; means R %.3f..%.3f, G %.3f..%.3f, B %.3f..%.3f; "
              "%zu of %zu views with every channel within 5%%\n",
              blocks.size(), rows.size() - blocks.size(), 100.0 * median, 100.0 * sorted.back(), lo.r, hi.r, lo.g, hi.g, lo.b, hi.b, within,
              blocks.size());
  return 0;
}

}  // namespace radiosity::cli

// ---- radiosity bench oneshot: what the precompute buys, against path tracing the same view ----

namespace radiosity::cli {

namespace {

// err(spp) = c / sqrt(spp), c fitted to the runs (the mean of log(err) + log(spp) / 2); the count
// that reaches `target`, or 0 where no run has an error.
double spp_for_error(const std::vector<std::pair<uint32_t, double>>& runs, double target) {
  double sum = 0.0;
  size_t count = 0;
  for (const auto& [spp, err] : runs)
    if (err > 0.0) sum += std::log(err) + 0.5 * std::log(double(spp)), ++count;
  if (count == 0 || !(target > 0.0)) return 0.0;
  const double c = std::exp(sum / double(count));
  return (c / target) * (c / target);
}

}  // namespace

int cmd_bench_oneshot(int argc, char** argv) {
  std::vector<std::string> lights_args = take_lights(argc, argv);
  std::vector<std::string> allowed = kPrecomputeOptions;
  allowed.insert(allowed.end(), {"light", "camera", "fov", "size", "sky", "counts", "ref", "pixel-gather", "gather-spacing", "gather-near", "frames"});
  const Args args(argc, argv, allowed);
  if (args.positional.size() != 1) throw Error("bench oneshot needs SCENE");
  RenderSettings r = render_settings(args, lights_args);
  if (!args.has("size")) r.width = 256, r.height = 192;
  std::vector<uint32_t> counts =
      whole_counts(args, {1, 4, 16, 64, 256}, 1, 1u << 20, "--counts needs whole numbers of paths per pixel in [1, 1048576]");
  std::sort(counts.begin(), counts.end());
  counts.erase(std::unique(counts.begin(), counts.end()), counts.end());
  const uint32_t frames = uint32_t(args.integer("frames", 5, 1, 1000));  // relit frames timed (the median is reported)
  // --ref FILE: the converged image the errors are taken against (its size the view's); without it
  // the path tracer's highest count, which is then left out of the fit.
  std::vector<float> ref;
  if (args.has("ref")) {
    int w = 0, h = 0;
    ref = read_image(args.options.at("ref"), w, h);
    if (w != r.width || h != r.height)
      throw Error(args.options.at("ref"), 0, "is " + std::to_string(w) + "x" + std::to_string(h) + ", the view is " + std::to_string(r.width) + "x" +
                                                 std::to_string(r.height) + " (--size)");
  } else if (counts.size() < 2) {
    throw Error("bench oneshot without --ref needs two --counts at least: the highest is the reference");
  }
  auto t0 = Clock::now();
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const double t_load = seconds_since(t0);
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  t0 = Clock::now();
  const RayScene rays(scene);
  const double t_rays = seconds_since(t0);
  const Camera cam = choose_camera(scene, r, &rays);
  // The precompute as the one-shot runs it (the command line's settings), stage by stage.
  PrecomputeSettings ps = precompute_settings(args);
  ps.so.progress = ps.fo.progress = ps.to.progress = ps.co.progress = ps.tr.progress = false;
  std::vector<std::pair<std::string, double>> stages;
  PrecomputeHooks hooks;
  hooks.after = [&](const char* stage, double seconds) { stages.push_back({stage, seconds}); };
  FormFactors form;  // kept for the one-shot's way below, which sums S h1 as a series instead of S
  hooks.keep_form_factors = &form;
  const Precomputed d = precompute(scene, rays, ps, hooks);
  double t_pre = 0.0, t_pre_series = 0.0;  // the latter without the transport and the compression
  for (const auto& s : stages) t_pre += s.second, t_pre_series += s.first == "transport" || s.first == "compress" ? 0.0 : s.second;
  // The frame as the one-shot draws it on the CPU (its default per-pixel gather included): the
  // first, then `frames` more, the median.
  FrameSettings fs = r.frame;
  fs.direct = fs.image = FrameSettings::Where::kCpu;
  fs.view_cache_bytes = size_t(1) << 30;  // the relit frames of this one view keep its surface and the gather's paths
  FrameRenderer fr(scene, d, nullptr, rays, fs);
  t0 = Clock::now();
  Frame f = fr.render(lights, cam, r.width, r.height, fr.compressed_cpu());
  const double t_first = seconds_since(t0);
  const size_t kept = fr.view_cache().bytes(), kept_surface = fr.view_cache().surface_bytes();
  std::vector<double> times;
  for (uint32_t k = 0; k < frames; ++k) {
    t0 = Clock::now();
    const Frame again = fr.render(lights, cam, r.width, r.height, fr.compressed_cpu());
    times.push_back(seconds_since(t0));
    // A relit frame from the kept paths is the first frame's image exactly (the same lights here).
    if (again.image.rgb != f.image.rgb) throw Error("bench oneshot: a relit frame differs from the first under the same lights");
  }
  std::sort(times.begin(), times.end());
  const double t_frame = times[times.size() / 2];
  // The one-shot as typed (one frame, no --radz: MethodSettings::one_frame): the same precompute less
  // S and its compression, and a frame whose indirect light is S h1 summed as a series.
  FrameSettings once = fs;
  once.view_cache_bytes = 0;
  FrameRenderer fr_once(scene, d, nullptr, rays, once);
  SeriesSum series;
  std::shared_ptr<const Transport> dense;  // past the term limit, formed inside the frame's time as the one-shot does
  t0 = Clock::now();
  const Frame f_once = fr_once.render(lights, cam, r.width, r.height, [&](std::span<const glm::vec3> x) {
    series = one_frame_indirect(form, d.patches, x, ps.to, dense);
    return series.indirect;
  });
  const double t_once = seconds_since(t0);
  form = FormFactors{};
  // The path tracer at each count, one seed each.
  struct Run {
    uint32_t spp;
    double seconds;
    std::vector<float> image;
  };
  std::vector<Run> pt;
  for (uint32_t spp : counts) {
    t0 = Clock::now();
    std::vector<float> img = reference_run(scene, rays, spp, r.seed + spp, r.sky)->render(lights, cam, r.width, r.height).image.rgb;
    pt.push_back({spp, seconds_since(t0), std::move(img)});
  }
  const bool own_reference = ref.empty();
  if (own_reference) ref = pt.back().image;
  // A black reference (no light reaches the view) makes every relative error 0: nothing to compare.
  if (std::all_of(ref.begin(), ref.end(), [](float x) { return !(x > 0.0f); }))
    throw Error("bench oneshot: the reference image is black (no light reaches the view: give --light or --sky, or another --camera)");
  const size_t fitted = own_reference ? pt.size() - 1 : pt.size();
  std::printf("scene %s: %zu triangles, %zu patches, %zu receivers; view %dx%d, %zu lights, sky %g,%g,%g; reference: %s\n", scene.source.c_str(),
              size_t(scene.triangle_count()), d.patches.size(), d.receivers.size(), r.width, r.height, lights.size(), r.sky.r, r.sky.g, r.sky.b,
              own_reference ? ("the path tracer at " + std::to_string(pt.back().spp) + " spp").c_str() : args.options.at("ref").c_str());
  std::printf("load %.3f s, ray scene %.3f s (both shared by the two ways)\n", t_load, t_rays);
  std::printf("precompute %.2f s:", t_pre);
  for (const auto& [stage, seconds] : stages) std::printf(" %s %.2f", stage.c_str(), seconds);
  std::printf("\n");
  const ImageError ours = image_error(f.image.rgb, ref, r.width, r.height);
  std::printf("frame (CPU, %s): first %.3f s, median of %u %.3f s; error blocks %.2f%%, full %.2f%%\n",
              fs.pixel_gather ? ("per-pixel gather " + std::to_string(fs.pixel_gather) + " rays every " + std::to_string(fs.pixel_gather_spacing) + " pixels").c_str()
                              : "lookup",
              t_first, frames, t_frame, 100.0 * ours.blocks, 100.0 * ours.full);
  const ImageError once_error = image_error(f_once.image.rgb, ref, r.width, r.height);
  const std::string how = series.done ? "S not formed, its series summed in " + std::to_string(series.terms) + " terms"
                                       : "the series past its limit of " + std::to_string(series_term_limit(uint32_t(d.patches.size()))) + " terms, so the dense S formed";
  std::printf("the one-shot as typed (one frame, no --radz; %s): precompute %.2f s, frame %.3f s, %.2f s in all; error blocks %.2f%%, full %.2f%%\n",
              how.c_str(), t_pre_series, t_once, t_pre_series + t_once, 100.0 * once_error.blocks, 100.0 * once_error.full);
  if (kept)
    std::printf("the relit frames take the first frame's surface%s (%.1f MB kept, %.1f MB of it the surface), the same image\n",
                kept > kept_surface ? " and gather paths" : "", double(kept) / 1e6, double(kept_surface) / 1e6);
  std::vector<std::pair<uint32_t, double>> fit_full, fit_blocks;
  double slope = 0.0;  // seconds per spp, from the highest fitted count (the fixed part is small)
  for (size_t k = 0; k < pt.size(); ++k) {
    const ImageError e = image_error(pt[k].image, ref, r.width, r.height);
    const bool is_ref = own_reference && k + 1 == pt.size();
    std::printf("path tracer %6u spp: %8.3f s; error blocks %.2f%%, full %.2f%%%s\n", pt[k].spp, pt[k].seconds, 100.0 * e.blocks, 100.0 * e.full,
                is_ref ? " (the reference)" : "");
    if (k < fitted) fit_full.push_back({pt[k].spp, e.full}), fit_blocks.push_back({pt[k].spp, e.blocks}), slope = pt[k].seconds / pt[k].spp;
  }
  // A frame against a 1-spp path-traced one (issue 36's frame target), from a new view and relit.
  if (pt.front().spp == 1)
    std::printf("a frame against the path tracer's 1-spp image: first %.2fx, relit %.2fx\n", t_first / pt.front().seconds, t_frame / pt.front().seconds);
  // The path tracer's time to the frame's error, error ~ 1 / sqrt(spp), and where the precompute
  // pays for itself: t_pre + t_first + (N - 1) t_frame = N path-traced images at that time.
  for (int metric = 0; metric < 2; ++metric) {
    const double target = metric == 0 ? ours.full : ours.blocks;
    const double spp = spp_for_error(metric == 0 ? fit_full : fit_blocks, target);
    const double t_pt = spp * slope;
    if (!(spp > 0.0)) {
      std::printf("to the frame's %s error (%.2f%%): no path-traced run has an error to fit\n", metric == 0 ? "full-resolution" : "block", 100.0 * target);
      continue;
    }
    std::printf("to the frame's %s error (%.2f%%) the path tracer needs about %.0f spp, %.3f s (the one-shot as typed %.2fx it): ",
                metric == 0 ? "full-resolution" : "block", 100.0 * target, spp, t_pt, (t_pre_series + t_once) / t_pt);
    if (t_pt > t_frame)
      std::printf("break-even after %.1f frames; the precompute with S and a frame (%.2f s) cost %.2fx the path tracer's\n",
                  (t_pre + t_first - t_frame) / (t_pt - t_frame),
                  t_pre + t_first, (t_pre + t_first) / t_pt);
    else
      std::printf("a frame costs %.2fx it, so the precompute never pays for itself; the precompute with S and a frame cost %.2fx the path tracer's\n", t_frame / t_pt,
                  (t_pre + t_first) / t_pt);
  }
  return 0;
}

}  // namespace radiosity::cli
