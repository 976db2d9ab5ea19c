// bench.cpp - `radiosity bench ...`: the stage benchmarks (form factors, compression, the per-frame
// product) and where methods fail (stability). Figures in RESULTS.md come from here.
#include <glm/gtc/matrix_transform.hpp>
#include <tbb/global_control.h>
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
#include "stages/simplify.hpp"
#include "stages/form_factors.hpp"
#include "stages/lights.hpp"
#include "stages/receivers.hpp"
#include "stages/transport.hpp"
#include "stages/product.hpp"
#include "methods/metrics.hpp"
#include "methods/table.hpp"
#include "stages/bc1.hpp"
#include "stages/compression.hpp"

namespace radiosity::cli {

// Simplification against tessellation: the scene as it is and with every triangle split into k x k
// (--subdivide, default 100: 36 triangles become 360,000), at the same budget. Reports each one's
// simplify time (median of repeated runs) and precompute time, and whether the patches are the same.
int cmd_bench_simplify(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench simplify needs SCENE");
  const Scene coarse = load_scene(args.positional[0]);
  print_warnings(coarse);
  const int k = int(args.integer("subdivide", 100, 1, 1000));
  // About 80 bytes a triangle (positions, indices, pieces) for the scene and its simplification.
  const uint64_t need = uint64_t(coarse.triangle_count()) * uint64_t(k) * k * 80;
  if (need > available_memory_bytes())
    throw Error("--subdivide " + std::to_string(k) + " makes " + std::to_string(uint64_t(coarse.triangle_count()) * k * k) +
                " triangles, about " + std::to_string(need >> 20) + " MiB; only " + std::to_string(available_memory_bytes() >> 20) +
                " MiB are available: use a smaller --subdivide");
  auto t0 = Clock::now();
  const Scene fine = subdivide(coarse, k);
  const double t_subdivide = seconds_since(t0);
  const PrecomputeSettings ps = precompute_settings(args);
  std::printf("scene %s, subdivided %d x %d per triangle in %.2f s\n", args.positional[0].c_str(), k, k, t_subdivide);
  Patches p[2];
  const Scene* scenes[2] = {&coarse, &fine};
  double t_simplify[2], t_precompute[2];
  for (int s = 0; s < 2; ++s) {
    t_simplify[s] = median_seconds([&] { p[s] = simplify(*scenes[s], ps.so); });
    Stats stats;
    auto t2 = Clock::now();
    run_precompute(*scenes[s], ps, stats, /*quiet=*/true);
    t_precompute[s] = seconds_since(t2);
    std::printf("%-10s %8zu triangles: %6zu patches (cell %.4g), simplify %.3f s (median), precompute %.2f s (",
                s ? "subdivided" : "original", scenes[s]->triangle_count(), p[s].size(), p[s].grid.cell, t_simplify[s],
                t_precompute[s]);
    for (size_t k = 0; k < stats.seconds.size(); ++k)
      std::printf("%s%s %.2f", k ? ", " : "", stats.seconds[k].first.c_str(), stats.seconds[k].second);
    std::printf(")\n");
  }
  const PatchSetDifference diff = compare_patch_sets(p[0], p[1]);
  std::printf("same patches: %s (largest area difference %.2e of the patch's area or a cell face, centre difference %.2e cells)\n",
              diff.same ? "yes" : "NO", diff.area, diff.center);
  std::printf("ratio subdivided / original: simplify %.1fx, precompute %.2fx\n", t_simplify[1] / t_simplify[0],
              t_precompute[1] / t_precompute[0]);
  return diff.same ? 0 : 1;
}

const char* solver_name(TransportSolver s) {
  return s == TransportSolver::kSweep ? "sweep, float" : s == TransportSolver::kLu ? "LU, float" : "Cholesky, double";
}

void reset_peak_memory() { std::ofstream("/proc/self/clear_refs") << "5"; }
double peak_memory_bytes() {
  std::ifstream in("/proc/self/status");
  std::string key;
  while (in >> key) {
    if (key == "VmHWM:") {
      double kb = 0.0;
      in >> kb;
      return kb * 1024.0;
    }
    in.ignore(1 << 16, '\n');
  }
  return 0.0;
}

// Every precompute stage at several patch counts (--counts, default 4000,8000,16000): seconds and
// peak resident memory of each, and how each stage's time grows with n (least-squares exponent of
// log time against log n).
int cmd_bench_precompute(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench precompute needs SCENE");
  const std::vector<uint32_t> counts = patch_counts(args, {4000, 8000, 16000});
  // The exact solve's forms, the first one's S compressed: sweep (the default), lu, cholesky.
  std::vector<TransportSolver> solvers;
  {
    std::stringstream list(args.has("solvers") ? args.options.at("solvers") : std::string("sweep,lu"));
    for (std::string name; std::getline(list, name, ',');) {
      if (name == "sweep") solvers.push_back(TransportSolver::kSweep);
      else if (name == "lu") solvers.push_back(TransportSolver::kLu);
      else if (name == "cholesky") solvers.push_back(TransportSolver::kCholesky);
      else throw Error("--solvers takes a comma-separated list of sweep, lu and cholesky, got '" + name + "'");
    }
    if (solvers.empty()) throw Error("--solvers needs at least one of sweep, lu and cholesky");
  }
  reset_peak_memory();
  auto t0 = Clock::now();
  const Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  RayScene rays(scene);
  std::printf("scene %s: %zu triangles, load + BVH %.2f s, peak %.0f MiB\n", args.positional[0].c_str(), scene.triangle_count(),
              seconds_since(t0), peak_memory_bytes() / 1048576.0);
  PrecomputeSettings ps = precompute_settings(args);
  const char* stages[] = {"simplify", "form_factors", "transport", "compress"};
  std::vector<std::array<double, 4>> seconds;
  std::vector<double> ns;
  for (uint32_t count : counts) {
    ps.so.patch_budget = count;
    std::array<double, 4> t{}, peak{};
    // The precompute up to S, each stage's time and peak memory taken by the hooks; the
    // compression below, once F is freed (as the runtime keeps only the compressed matrix).
    PrecomputeSettings first = ps;
    if (first.to.bounces == 0) first.to.solver = solvers[0];
    FormFactors f;
    Transport tr;
    PrecomputeHooks hooks;
    hooks.compress = false, hooks.receivers = false;
    hooks.keep_form_factors = &f, hooks.keep_transport = &tr;
    hooks.before = [&](const char*) { reset_peak_memory(); };
    hooks.after = [&](const char* stage, double seconds) {
      const int k = std::string(stage) == "simplify" ? 0 : std::string(stage) == "form_factors" ? 1 : 2;
      t[k] = seconds, peak[k] = peak_memory_bytes();
    };
    const Precomputed d = precompute(scene, rays, first, hooks);
    const Patches& patches = d.patches;
    // The exact solve's other forms side by side (TransportSolver, --solvers): each one's time and
    // how far its S is from the first's (worst row of |S_other - S_first| summed, against the row's
    // sum: the error of S x for x = 1).
    std::string others;
    for (size_t k = 1; k < solvers.size() && tr.bounces == 0; ++k) {
      TransportOptions o = ps.to;
      o.solver = solvers[k];
      auto sc = Clock::now();
      const Transport other = transport(f, patches, o);
      const double t_other = seconds_since(sc);
      double apart = 0.0;
      const size_t n = tr.n;
      for (int c = 0; c < 3; ++c)
        for (size_t i = 0; i < n; ++i) {
          double row = 0.0, diff = 0.0;
          for (size_t j = 0; j < n; ++j) row += std::abs(tr.s[c][i * n + j]), diff += std::abs(other.s[c][i * n + j] - tr.s[c][i * n + j]);
          if (row > 0.0) apart = std::max(apart, diff / row);
        }
      char line[256];
      std::snprintf(line, sizeof line, " | %s instead: %.2f s, %.1f GFLOP, S apart by %.2e of a row", solver_name(solvers[k]), t_other,
                    other.gflop, apart);
      others += line;
    }
    const double rays_cast = double(f.rays);
    f = FormFactors{};  // the runtime keeps only the compressed matrix
    reset_peak_memory();
    auto s3 = Clock::now();
    const CompressedTransport c = compress(tr, patches, ps.co);
    t[3] = seconds_since(s3), peak[3] = peak_memory_bytes();
    const uint32_t n = uint32_t(patches.size());
    std::printf("patches %u (budget %u): total %.1f s", n, count, t[0] + t[1] + t[2] + t[3]);
    for (int k = 0; k < 4; ++k) std::printf(" | %s %.2f s, peak %.0f MiB", stages[k], t[k], peak[k] / 1048576.0);
    std::printf(" | %.0f rays, %.1f GFLOP (%s), %.3f bits/element", rays_cast, tr.gflop,
                tr.bounces == 0 ? solver_name(solvers[0]) : "bounce polynomial", c.bits_per_element());
    std::printf("%s\n", others.c_str());
    std::fflush(stdout);
    seconds.push_back(t);
    ns.push_back(n);
  }
  if (ns.size() >= 2) {
    std::printf("growth with n (time ~ n^p, least squares over the counts):");
    for (int k = 0; k < 4; ++k) {
      double mx = 0, my = 0;
      for (size_t i = 0; i < ns.size(); ++i) mx += std::log(ns[i]), my += std::log(seconds[i][k]);
      mx /= double(ns.size()), my /= double(ns.size());
      double sxy = 0, sxx = 0;
      for (size_t i = 0; i < ns.size(); ++i) {
        const double dx = std::log(ns[i]) - mx;
        sxy += dx * (std::log(seconds[i][k]) - my), sxx += dx * dx;
      }
      std::printf(" %s p = %.2f%s", stages[k], sxx > 0 ? sxy / sxx : 0.0, k < 3 ? "," : "\n");
    }
  }
  return 0;
}

int cmd_bench_formfactors(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench formfactors needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  auto t1 = Clock::now();
  RayScene rays(scene);
  double t_bvh = seconds_since(t1);
  PrecomputeSettings ps;
  ps.so = simplify_options(args);
  FormFactorOptions& o = ps.fo;
  o.rays_per_patch = uint32_t(args.integer("rays", 0, 0, 1u << 24));
  o.seed = args.integer("seed", 1, 0, UINT64_MAX);
  o.progress = isatty(2);
  FormFactors f;
  double t_simplify = 0.0, t_ff = 0.0;
  PrecomputeHooks hooks;
  hooks.transport = hooks.compress = hooks.receivers = false;  // the form factors are the benchmark
  hooks.keep_form_factors = &f;
  hooks.after = [&](const char* stage, double seconds) { (std::string(stage) == "simplify" ? t_simplify : t_ff) = seconds; };
  precompute(scene, rays, ps, hooks);
  double lo = INFINITY, hi = 0.0, mean = 0.0;
  for (uint32_t i = 0; i < f.n; ++i) {
    double s = 0.0;
    for (uint32_t j = 0; j < f.n; ++j) s += f(i, j);
    lo = std::min(lo, s), hi = std::max(hi, s), mean += s / f.n;
  }
  std::printf("scene        %s (%zu triangles)\n", scene.source.c_str(), scene.triangle_count());
  std::printf("threads      %d\n", tbb::this_task_arena::max_concurrency());
  std::printf("patches      %u\n", f.n);
  std::printf("rays         %llu (%llu per patch, %.2f%% hit back faces)\n", (unsigned long long)f.rays,
              (unsigned long long)(f.rays / std::max(1u, f.n)), 100.0 * double(f.rays_back) / double(f.rays));
  std::printf("seconds      simplify %.3f, bvh %.3f, form factors %.3f\n", t_simplify, t_bvh, t_ff);
  std::printf("rays/s       %.3g\n", double(f.rays) / t_ff);
  std::printf("row sums     min %.4f mean %.4f max %.4f\n", lo, mean, hi);
  return 0;
}

bool inside_closed_geometry(const RayScene& rays, glm::vec3 p) {
  std::vector<Ray> r;
  for (int x = -1; x <= 1; ++x)
    for (int y = -1; y <= 1; ++y)
      for (int z = -1; z <= 1; ++z)
        if (x || y || z) r.push_back(Ray{p, glm::vec3(x, y, z), 0.0f, 1e30f});
  std::vector<Hit> h(r.size());
  rays.intersect(r, h);
  int back = 0;
  for (const Hit& hit : h) back += hit.triangle != UINT32_MAX && !hit.front;
  return back * 2 > int(h.size());
}

int cmd_bench_compression(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench compression needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const CompressOptions chosen = compress_options(args);
  RayScene rays(scene);
  PrecomputeSettings ps;
  ps.so = simplify_options(args);
  ps.fo.seed = args.integer("seed", 1, 0, UINT64_MAX);
  ps.fo.progress = isatty(2);
  ps.to.bounces = bounces_option(args);
  FormFactors f;
  Transport t;
  double t_simplify = 0.0, t_ff = 0.0;
  PrecomputeHooks hooks;
  hooks.compress = false, hooks.receivers = false;  // the compression below, once per variant
  hooks.keep_form_factors = &f, hooks.keep_transport = &t;
  hooks.after = [&](const char* stage, double seconds) {
    if (std::string(stage) == "simplify") t_simplify = seconds;
    if (std::string(stage) == "form_factors") t_ff = seconds;
  };
  const Precomputed d = precompute(scene, rays, ps, hooks);
  const Patches& patches = d.patches;
  const uint32_t n = t.n;

  // Incident light: the scene's own emitters, and point lights at four places inside the bounds.
  std::vector<std::pair<std::string, std::vector<glm::vec3>>> inputs;
  inputs.push_back({"emitters", direct_from_emitters(f, patches)});
  const Bounds& b = scene.bounds;
  // Candidate places (fractions of the bounds), keeping the first four that lie in open space: a
  // light inside a closed object (the Cornell tall box spans (0.25, 0.5, 0.3)) lights nothing visible.
  const glm::vec3 spots[] = {{0.5f, 0.85f, 0.5f}, {0.15f, 0.7f, 0.8f}, {0.85f, 0.4f, 0.2f}, {0.5f, 0.5f, 0.9f},
                             {0.25f, 0.5f, 0.3f}, {0.75f, 0.3f, 0.7f}, {0.3f, 0.3f, 0.9f}, {0.7f, 0.8f, 0.3f}};
  int placed = 0;
  for (const glm::vec3& s : spots) {
    if (placed == 4) break;
    Light l;
    l.position = b.lo + s * b.extent();
    if (inside_closed_geometry(rays, l.position)) continue;
    ++placed;
    l.intensity = glm::vec3(1.0f);
    char name[64];
    std::snprintf(name, sizeof name, "point (%.2f,%.2f,%.2f)", l.position.x, l.position.y, l.position.z);
    inputs.push_back({name, direct_from_lights(patches, rays, std::span<const Light>(&l, 1))});
  }
  std::vector<std::vector<glm::vec3>> exact;
  for (auto& [name, x] : inputs) {
    exact.emplace_back(n);
    multiply_dense(t, x, exact.back());
  }
  auto errors = [&](const CompressedTransport& c, double* emit, double* lights_mean, double* lights_max) {
    std::vector<glm::vec3> y(n);
    *lights_mean = 0.0, *lights_max = 0.0;
    for (size_t k = 0; k < inputs.size(); ++k) {
      multiply(c, inputs[k].second, y);
      const double e = patch_error(patches, exact[k], y);
      if (k == 0) *emit = e;
      else *lights_mean += e / double(inputs.size() - 1), *lights_max = std::max(*lights_max, e);
    }
  };

  std::printf("scene         %s (%zu triangles)\n", scene.source.c_str(), scene.triangle_count());
  std::printf("patches       %u, bounces %s\n", n, t.bounces ? std::to_string(t.bounces).c_str() : "inf");
  std::printf("spectral radius of F diag(albedo)  R %.4f  G %.4f  B %.4f\n", t.spectral_radius[0], t.spectral_radius[1], t.spectral_radius[2]);
  std::printf("seconds       simplify %.3f, form factors %.3f, transport %.3f (%.1f GFLOP, %.1f GFLOP/s, %d BLAS threads)\n",
              t_simplify, t_ff, t.seconds, t.gflop, t.gflop / t.seconds, radiosity::linalg::threads());
  const double elems = double(n) * n;
  std::printf("bytes         F (float) %.0f, S (float, 3 channels) %.0f\n", elems * 4, elems * 12);

  auto report = [&](const char* label, const CompressOptions& o) {
    CompressedTransport c = compress(t, patches, o);
    double emit = 0.0, lmean = 0.0, lmax = 0.0;
    errors(c, &emit, &lmean, &lmax);
    std::printf("%-22s order %-10s encoder %-6s shift %4.1f outliers/row %4u | blocks %8zu B, outliers %8zu B, perm %6zu B, scales %6zu B = %.3f bits/element"
                " | BC1 RMSE %.3f codes | indirect error: emitters %.4f, point lights mean %.4f max %.4f"
                " | s: log %.2f order %.2f encode %.2f\n",
                label, order_name(o.order), encoder_name(o.encoder), o.shift, c.outliers_per_row, c.block_bytes(), c.outlier_bytes(),
                c.permutation_bytes(), c.row_scale_bytes(), c.bits_per_element(), c.bc1_rmse, emit, lmean, lmax, c.seconds_log, c.seconds_order, c.seconds_encode);
    for (size_t k = 1; k < inputs.size() && std::string(label) == "chosen"; ++k) {
      std::vector<glm::vec3> y(n);
      multiply(c, inputs[k].second, y);
      std::printf("    %-34s error %.4f\n", inputs[k].first.c_str(), patch_error(patches, exact[k], y));
    }
    return c;
  };
  CompressedTransport chosen_c = report("chosen", chosen);
  {
    // Outliers as residuals (RADZ.md, OUTL): what storing S_ij - texel instead of S_ij itself (the
    // rule of .radz version 1) removes. The decoded texel at an outlier is the BC1 block's palette
    // entry there, rarely code 0; rule 1 added it on top of the exact value.
    const CompressedTransport& c = chosen_c;
    std::vector<uint32_t> inv(n);
    for (uint32_t a = 0; a < n; ++a) inv[c.perm[a]] = a;
    const uint32_t nb = c.padded / 4;
    double max2 = 0.0, max1 = 0.0, sum1 = 0.0;
    size_t entries = 0, nonzero = 0;
    CompressedTransport rule1 = c;
    for (uint32_t i = 0; i < n; ++i)
      for (uint32_t q = c.outlier_begin[i]; q < c.outlier_begin[i + 1]; ++q) {
        const uint32_t j = c.outlier_col[q], a = inv[i], b = inv[j];
        uint8_t dec[16][3];
        bc1_decode(c.blocks[size_t(a / 4) * nb + b / 4], dec);
        for (int ch = 0; ch < 3; ++ch) {
          const double exact_s = t.s[ch][size_t(i) * n + j];
          const double texel = double(c.row_scale[a][ch]) * c.column_scale[j][ch] * c.decode(ch, dec[(a % 4) * 4 + b % 4][ch]);
          rule1.outlier_value[q][ch] = float(exact_s);
          if (exact_s <= 0.0) continue;
          ++entries;
          nonzero += texel != 0.0;
          max2 = std::max(max2, std::abs(texel + c.outlier_value[q][ch] - exact_s) / exact_s);
          max1 = std::max(max1, texel / exact_s);
          sum1 += texel / exact_s;
        }
      }
    double e2 = 0, m2 = 0, x2 = 0, e1 = 0, m1 = 0, x1 = 0;
    errors(c, &e2, &m2, &x2);
    errors(rule1, &e1, &m1, &x1);
    std::printf("outlier entries %zu (channel values), %zu with a non-zero texel under them | relative error of texel + outlier: "
                "as residuals (rule 2) max %.2e; as the entries (rule 1) max %.4f mean %.5f\n",
                entries, nonzero, max2, max1, entries ? sum1 / double(entries) : 0.0);
    std::printf("    indirect error with rule 1 instead: emitters %.4f (rule 2 %.4f), point lights mean %.4f (%.4f) max %.4f (%.4f)\n",
                e1, e2, m1, m2, x1, x2);
  }
  // The same settings with each reordering, and with each encoder (texel rate over the encode step).
  for (Order ord : {Order::kNone, Order::kMorton, Order::kSimilarity}) {
    if (ord == chosen.order) continue;
    CompressOptions o = chosen;
    o.order = ord;
    report("  other order", o);
  }
  for (Encoder enc : {Encoder::kOwn, Encoder::kStb, Encoder::kSquish}) {
    CompressOptions o = chosen;
    o.encoder = enc;
    CompressedTransport c = enc == chosen.encoder ? chosen_c : compress(t, patches, o);
    size_t three = 0;
    for (uint64_t blk : c.blocks) three += (blk & 0xFFFF) <= (blk >> 16 & 0xFFFF);
    std::printf("encoder %-6s BC1 RMSE %.3f codes, %.1f Mtexel/s, %zu of %zu blocks in 3-colour mode\n", encoder_name(enc), c.bc1_rmse,
                double(c.padded) * c.padded / c.seconds_encode * 1e-6, three, c.blocks.size());
  }
  if (!args.has("preset")) report("preset paper", CompressOptions::paper());
  return 0;
}

int cmd_bench_matvec(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench matvec needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const PrecomputeSettings ps = precompute_settings(args);
  RayScene rays(scene);
  FormFactors f;
  Transport t;
  PrecomputeHooks hooks;
  hooks.receivers = false;
  hooks.keep_form_factors = &f, hooks.keep_transport = &t;
  const Precomputed d = precompute(scene, rays, ps, hooks);
  const Patches& patches = d.patches;
  const uint32_t n = t.n;
  // A real frame's input: the scene's emitters plus a point light in the upper middle of the box.
  Light l;
  l.position = scene.bounds.lo + glm::vec3(0.5f, 0.8f, 0.5f) * scene.bounds.extent();
  l.intensity = glm::vec3(1.0f);
  std::vector<glm::vec3> x = direct_from_lights(patches, rays, std::span<const Light>(&l, 1)), y(n), exact(n);
  for (uint32_t i = 0; i < n; ++i) x[i] += d.emitter_irradiance[i];
  multiply_dense(t, x, exact);

  std::printf("scene        %s, %u patches, %d threads\n", scene.source.c_str(), n, tbb::this_task_arena::max_concurrency());
  const double t_cpu = median_seconds([&] { multiply(d.transport, x, y); });
  const double e_cpu = patch_error(patches, exact, y);
  const double t_dense = median_seconds([&] { multiply_dense(t, x, y); });
  auto ctx = gl::create_context(args.has("gl") && args.options.at("gl") == "egl" ? gl::Backend::kEgl : gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, scene, d);
  std::vector<glm::vec3> yg;
  const double t_gl = median_seconds([&] { yg = rt.multiply(x); });
  const double e_gl = patch_error(patches, exact, yg);
  double t_classic[3];
  const uint32_t ks[3] = {1, 4, 8};
  for (int k = 0; k < 3; ++k) t_classic[k] = median_seconds([&] { classic_bounces(f, patches, x, ks[k]); });
  const double t_classic_gl = median_seconds([&] { rt.classic_bounces(f, x, 8); });
  // Accuracy of 8 classical bounces against the exact solution (indirect part H - H1).
  std::vector<glm::vec3> h8 = classic_bounces(f, patches, x, 8);
  for (uint32_t i = 0; i < n; ++i) h8[i] -= x[i];
  const double e_classic8 = patch_error(patches, exact, h8);
  const double bytes_f = double(n) * n * 4, bytes_c = double(d.transport.block_bytes() + d.transport.outlier_bytes() +
                                                                  d.transport.permutation_bytes() + d.transport.row_scale_bytes());
  std::printf("per frame (median)               ms     error vs exact S   lighting data\n");
  std::printf("  compressed S x, CPU       %9.3f     %.4f           %.1f MB\n", 1e3 * t_cpu, e_cpu, bytes_c * 1e-6);
  std::printf("  compressed S x, GL        %9.3f     %.4f           (%s)\n", 1e3 * t_gl, e_gl, ctx->renderer().c_str());
  std::printf("  dense float S x           %9.3f     0                %.1f MB\n", 1e3 * t_dense, 3 * bytes_f * 1e-6);
  for (int k = 0; k < 3; ++k)
    std::printf("  classic, %u bounce(s), F   %9.3f     %s           %.1f MB\n", ks[k], 1e3 * t_classic[k],
                k == 2 ? (std::to_string(e_classic8).substr(0, 6)).c_str() : "  -   ", bytes_f * 1e-6);
  std::printf("  classic, 8 bounces, F, GL %9.3f\n", 1e3 * t_classic_gl);
  std::printf("ratios (same run): classic 8 bounces / compressed CPU = %.2f, classic 1 bounce / compressed CPU = %.2f,\n"
              "                   compressed GL / compressed CPU = %.2f, lighting memory classic F / compressed S = %.2f\n",
              t_classic[2] / t_cpu, t_classic[0] / t_cpu, t_gl / t_cpu, bytes_f / bytes_c);
  return 0;
}

// ---- radiosity bench frame: one relight, part by part, against the memory limit ----

namespace {
// Seconds of `fn` over `reps` runs (after one warm-up), sorted: [0] fastest, [size/2] median.
template <class Fn>
std::vector<double> spread_seconds(int reps, Fn&& fn) {
  fn();
  std::vector<double> t;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = Clock::now();
    fn();
    t.push_back(seconds_since(t0));
  }
  std::sort(t.begin(), t.end());
  return t;
}
}  // namespace

// The AVX-512 product kernel's vector instructions alone, in registers, for `count` blocks: per
// block one integer operation for the texel indices (the kernel's shift), 3 VPERMILPS and 3 FMAs,
// with as many independent sums as the kernel keeps (4 block rows x 3 channels). No loads, no table
// lookups, no scalar work: what the product's arithmetic costs on this CPU with nothing to wait for.
// Returns a sum, so that the work is not optimised away.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
__attribute__((target("avx512f"))) float kernel_arithmetic(size_t count) {
  __m512 sum[4][3];
  for (auto& s : sum) s[0] = s[1] = s[2] = _mm512_setzero_ps();
  const __m512 pal[3] = {_mm512_set1_ps(1e-3f), _mm512_set1_ps(2e-3f), _mm512_set1_ps(3e-3f)};
  const __m512 x[3] = {_mm512_set1_ps(1e-4f), _mm512_set1_ps(2e-4f), _mm512_set1_ps(3e-4f)};
  const __m512i step = _mm512_set1_epi32(1);
  __m512i idx = _mm512_setr_epi32(0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3);
  for (size_t b = 0; b < count; b += 4)
    for (int r = 0; r < 4; ++r) {
      idx = _mm512_add_epi32(idx, step);
      for (int c = 0; c < 3; ++c) sum[r][c] = _mm512_fmadd_ps(_mm512_permutevar_ps(pal[c], idx), x[c], sum[r][c]);
    }
  __m512 t = _mm512_setzero_ps();
  for (auto& s : sum) t = _mm512_add_ps(t, _mm512_add_ps(s[0], _mm512_add_ps(s[1], s[2])));
  return _mm512_reduce_add_ps(t);
}
#pragma GCC diagnostic pop

int cmd_bench_frame(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench frame needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const std::vector<uint32_t> counts = patch_counts(args, {1000, 4000, 8000});
  const int reps = int(args.integer("spp", 15, 3, 1000));  // --spp: repetitions per figure
  // The moving light of a relight: a point light in the upper middle of the bounds (as bench matvec).
  Light light;
  light.position = scene.bounds.lo + glm::vec3(0.5f, 0.8f, 0.5f) * scene.bounds.extent();
  light.intensity = glm::vec3(1.0f);
  RayScene rays(scene);
  auto ctx = gl::create_context(args.has("gl") && args.options.at("gl") == "egl" ? gl::Backend::kEgl : gl::Backend::kOsmesa);
  // The whole frame's view: --camera / --fov / --size, else the bounds from +z at 512 x 512.
  RenderSettings view = render_settings(args, {});
  const Camera cam = choose_camera(scene, view, nullptr);
  std::printf("scene %s, %d threads, %d runs per figure, GL %s, CPU kernel %s\n", scene.source.c_str(),
              tbb::this_task_arena::max_concurrency(), reps, ctx->renderer().c_str(), kernel_name(Kernel::kAuto));
  // The other kernels this CPU runs, slower ones too: the portable path is what a CPU without SIMD gets.
  std::vector<Kernel> others = {Kernel::kPortable};
  if (best_kernel() == Kernel::kAvx512) others.push_back(Kernel::kAvx2);
  std::printf("%7s | %-24s %-24s %-24s %-24s %-24s | %-22s %-24s | %8s %10s %10s %10s |", "patches", "direct light GL ms",
              "direct light CPU ms", "compressed S x ms", "rest ms", "relight CPU ms", "memory read ms", "8 classic bounces ms", "S MB",
              "S x/memory", "8 bounces/S x", "worst run");
  std::printf(" %-22s %-22s", "outliers alone ms", "arithmetic alone ms");
  for (Kernel k : others) std::printf(" S x %-8s ms", kernel_name(k));
  std::printf("\n");
  for (uint32_t count : counts) {
    PrecomputeSettings ps = precompute_settings(args);
    ps.so.patch_budget = count;
    ps.so.progress = ps.fo.progress = ps.to.progress = ps.co.progress = false;
    FormFactors f;  // classic's bounces, timed beside S x
    PrecomputeHooks hooks;
    hooks.receivers = false;  // below, for each transfer
    hooks.keep_form_factors = &f;
    Precomputed d = precompute(scene, rays, ps, hooks);
    const uint32_t n = uint32_t(d.patches.size());
    gl::Runtime rt(*ctx, scene, d);
    std::vector<glm::vec3> x, y(n), patch_light(n);
    const std::vector<glm::vec3> fixed = fixed_irradiance(d, glm::vec3(0.0f));
    // Direct light on the patches: the shadow map of the light's new position, then the patches'
    // sample points (GL); or Embree shadow rays from the same points (CPU).
    const std::vector<double> t_gl = spread_seconds(reps, [&] {
      rt.set_lights(std::span<const Light>(&light, 1));
      x = rt.direct_light();
    });
    const std::vector<double> t_cpu = spread_seconds(reps, [&] { x = direct_from_lights(d.patches, rays, std::span<const Light>(&light, 1)); });
    for (uint32_t i = 0; i < n; ++i) x[i] += fixed[i];
    // S x as a frame does it: the product tables built once per matrix, before the frames.
    const ProductTables product = product_tables(d.transport);
    const std::vector<double> t_mv = spread_seconds(reps, [&] { multiply(d.transport, product, x, y); });
    // The rest of the lighting data the final pass needs: fixed + indirect per patch, uploaded.
    const std::vector<double> t_rest = spread_seconds(reps, [&] {
      for (uint32_t i = 0; i < n; ++i) patch_light[i] = fixed[i] + y[i];
    });
    // A whole relight as `render --frames` does it on llvmpipe: Embree direct light, S x, the sum.
    std::vector<glm::vec3> h1;
    const std::vector<double> t_relight = spread_seconds(reps, [&] {
      h1 = direct_from_lights(d.patches, rays, std::span<const Light>(&light, 1));
      for (uint32_t i = 0; i < n; ++i) h1[i] += fixed[i];
      multiply(d.transport, product, h1, y);
      for (uint32_t i = 0; i < n; ++i) patch_light[i] = fixed[i] + y[i];
    });
    std::vector<std::vector<double>> t_others;
    for (Kernel k : others) t_others.push_back(spread_seconds(reps, [&] { multiply(d.transport, product, x, y, k); }));
    // The memory limit of the product: one streaming read of as many bytes as the compressed S
    // (blocks, outliers, permutation, factors), in this process, all threads.
    const CompressedTransport& c = d.transport;
    const size_t bytes = c.block_bytes() + c.outlier_bytes() + c.permutation_bytes() + c.row_scale_bytes();
    std::vector<uint64_t> stream(bytes / 8 + 1, 1);
    std::atomic<uint64_t> sink{0};
    const std::vector<double> t_mem = spread_seconds(reps, [&] {
      tbb::parallel_for(tbb::blocked_range<size_t>(0, stream.size(), 1 << 16), [&](const tbb::blocked_range<size_t>& r) {
        uint64_t acc = 0;
        for (size_t k = r.begin(); k < r.end(); ++k) acc += stream[k];
        sink += acc;
      });
    });
    const std::vector<double> t_classic = spread_seconds(std::max(3, reps / 5), [&] { classic_bounces(f, d.patches, x, 8); });
    // The two parts of S x that bound it from below: the outlier pass (bound by its reads), and the
    // block kernel's vector arithmetic with no memory (kernel_arithmetic over the texture's blocks,
    // all threads; AVX-512 CPUs only).
    const std::vector<double> t_outliers = spread_seconds(reps, [&] { add_outliers(c, x, y); });
    std::vector<double> t_arith;
    if (best_kernel() == Kernel::kAvx512) {
      const size_t blocks = c.blocks.size();
      std::atomic<float> arith_sink{0.0f};
      t_arith = spread_seconds(reps, [&] {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, blocks, 1 << 14), [&](const tbb::blocked_range<size_t>& r) {
          arith_sink = arith_sink + kernel_arithmetic(r.size());
        });
      });
    }
    auto fmt = [](const std::vector<double>& t) {
      char b[64];
      std::snprintf(b, sizeof b, "%.3f (%.3f-%.3f)", 1e3 * t[t.size() / 2], 1e3 * t.front(), 1e3 * t.back());
      return std::string(b);
    };
    const double mv = t_mv[t_mv.size() / 2];
    // worst run: the fastest classical run against the slowest product run.
    std::printf("%7u | %-24s %-24s %-24s %-24s %-24s | %-22s %-24s | %8.1f %10.2f %10.1f %10.1f |", n, fmt(t_gl).c_str(),
                fmt(t_cpu).c_str(), fmt(t_mv).c_str(), fmt(t_rest).c_str(), fmt(t_relight).c_str(), fmt(t_mem).c_str(),
                fmt(t_classic).c_str(), double(bytes) * 1e-6, mv / t_mem[t_mem.size() / 2], t_classic[t_classic.size() / 2] / mv,
                t_classic.front() / t_mv.back());
    std::printf(" %-22s %-22s", fmt(t_outliers).c_str(), t_arith.empty() ? "-" : fmt(t_arith).c_str());
    for (const auto& t : t_others) std::printf(" %15.3f", 1e3 * t[t.size() / 2]);
    std::printf("\n");
    std::fflush(stdout);
    (void)sink.load();
    // The whole frame as `radiosity render` draws it (FrameRenderer), at the image size asked for,
    // part by part, on the CPU path and the GL path (both final gather and patch transfer).
    for (TransferKind kind : {TransferKind::kGather, TransferKind::kPatches}) {
      TransferOptions to = ps.tr;
      to.kind = kind;
      to.progress = false;
      auto tr = Clock::now();
      d.receivers = make_receivers(scene, d.patches, rays, d.emitter_irradiance, d.sky_visibility, to);
      const double t_receivers = seconds_since(tr);
      // The CPU image twice for a final gather: the lookup alone, and with the command line's
      // per-pixel gather (--pixel-gather, default 256; issue 37).
      std::vector<std::pair<FrameSettings::Where, uint32_t>> paths = {{FrameSettings::Where::kCpu, 0u}, {FrameSettings::Where::kGl, 0u}};
      if (kind == TransferKind::kGather && view.frame.pixel_gather > 0) paths.insert(paths.begin() + 1, {FrameSettings::Where::kCpu, view.frame.pixel_gather});
      for (const auto& [where, gather] : paths) {
        FrameSettings fs;
        fs.direct = fs.image = where;
        fs.pixel_gather = gather, fs.pixel_gather_spacing = view.frame.pixel_gather_spacing, fs.pixel_gather_lights = true;
        fs.pixel_gather_lights_near = view.frame.pixel_gather_lights_near;
        FrameRenderer fr(scene, d, ctx.get(), rays, fs);
        const IndirectFn product = fr.compressed_cpu();
        std::vector<FrameParts> parts;
        fr.render(std::span<const Light>(&light, 1), cam, view.width, view.height, product);  // warm-up
        for (int k = 0; k < std::max(3, reps / 3); ++k) parts.push_back(fr.render(std::span<const Light>(&light, 1), cam, view.width, view.height, product).parts);
        std::sort(parts.begin(), parts.end(), [](const FrameParts& a, const FrameParts& b) { return a.total() < b.total(); });
        const FrameParts& m = parts[parts.size() / 2];
        const std::string with = gather ? " + per-pixel gather, " + std::to_string(gather) + " rays every " + std::to_string(fs.pixel_gather_spacing) + " pixels" : "";
        std::printf("        whole frame %dx%d, %s, %s path%s (%zu receivers, %.2f s to make, %.1f MB): shadow maps %.1f, direct %.1f, S x %.1f,"
                    " receivers %.1f, final image %.1f = %.1f ms (fastest %.1f, slowest %.1f)\n",
                    view.width, view.height, transfer_kind_name(kind), where == FrameSettings::Where::kCpu ? "CPU" : "GL", with.c_str(), d.receivers.size(),
                    t_receivers, double(d.receivers.bytes()) * 1e-6, 1e3 * m.shadow_maps, 1e3 * m.direct, 1e3 * m.indirect, 1e3 * m.receivers,
                    1e3 * m.image, 1e3 * m.total(), 1e3 * parts.front().total(), 1e3 * parts.back().total());
        std::fflush(stdout);
      }
    }
  }
  std::printf("(median (fastest-slowest) of the runs; memory read: a streaming read of S's bytes in this process; worst run:\n"
              " the fastest 8-bounce run / the slowest S x run; outliers alone: S x's second pass; arithmetic alone: the AVX-512\n"
              " kernel's vector instructions for as many blocks, in registers, no memory; S x by kernel: medians)\n");
  return 0;
}

}  // namespace radiosity::cli

namespace radiosity::cli {

namespace {
// This process's resident memory in MiB (/proc/self/statm: size, resident, ... in pages).
double resident_mib() {
  std::ifstream in("/proc/self/statm");
  double size = 0.0, resident = 0.0;
  in >> size >> resident;
  return resident * double(sysconf(_SC_PAGESIZE)) / 1048576.0;
}
double median_of(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}
}  // namespace

int cmd_bench_frames(const Args& args) {
  // A long run as `render --frames N` draws it (issue 32): the radiosity method's run made once,
  // the scene's lights (or bench frame's point light when it has none) orbiting the bounds'
  // vertical axis, one frame each at a small size; each frame timed whole. Stable: the median of
  // the last hundred frames against the first hundred's, and the resident memory after frame 100
  // against after the last (tests/test_robust.cpp checks the memory; the time is this bench's).
  if (args.positional.size() != 1) throw Error("bench frames needs SCENE");
  const Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const uint32_t frames = uint32_t(args.integer("frames", 2000, 200, 1000000));
  RenderSettings view = render_settings(args, {});
  if (!args.has("size")) view.width = view.height = 64;
  const Camera cam = choose_camera(scene, view, nullptr);
  const glm::ivec2 size = image_size(scene, view);
  std::vector<Light> lights = scene.lights;
  if (lights.empty()) {
    Light light;
    light.position = scene.bounds.lo + glm::vec3(0.5f, 0.8f, 0.5f) * scene.bounds.extent();
    light.intensity = glm::vec3(1.0f);
    lights.push_back(light);
  }
  const RayScene rays(scene);
  PrecomputeSettings ps = precompute_settings(args);
  ps.so.progress = ps.fo.progress = ps.to.progress = ps.co.progress = ps.tr.progress = false;
  MethodSettings ms;
  ms.pre = ps;
  ms.frame.image = ms.frame.direct = FrameSettings::Where::kCpu;
  ms.frame.view_cache_bytes = size_t(1) << 30;  // as `render --frames N`: the view's surface kept between frames
  auto t0 = Clock::now();
  const std::unique_ptr<MethodRun> run = method_named("radiosity").create(MethodInputs(scene, rays), ms, Parameters());
  const double setup = seconds_since(t0);
  std::printf("scene %s: %zu patches, %zu receivers, precompute %.1f s; %u frames of %dx%d, %zu light(s) orbiting, %d threads, CPU\n",
              scene.source.c_str(), run->data()->patches.size(), run->data()->receivers.size(), setup, frames, size.x, size.y, lights.size(),
              int(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism)));
  const glm::vec3 pivot = 0.5f * (scene.bounds.lo + scene.bounds.hi);
  const std::vector<Light> base = lights;
  std::vector<double> ms_per_frame;
  double mib100 = 0.0;
  float checksum = 0.0f;
  for (uint32_t frame = 0; frame < frames; ++frame) {
    const glm::mat3 turn = glm::mat3(glm::rotate(glm::mat4(1.0f), 2.0f * float(M_PI) * float(frame) / float(frames), glm::vec3(0, 1, 0)));
    for (size_t k = 0; k < lights.size(); ++k) {
      lights[k].position = pivot + turn * (base[k].position - pivot);
      lights[k].direction = turn * base[k].direction;
    }
    auto tf = Clock::now();
    const Frame f = run->render(lights, cam, size.x, size.y);
    ms_per_frame.push_back(1e3 * seconds_since(tf));
    checksum += f.image.rgb[0];
    if (frame == 99) mib100 = resident_mib();
  }
  const double mib_last = resident_mib();
  const std::vector<double> first(ms_per_frame.begin(), ms_per_frame.begin() + 100), last(ms_per_frame.end() - 100, ms_per_frame.end());
  const double m_first = median_of(first), m_last = median_of(last);
  std::printf("frame ms: median %.3f, fastest %.3f, slowest %.3f (frame %zu)\n", median_of(ms_per_frame),
              *std::min_element(ms_per_frame.begin(), ms_per_frame.end()), *std::max_element(ms_per_frame.begin(), ms_per_frame.end()),
              size_t(std::max_element(ms_per_frame.begin(), ms_per_frame.end()) - ms_per_frame.begin()));
  // The fastest of each hundred too: on a machine shared with other work the medians move with the
  // load, the fastest frames much less (what the frame itself costs).
  const double f_first = *std::min_element(first.begin(), first.end()), f_last = *std::min_element(last.begin(), last.end());
  std::printf("first 100 frames: median %.3f ms, mean %.3f, fastest %.3f; last 100: median %.3f ms, mean %.3f, fastest %.3f; last / first: medians %.3f, fastest %.3f\n",
              m_first, std::accumulate(first.begin(), first.end(), 0.0) / 100.0, f_first, m_last,
              std::accumulate(last.begin(), last.end(), 0.0) / 100.0, f_last, m_first > 0.0 ? m_last / m_first : 0.0,
              f_first > 0.0 ? f_last / f_first : 0.0);
  // The trend between: the median of each tenth of the run (the light goes round once, so the
  // tenths differ by where it is; the first and last hundred above are at the same places).
  std::printf("median ms per tenth of the run:");
  for (uint32_t t = 0; t < 10; ++t)
    std::printf(" %.2f", median_of(std::vector<double>(ms_per_frame.begin() + t * frames / 10, ms_per_frame.begin() + (t + 1) * frames / 10)));
  std::printf("\n");
  std::printf("load average at the end: %s\n", [] {
    std::ifstream in("/proc/loadavg");
    std::string a, b, c;
    in >> a >> b >> c;
    return a + " " + b + " " + c;
  }().c_str());
  std::printf("resident memory: %.1f MiB after frame 100, %.1f MiB after frame %u (%+.2f MiB)%s\n", mib100, mib_last, frames, mib_last - mib100,
              std::isfinite(checksum) ? "" : "; a frame was not finite");
  return 0;
}

}  // namespace radiosity::cli
