// order.cpp - the patch order of the compressed texture (paper 2.2, reordering): Morton order of the
// patch centres, or the similarity order, a greedy chain over random projections of S's rows and columns.
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <immintrin.h>

#include <algorithm>
#include <chrono>
#include <cassert>
#include <cmath>
#include <cstring>
#include <numeric>

#include "stages/progress.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/compression.hpp"

namespace radiosity {

// =============================================================================================
// Reordering
// =============================================================================================

namespace {

// Interleaves the low 10 bits of x, y, z (x lowest).
uint32_t morton3(uint32_t x, uint32_t y, uint32_t z) {
  auto spread = [](uint32_t v) {
    v &= 0x3FF;
    v = (v | v << 16) & 0x030000FF;
    v = (v | v << 8) & 0x0300F00F;
    v = (v | v << 4) & 0x030C30C3;
    v = (v | v << 2) & 0x09249249;
    return v;
  };
  return spread(x) | spread(y) << 1 | spread(z) << 2;
}

std::vector<uint32_t> morton_order(const Patches& patches) {
  const uint32_t n = uint32_t(patches.size());
  const VoxelGrid& g = patches.grid;
  const glm::vec3 extent = glm::vec3(g.dims) * g.cell;
  std::vector<std::pair<uint32_t, uint32_t>> keys(n);
  for (uint32_t i = 0; i < n; ++i) {
    const glm::vec3 q = glm::clamp((patches.center[i] - g.origin) / extent, 0.0f, 1.0f) * 1023.0f;
    keys[i] = {morton3(uint32_t(q.x), uint32_t(q.y), uint32_t(q.z)), i};
  }
  std::sort(keys.begin(), keys.end());
  std::vector<uint32_t> perm(n);
  for (uint32_t i = 0; i < n; ++i) perm[i] = keys[i].second;
  return perm;
}

using compression::kFeatures;

struct Features {
  std::vector<float> v;  // n x kFeatures
  const float* operator[](uint32_t i) const { return v.data() + size_t(i) * kFeatures; }
};

float distance(const float* a, const float* b) {
  float s = 0.0f;
  for (int k = 0; k < kFeatures; ++k) s += (a[k] - b[k]) * (a[k] - b[k]);
  return std::sqrt(s);
}

// Sum of a * s over j, vectorised (target_clones: AVX-512, AVX2 or SSE2 at load time); integers,
// so exact and the same on every CPU (compression.hpp).
__attribute__((target_clones("avx512f", "avx2", "default"))) int32_t dot_signs(const int32_t* a, const int32_t* s, uint32_t n) {
  int32_t sum = 0;
#pragma omp simd reduction(+ : sum)
  for (uint32_t j = 0; j < n; ++j) sum += a[j] * s[j];
  return sum;
}

}  // namespace

// Patch i's row and column of codes (all channels summed), projected on kFeatures random +-1
// directions (Johnson-Lindenstrauss: distances between rows are kept up to a small factor), so a
// comparison costs kFeatures operations instead of 2n.
std::vector<int32_t> compression::projection_signs(uint32_t n, uint64_t seed) {
  // Random signs, one bit each: sign(j, k) for column/row j and direction k, as +-1 tables per
  // direction (k < half for rows, k >= half for columns) so the sums vectorise.
  std::vector<uint64_t> bits(n);
  Rng rng(seed * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull);
  for (uint32_t j = 0; j < n; ++j) bits[j] = rng.next();
  std::vector<int32_t> sign(size_t(kFeatures) * n);
  for (int k = 0; k < kFeatures; ++k)
    for (uint32_t j = 0; j < n; ++j) sign[size_t(k) * n + j] = (bits[j] >> k & 1) ? 1 : -1;
  return sign;
}

void compression::project_row(const uint8_t* const codes[3], uint32_t n, const std::vector<int32_t>& sign, float* out) {
  std::vector<int32_t> row(n);
  for (uint32_t j = 0; j < n; ++j) row[j] = int32_t(codes[0][j] + codes[1][j] + codes[2][j]);
  for (int k = 0; k < kFeatures / 2; ++k) out[k] = float(dot_signs(row.data(), &sign[size_t(k) * n], n));
}

void compression::project_columns(const uint8_t* const codes[3], std::span<const uint32_t> rows, uint32_t n,
                                  const std::vector<int32_t>& sign, int32_t* out) {
  // Row by row (contiguous reads, not n strided ones), each thread owning a range of columns; in
  // 32-bit integers, exact in any row order up to 2.8 M patches (float would be only while every
  // partial sum stays below 2^24: 21,900 patches).
  const int half = kFeatures / 2;
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 256), [&](const tbb::blocked_range<uint32_t>& r) {
    const uint32_t lo = r.begin(), w = r.end() - r.begin();
    std::vector<int32_t> acc(size_t(half) * w, 0), col(w);
    for (size_t q = 0; q < w; ++q)
      for (int k = 0; k < half; ++k) acc[size_t(k) * w + q] = out[size_t(lo + q) * half + k];
    for (size_t rr = 0; rr < rows.size(); ++rr) {
      const uint32_t j = rows[rr];
      const size_t base = rr * n + lo;
      for (uint32_t q = 0; q < w; ++q) col[q] = int32_t(codes[0][base + q] + codes[1][base + q] + codes[2][base + q]);
      for (int k = 0; k < half; ++k) {
        const int32_t s = sign[size_t(half + k) * n + j];
        int32_t* a = &acc[size_t(k) * w];
#pragma omp simd
        for (uint32_t q = 0; q < w; ++q) a[q] += s * col[q];
      }
    }
    for (uint32_t q = 0; q < w; ++q)
      for (int k = 0; k < half; ++k) out[size_t(lo + q) * half + k] = acc[size_t(k) * w + q];
  });
}

namespace {

Features project(const std::vector<uint8_t> codes[3], uint32_t n, uint64_t seed) {
  const int half = kFeatures / 2;
  const std::vector<int32_t> sign = compression::projection_signs(n, seed);
  Features f;
  f.v.assign(size_t(n) * kFeatures, 0.0f);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 8), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      const size_t base = size_t(i) * n;
      const uint8_t* row[3] = {&codes[0][base], &codes[1][base], &codes[2][base]};
      compression::project_row(row, n, sign, f.v.data() + size_t(i) * kFeatures);
    }
  });
  std::vector<int32_t> cols(size_t(n) * half, 0);
  std::vector<uint32_t> all(n);
  std::iota(all.begin(), all.end(), 0u);
  const uint8_t* planes[3] = {codes[0].data(), codes[1].data(), codes[2].data()};
  compression::project_columns(planes, all, n, sign, cols.data());
  for (uint32_t i = 0; i < n; ++i)
    for (int k = 0; k < half; ++k) f.v[size_t(i) * kFeatures + half + k] = float(cols[size_t(i) * half + k]);
  return f;
}

// Greedy nearest-neighbour chain (the authors' rule, but on projected features: O(n^2 d), not n^3),
// from the patch farthest from the mean; then 2-opt on the open path with 8-nearest-neighbour
// candidate lists (Johnson & McGeoch 1997, "The TSP: a case study in local optimization").
std::vector<uint32_t> order_by_features(Features f, uint32_t n) {
  // The projections' sums are integers (exact in any order, compression.hpp); scaled here, as
  // 1 / sqrt(n) keeps distances between rows of different sizes comparable.
  const float norm = 1.0f / std::sqrt(float(n));
  for (float& x : f.v) x *= norm;
  std::vector<uint32_t> path;
  path.reserve(n);
  {
    std::vector<float> mean(kFeatures, 0.0f);
    for (uint32_t i = 0; i < n; ++i)
      for (int k = 0; k < kFeatures; ++k) mean[k] += f[i][k] / float(n);
    uint32_t start = 0;
    float far = -1.0f;
    for (uint32_t i = 0; i < n; ++i) {
      const float d = distance(f[i], mean.data());
      if (d > far) far = d, start = i;
    }
    // Unvisited patches kept compact: features copied in a dense array, removed by swapping.
    std::vector<uint32_t> left(n);
    std::iota(left.begin(), left.end(), 0u);
    std::vector<float> feat(f.v);
    auto remove = [&](size_t at) {
      const size_t last = left.size() - 1;
      left[at] = left[last];
      std::memcpy(&feat[at * kFeatures], &feat[last * kFeatures], kFeatures * sizeof(float));
      left.pop_back();
    };
    size_t at = start;
    uint32_t current = start;
    remove(at);
    path.push_back(current);
    while (!left.empty()) {
      const float* c = f[current];
      struct Best { float d; size_t at; };
      Best best = tbb::parallel_reduce(
          tbb::blocked_range<size_t>(0, left.size(), 512), Best{INFINITY, 0},
          [&](const tbb::blocked_range<size_t>& r, Best b) {
            for (size_t k = r.begin(); k != r.end(); ++k) {
              const float* x = &feat[k * kFeatures];
              float s = 0.0f;
              for (int q = 0; q < kFeatures; ++q) s += (x[q] - c[q]) * (x[q] - c[q]);
              if (s < b.d || (s == b.d && left[k] < left[b.at])) b = {s, k};
            }
            return b;
          },
          [&](Best a, Best b) { return b.d < a.d || (b.d == a.d && left[b.at] < left[a.at]) ? b : a; });
      current = left[best.at];
      remove(best.at);
      path.push_back(current);
    }
  }

  // Candidate lists: the 8 nearest patches of each.
  constexpr int kNear = 8;
  std::vector<uint32_t> near(size_t(n) * kNear, 0);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    std::vector<std::pair<float, uint32_t>> d(n);
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      for (uint32_t j = 0; j < n; ++j) d[j] = {j == i ? INFINITY : distance(f[i], f[j]), j};
      const int k = std::min<int>(kNear, int(n) - 1);
      std::partial_sort(d.begin(), d.begin() + k, d.end());
      for (int q = 0; q < kNear; ++q) near[size_t(i) * kNear + q] = d[std::min(q, std::max(k - 1, 0))].second;
    }
  });
  std::vector<uint32_t> pos(n);
  for (uint32_t k = 0; k < n; ++k) pos[path[k]] = k;
  auto dist = [&](uint32_t a, uint32_t b) { return distance(f[a], f[b]); };
  for (int pass = 0; pass < 20; ++pass) {
    bool improved = false;
    for (uint32_t i = 0; i + 1 < n; ++i) {
      const uint32_t a = path[i], b = path[i + 1];
      for (int q = 0; q < kNear; ++q) {
        const uint32_t c = near[size_t(a) * kNear + q];
        const uint32_t j = pos[c];
        if (j == i || j == i + 1) continue;
        uint32_t lo, hi;  // reverse path[lo..hi]
        float gain;
        if (j > i + 1) {  // ... a b ... c d ...  ->  ... a c ... b d ...
          const float dcd = j + 1 < n ? dist(c, path[j + 1]) : 0.0f, dbd = j + 1 < n ? dist(b, path[j + 1]) : 0.0f;
          gain = dist(a, b) + dcd - dist(a, c) - dbd;
          lo = i + 1, hi = j;
        } else {  // j < i:  ... c d ... a b ...  ->  ... c a ... d b ...
          const uint32_t d = path[j + 1];
          gain = dist(c, d) + dist(a, b) - dist(c, a) - dist(d, b);
          lo = j + 1, hi = i;
        }
        if (gain > 1e-6f) {
          std::reverse(path.begin() + lo, path.begin() + hi + 1);
          for (uint32_t k = lo; k <= hi; ++k) pos[path[k]] = k;
          improved = true;
          break;
        }
      }
    }
    if (!improved) break;
  }
  return path;
}

}  // namespace

std::vector<uint32_t> compression::similarity_order(std::vector<float> features, uint32_t n) {
  assert(features.size() == size_t(n) * kFeatures);
  return order_by_features(Features{std::move(features)}, n);
}

std::vector<uint32_t> reorder(const std::vector<uint8_t> codes[3], uint32_t n, const Patches& patches, Order order,
                              uint64_t seed) {
  switch (order) {
    case Order::kMorton: return morton_order(patches);
    case Order::kSimilarity: return n > 2 ? order_by_features(project(codes, n, seed), n) : morton_order(patches);
    case Order::kNone: break;
  }
  std::vector<uint32_t> perm(n);
  std::iota(perm.begin(), perm.end(), 0u);
  return perm;
}

}  // namespace radiosity
