// form_factors.cpp - paper 3.1 step 2: the form factors between patches by cosine-weighted ray
// casting from each patch (Embree visibility), symmetrised and scaled to their row sums.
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
#include "stages/transport.hpp"

namespace radiosity {

// =============================================================================================
// Stage 2: form factors (paper 3.1 step 2)
// =============================================================================================


void cosine_rays(const Patches& patches, uint32_t i, uint32_t s, float eps, Rng& rng, std::vector<uint32_t>& perm, std::vector<Ray>& out,
                 std::vector<float>* cosines) {
  const uint32_t count = s * s;
  const float inv_rays = 1.0f / float(count);
  perm.resize(count);
  out.resize(count);
  if (cosines) cosines->resize(count);
  for (uint32_t k = 0; k < count; ++k) perm[k] = k;
  for (uint32_t k = count - 1; k > 0; --k) std::swap(perm[k], perm[rng.next() % (k + 1)]);
  for (uint32_t k = 0; k < count; ++k) {
    glm::vec3 o, nn, t, b;
    patches.sample(i, (float(k) + rng.uniform()) * inv_rays, rng.uniform(), o, nn);
    basis(nn, t, b);
    const uint32_t a = perm[k] / s, c = perm[k] % s;
    // Concentric map of the jittered stratum to the disk (Shirley & Chiu 1997), lifted to the
    // hemisphere: directions with density cos(theta) / pi (Malley's method).
    float u = 2.0f * (a + rng.uniform()) / s - 1.0f, v = 2.0f * (c + rng.uniform()) / s - 1.0f;
    float rad, phi;
    if (u == 0.0f && v == 0.0f) rad = 0.0f, phi = 0.0f;
    else if (std::abs(u) > std::abs(v)) rad = u, phi = 0.78539816f * (v / u);
    else rad = v, phi = 1.57079633f - 0.78539816f * (u / v);
    float x = rad * std::cos(phi), y = rad * std::sin(phi);
    float z = std::sqrt(std::max(0.0f, 1.0f - x * x - y * y));
    out[k] = Ray{o, x * t + y * b + z * nn, eps, 1e30f};
    if (cosines) (*cosines)[k] = z;
  }
}

uint64_t FormFactors::key() const {
  uint64_t h = 0xcbf29ce484222325ull;
  auto add = [&](const void* p, size_t bytes) {
    for (size_t k = 0; k < bytes; ++k) h = (h ^ static_cast<const uint8_t*>(p)[k]) * 0x100000001b3ull;
  };
  const size_t size = f.size();
  add(&n, 4), add(&rays, 8), add(&rays_back, 8), add(&size, sizeof size);
  for (size_t k = 0; k < 64 && size; ++k) add(&f[(k * size) / 64 + (k * 7919) % std::max<size_t>(1, size / 64)], 4);
  return h;
}

uint32_t form_factor_strata(uint32_t n, const FormFactorOptions& options) {
  const uint32_t wanted = options.rays_per_patch ? options.rays_per_patch : std::max(1024u, 4 * n);
  return std::max(1u, uint32_t(std::ceil(std::sqrt(double(wanted)))));
}

uint64_t form_factor_row(const Patches& patches, const RayScene& rays, uint32_t i, uint32_t s, uint64_t seed,
                         FormFactorScratch& sc, float* row, float* sky) {
  // Strata (Latin-hypercube pairing): ray k of a patch starts in the k-th of R equal-area strata of
  // the patch's clipped geometry and leaves in direction stratum perm(k) of an s x s grid of the
  // unit square (jittered), warped to the cosine-weighted hemisphere; perm is random per patch.
  // Both the positions and the directions are then stratified, whatever the patch's shape.
  const uint32_t n = uint32_t(patches.size());
  const uint32_t per_patch = s * s;
  const float inv_rays = 1.0f / float(per_patch);
  sc.hits.resize(per_patch);
  sc.counts.assign(n, 0);
  Rng rng(seed ^ 0xF0F0F0F0ull, i);
  cosine_rays(patches, i, s, rays.epsilon(), rng, sc.perm, sc.rays);
  rays.intersect(sc.rays, sc.hits);
  uint64_t nback = 0, escaped = 0;
  for (size_t h = 0; h < per_patch; ++h) {
    const Hit& hit = sc.hits[h];
    if (hit.triangle == UINT32_MAX) {
      ++escaped;
      continue;
    }
    if (!hit.front) {
      ++nback;
      continue;
    }
    uint32_t j = patches.patch_at(hit.triangle, sc.rays[h].origin + hit.t * sc.rays[h].dir);
    if (j != UINT32_MAX) sc.counts[j]++;
  }
  *sky = float(escaped) * inv_rays;
  for (uint32_t j = 0; j < n; ++j) row[j] = float(sc.counts[j]) * inv_rays;
  return nback;
}

double sinkhorn_step(std::span<double> x, std::span<const double> fx, std::span<const double> row_sum) {
  assert(x.size() == fx.size() && x.size() == row_sum.size());
  double worst = 0.0;
  for (size_t i = 0; i < x.size(); ++i) {
    const double current = x[i] * fx[i];
    if (current <= 0.0 || row_sum[i] <= 0.0) continue;  // a row with nothing to scale
    worst = std::max(worst, std::abs(current - row_sum[i]) / row_sum[i]);
    x[i] *= std::sqrt(row_sum[i] / current);
  }
  return worst;
}

double power_step(std::span<double> x, std::span<const double> y) {
  assert(x.size() == y.size());
  double nx = 0.0, ny = 0.0;
  for (size_t i = 0; i < x.size(); ++i) nx += x[i] * x[i], ny += y[i] * y[i];
  if (!(nx > 0.0) || ny == 0.0) return 0.0;  // A x = 0: the root is 0 (x left as it was)
  const double scale = 1.0 / std::sqrt(ny);
  for (size_t i = 0; i < x.size(); ++i) x[i] = y[i] * scale;
  return std::sqrt(ny / nx);
}

FormFactors form_factors(const Patches& patches, const RayScene& rays, const FormFactorOptions& options) {
  const uint32_t n = uint32_t(patches.size());
  FormFactors out;
  out.n = n;
  if (n == 0) return out;
  check_memory(uint64_t(n) * n * sizeof(float), "the form-factor matrix (" + std::to_string(n) + " patches)");
  out.f.assign(size_t(n) * n, 0.0f);
  out.sky.assign(n, 0.0f);

  const uint32_t s = form_factor_strata(n, options);
  const uint32_t per_patch = s * s;
  tbb::enumerable_thread_specific<FormFactorScratch> scratch;
  std::atomic<uint64_t> back{0};
  Progress progress("form factors", n, options.progress);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 1), [&](const tbb::blocked_range<uint32_t>& r) {
    FormFactorScratch& sc = scratch.local();
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      back += form_factor_row(patches, rays, i, s, options.seed, sc, &out.f[size_t(i) * n], &out.sky[i]);
      progress.advance();
    }
  });
  out.rays = uint64_t(per_patch) * n;
  out.rays_back = back;

  out.reciprocal = options.symmetrize;
  if (options.symmetrize) {
    std::vector<double> row_sum(n, 0.0);
    tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
      row_sum[i] = blocked_sum(n, [&](uint32_t j) { return double(out.f[size_t(i) * n + j]); });
    });
    // G_ij = (A_i F_ij + A_j F_ji) / 2, in tiles so that both triangles stay in cache.
    const uint32_t tile = 64;
    std::vector<std::pair<uint32_t, uint32_t>> tiles;
    for (uint32_t bi = 0; bi < n; bi += tile)
      for (uint32_t bj = bi; bj < n; bj += tile) tiles.push_back({bi, bj});
    tbb::parallel_for(size_t(0), tiles.size(), [&](size_t k) {
      auto [bi, bj] = tiles[k];
      for (uint32_t i = bi; i < std::min(n, bi + tile); ++i)
        for (uint32_t j = std::max(bj, i + 1); j < std::min(n, bj + tile); ++j) {
          float& fij = out.f[size_t(i) * n + j];
          float& fji = out.f[size_t(j) * n + i];
          double g = 0.5 * (double(patches.area[i]) * fij + double(patches.area[j]) * fji);
          fij = float(g / patches.area[i]);
          fji = float(g / patches.area[j]);
        }
    });
    // The averaged rows no longer sum to each patch's own estimate r_i of the fraction that does not
    // escape (exact: 1 in a closed room); the reverse estimates of a small patch are the noisy ones.
    // A symmetric diagonal scaling F'_ij = x_i x_j F_ij keeps reciprocity exactly and restores the
    // row sums: symmetric Sinkhorn-Knopp, x_i <- x_i sqrt(r_i / (x_i (F x)_i)) (Knight 2008).
    std::vector<double> x(n, 1.0), fx(n);
    for (int iter = 0; iter < 100; ++iter) {
      tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
        const float* row = &out.f[size_t(i) * n];
        fx[i] = blocked_sum(n, [&](uint32_t j) { return double(row[j]) * x[j]; });
      });
      if (sinkhorn_step(x, fx, row_sum) < 1e-5) break;
    }
    tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
      float* row = &out.f[size_t(i) * n];
      for (uint32_t j = 0; j < n; ++j) row[j] = float(x[i] * x[j] * row[j]);
      const double sum = blocked_sum(n, [&](uint32_t j) { return double(row[j]); });
      if (sum > 1.0)  // float rounding only: keep the bound exact
        for (uint32_t j = 0; j < n; ++j) row[j] = float(row[j] / sum);
    });
  }
  return out;
}

}  // namespace radiosity
