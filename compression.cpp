// compression.cpp - stage 4 of the pipeline (paper 2.2, 3.1 steps 4-6): outliers, log scaling,
// reordering and BC1 encoding of the multi-bounce matrix S; and the CPU product with the result.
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

#include "compression.hpp"
#include "progress.hpp"
#include "radiosity.hpp"
#include "sampling.hpp"

namespace radiosity {

const char* order_name(Order o) {
  switch (o) {
    case Order::kNone: return "none";
    case Order::kMorton: return "morton";
    case Order::kSimilarity: return "similarity";
  }
  return "?";
}

const char* encoder_name(Encoder e) {
  switch (e) {
    case Encoder::kOwn: return "own";
    case Encoder::kStb: return "stb";
    case Encoder::kSquish: return "squish";
  }
  return "?";
}

CompressOptions CompressOptions::paper() {
  CompressOptions o;
  o.shift = 25.0f;
  o.outlier_fraction = 1.0f / 15;
  o.order = Order::kNone;
  o.normalize = false;
  o.row_correction = false;
  o.weight_floor = 1e9f;  // plain RMSE fit
  return o;
}

uint32_t CompressOptions::outliers_for(uint32_t n) const {
  if (outliers_per_row) return std::min(outliers_per_row, n);
  return std::min(n, uint32_t(std::lround(double(n) * outlier_fraction)));
}

float CompressedTransport::decode(int c, uint8_t code) const {
  // Inverse of paper eq. (5): v = max exp(code shift / 255 - shift); code 0 stands for "below range".
  return code == 0 ? 0.0f : max[c] * std::exp(float(code) * shift[c] / 255.0f - shift[c]);
}

// =============================================================================================
// BC1 codec
// =============================================================================================

namespace {

inline uint32_t color0(uint64_t b) { return uint32_t(b & 0xFFFF); }
inline uint32_t color1(uint64_t b) { return uint32_t(b >> 16 & 0xFFFF); }

void expand565(uint32_t c, int out[3]) {
  const int r = int(c >> 11 & 31), g = int(c >> 5 & 63), b = int(c & 31);
  out[0] = r << 3 | r >> 2;
  out[1] = g << 2 | g >> 4;
  out[2] = b << 3 | b >> 2;
}

uint32_t pack565(int r5, int g6, int b5) { return uint32_t(r5 << 11 | g6 << 5 | b5); }

}  // namespace

void bc1_palette(uint64_t block, uint8_t palette[4][3]) {
  int c0[3], c1[3];
  expand565(color0(block), c0);
  expand565(color1(block), c1);
  const bool four = color0(block) > color1(block);
  for (int c = 0; c < 3; ++c) {
    palette[0][c] = uint8_t(c0[c]);
    palette[1][c] = uint8_t(c1[c]);
    if (four) {
      // llvmpipe (Mesa 22.3) rounding: arithmetic shift of the signed difference.
      palette[2][c] = uint8_t(c0[c] + ((85 * (c1[c] - c0[c])) >> 8));
      palette[3][c] = uint8_t(c0[c] + ((170 * (c1[c] - c0[c])) >> 8));
    } else {
      palette[2][c] = uint8_t((c0[c] + c1[c]) / 2);
      palette[3][c] = 0;
    }
  }
}

void bc1_decode(uint64_t block, uint8_t texels[16][3]) {
  uint8_t palette[4][3];
  bc1_palette(block, palette);
  const uint32_t indices = uint32_t(block >> 32);
  for (int k = 0; k < 16; ++k) std::memcpy(texels[k], palette[indices >> (2 * k) & 3], 3);
}

uint64_t bc1_force_four_colour(uint64_t block) {
  const uint32_t a = color0(block), b = color1(block);
  uint32_t indices = uint32_t(block >> 32);
  if (a > b) return block;
  if (a < b) {
    // Swap the endpoints; indices 0<->1 and 2<->3 (flip the low bit of each 2-bit index).
    indices ^= 0x55555555u;
    return uint64_t(indices) << 32 | uint64_t(a) << 16 | b;
  }
  // Equal endpoints: every texel is that colour. Keep it as colour0 and move colour1 below it (or,
  // for black, use black as colour1 and raise colour0), then point all texels at the exact one.
  if (a > 0) return uint64_t(0x00000000u) << 32 | uint64_t(a - 1) << 16 | a;          // index 0 = a
  return uint64_t(0x55555555u) << 32 | uint64_t(0) << 16 | 1u;                       // index 1 = 0
}

namespace {

// Weighted squared error of the best palette entry for each texel; fills the indices.
float block_error(const uint8_t t[16][3], const float w[16], uint64_t block, uint32_t* indices_out) {
  uint8_t pal[4][3];
  bc1_palette(block, pal);
  float total = 0.0f;
  uint32_t indices = 0;
  for (int k = 0; k < 16; ++k) {
    int best = INT32_MAX, bi = 0;
    for (int p = 0; p < 4; ++p) {
      const int dr = int(t[k][0]) - pal[p][0], dg = int(t[k][1]) - pal[p][1], db = int(t[k][2]) - pal[p][2];
      const int e = dr * dr + dg * dg + db * db;
      if (e < best) best = e, bi = p;
    }
    total += w[k] * float(best);
    indices |= uint32_t(bi) << (2 * k);
  }
  *indices_out = indices;
  return total;
}

// A candidate pair of endpoints (5/6/5-bit components) as a 4-colour block with its best indices.
struct Candidate {
  uint64_t block = 0;
  float error = INFINITY;
};

Candidate evaluate(const uint8_t t[16][3], const float w[16], const int e0[3], const int e1[3]) {
  uint32_t a = pack565(e0[0], e0[1], e0[2]), b = pack565(e1[0], e1[1], e1[2]);
  if (a < b) std::swap(a, b);
  Candidate c;
  uint64_t block = uint64_t(b) << 16 | a;
  if (a == b) block = bc1_force_four_colour(block);
  uint32_t indices = 0;
  c.error = block_error(t, w, block, &indices);
  c.block = (block & 0xFFFFFFFFull) | uint64_t(indices) << 32;
  return c;
}

const int kMax[3] = {31, 63, 31};

int quantize(float v, int c) { return std::clamp(int(std::lround(v * kMax[c] / 255.0f)), 0, kMax[c]); }

}  // namespace

// Our encoder: endpoints on the principal axis of the 16 colours, then least-squares refinement of
// the endpoints for the chosen indices (as in Waveren, "Real-Time DXT Compression", 2006, and stb_dxt),
// then a greedy +-1 search on each endpoint component, every candidate scored with the exact
// llvmpipe palette. Texel k's squared error counts w[k] times (all ones: plain RMSE).
static uint64_t bc1_encode_own(const uint8_t t[16][3], const float w[16]) {
  float wsum = 0.0f;
  for (int k = 0; k < 16; ++k) wsum += w[k];
  if (!(wsum > 0.0f)) return bc1_force_four_colour(0);
  float mean[3] = {0, 0, 0};
  for (int k = 0; k < 16; ++k)
    for (int c = 0; c < 3; ++c) mean[c] += w[k] * t[k][c] / wsum;
  float cov[6] = {0, 0, 0, 0, 0, 0};  // xx xy xz yy yz zz
  for (int k = 0; k < 16; ++k) {
    const float d[3] = {t[k][0] - mean[0], t[k][1] - mean[1], t[k][2] - mean[2]};
    cov[0] += w[k] * d[0] * d[0], cov[1] += w[k] * d[0] * d[1], cov[2] += w[k] * d[0] * d[2];
    cov[3] += w[k] * d[1] * d[1], cov[4] += w[k] * d[1] * d[2], cov[5] += w[k] * d[2] * d[2];
  }
  // Principal axis by power iteration, started from the axis of largest variance.
  float axis[3] = {cov[0] >= cov[3] && cov[0] >= cov[5] ? 1.0f : 0.0f, cov[3] > cov[0] && cov[3] >= cov[5] ? 1.0f : 0.0f,
                   cov[5] > cov[0] && cov[5] > cov[3] ? 1.0f : 0.0f};
  for (int it = 0; it < 8; ++it) {
    const float x = cov[0] * axis[0] + cov[1] * axis[1] + cov[2] * axis[2];
    const float y = cov[1] * axis[0] + cov[3] * axis[1] + cov[4] * axis[2];
    const float z = cov[2] * axis[0] + cov[4] * axis[1] + cov[5] * axis[2];
    const float len = std::sqrt(x * x + y * y + z * z);
    if (len < 1e-12f) break;
    axis[0] = x / len, axis[1] = y / len, axis[2] = z / len;
  }
  float lo = INFINITY, hi = -INFINITY;
  for (int k = 0; k < 16; ++k) {
    if (w[k] <= 0.0f) continue;
    const float p = (t[k][0] - mean[0]) * axis[0] + (t[k][1] - mean[1]) * axis[1] + (t[k][2] - mean[2]) * axis[2];
    lo = std::min(lo, p), hi = std::max(hi, p);
  }
  int e0[3], e1[3];
  for (int c = 0; c < 3; ++c) {
    e0[c] = quantize(mean[c] + hi * axis[c], c);
    e1[c] = quantize(mean[c] + lo * axis[c], c);
  }
  Candidate best = evaluate(t, w, e0, e1);

  // Least squares: with weights a = (1, 0, 2/3, 1/3) of colour0 for indices 0..3, minimise
  // sum w |a c0 + (1 - a) c1 - t|^2 over c0, c1 per channel (2 x 2 normal equations).
  for (int iter = 0; iter < 2 && best.error > 0; ++iter) {
    static const float share[4] = {1.0f, 0.0f, 2.0f / 3.0f, 1.0f / 3.0f};
    float aa = 0, ab = 0, bb = 0, at[3] = {0, 0, 0}, bt[3] = {0, 0, 0};
    const uint32_t indices = uint32_t(best.block >> 32);
    for (int k = 0; k < 16; ++k) {
      const float a = share[indices >> (2 * k) & 3], b = 1.0f - a;
      aa += w[k] * a * a, ab += w[k] * a * b, bb += w[k] * b * b;
      for (int c = 0; c < 3; ++c) at[c] += w[k] * a * t[k][c], bt[c] += w[k] * b * t[k][c];
    }
    const float det = aa * bb - ab * ab;
    if (std::abs(det) < 1e-6f * (aa + bb) * (aa + bb)) break;
    for (int c = 0; c < 3; ++c) {
      e0[c] = quantize((at[c] * bb - bt[c] * ab) / det, c);
      e1[c] = quantize((bt[c] * aa - at[c] * ab) / det, c);
    }
    const Candidate next = evaluate(t, w, e0, e1);
    if (next.error >= best.error) break;
    best = next;
  }

  // Greedy search: move each endpoint component by one step while that lowers the error.
  int b0[3], b1[3];
  {
    int c0[3], c1[3];
    expand565(color0(best.block), c0);
    expand565(color1(best.block), c1);
    for (int c = 0; c < 3; ++c) b0[c] = quantize(float(c0[c]), c), b1[c] = quantize(float(c1[c]), c);
  }
  for (int round = 0; round < 2 && best.error > 0; ++round) {
    bool improved = false;
    for (int which = 0; which < 2; ++which)
      for (int c = 0; c < 3; ++c)
        for (int step : {-1, 1}) {
          int* e = which ? b1 : b0;
          const int old = e[c];
          e[c] = std::clamp(old + step, 0, kMax[c]);
          const Candidate next = evaluate(t, w, b0, b1);
          if (next.error < best.error) {
            best = next;
            improved = true;
          } else {
            e[c] = old;
          }
        }
    if (!improved) break;
  }
  return best.block;
}

uint64_t bc1_encode(const uint8_t texels[16][3], Encoder encoder, const float* weights) {
  switch (encoder) {
    case Encoder::kStb: return bc1_encode_stb(texels);
    case Encoder::kSquish: return bc1_encode_squish(texels);
    case Encoder::kOwn: break;
  }
  static const float kOnes[16] = {1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1};
  return bc1_encode_own(texels, weights ? weights : kOnes);
}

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

// =============================================================================================
// The compression stage
// =============================================================================================

compression::RowPart compression::split_row(const float* const s[3], uint32_t n, uint32_t k, std::span<const glm::vec3> column_scale,
                                             const CompressOptions& options, std::vector<std::pair<float, uint32_t>>& v) {
  RowPart part;
  // 1. Outliers: the k largest entries of the row (sum of channels), kept exactly, sorted by column.
  if (k > 0) {
    v.resize(n);
    for (uint32_t j = 0; j < n; ++j) v[j] = {s[0][j] + s[1][j] + s[2][j], j};
    // Largest first; ties by column, so the choice does not depend on the sort's internals.
    auto larger = [](const auto& a, const auto& b) { return a.first != b.first ? a.first > b.first : a.second < b.second; };
    std::nth_element(v.begin(), v.begin() + (k - 1), v.end(), larger);
    for (uint32_t q = 0; q < k; ++q)
      if (v[q].first > 0.0f) part.outlier_col.push_back(v[q].second);
    std::sort(part.outlier_col.begin(), part.outlier_col.end());
  }
  part.outlier_value.resize(part.outlier_col.size());
  for (size_t q = 0; q < part.outlier_col.size(); ++q) {
    const uint32_t j = part.outlier_col[q];
    part.outlier_value[q] = {s[0][j], s[1][j], s[2][j]};
  }
  // The row's entries that are not outliers, in column order (the outliers are sorted).
  auto each_kept = [&](auto&& fn) {
    uint32_t j0 = 0;
    for (size_t q = 0; q <= part.outlier_col.size(); ++q) {
      const uint32_t j1 = q < part.outlier_col.size() ? part.outlier_col[q] : n;
      for (uint32_t j = j0; j < j1; ++j) fn(j);
      j0 = j1 + 1;
    }
  };
  // 2. The row factor: the row's largest entry after dividing each column by its albedo (see compress).
  if (options.normalize) {
    float m = 0.0f;
    each_kept([&](uint32_t j) {
      for (int c = 0; c < 3; ++c) m = std::max(m, s[c][j] / column_scale[j][c]);
    });
    part.row_max = m > 0.0f ? m : 1.0f;
  }
  each_kept([&](uint32_t j) {
    for (int c = 0; c < 3; ++c) {
      part.channel_max[c] = std::max(part.channel_max[c], s[c][j] / (column_scale[j][c] * part.row_max));
      part.exact[c] += s[c][j];
    }
  });
  return part;
}

void compression::log_codes(const float* const s[3], uint32_t n, const RowPart& part, std::span<const glm::vec3> column_scale,
                            const float max[3], const float shift[3], uint8_t* const codes[3]) {
  for (int c = 0; c < 3; ++c) {
    const float scale = 255.0f / shift[c], inv_max = 1.0f / max[c];
    size_t q = 0;
    for (uint32_t j = 0; j < n; ++j) {
      const bool outlier = q < part.outlier_col.size() && part.outlier_col[q] == j;
      q += outlier;
      const float v = outlier ? 0.0f : s[c][j] / (column_scale[j][c] * part.row_max);
      const float x = v > 0.0f ? (std::log(v * inv_max) + shift[c]) * scale : 0.0f;
      codes[c][j] = uint8_t(std::clamp(std::lround(x), 0l, 255l));
    }
  }
}

double compression::finish_block_row(const CompressedTransport& out, std::span<const uint32_t> texture_index, uint32_t by,
                                     TextureRow rows[4], const CompressOptions& options, uint64_t* blocks, glm::vec3* row_scale) {
  const uint32_t n = out.n, nb = out.padded / 4;
  double acc = 0.0;
  // 5. BC1 blocks of the permuted, zero-padded texture.
  {
    uint8_t tex[16][3], dec[16][3];
    for (uint32_t bx = 0; bx < nb; ++bx) {
      for (int y = 0; y < 4; ++y)
        for (int x = 0; x < 4; ++x) {
          const uint32_t b = 4 * bx + x;
          for (int c = 0; c < 3; ++c) tex[4 * y + x][c] = rows[y].codes[c] && b < n ? rows[y].codes[c][b] : 0;
        }
      // Weight each texel by its squared linear value relative to the block's largest (an error
      // of one code costs v x shift / 255 in linear terms), plus a floor so that small values
      // are not ignored.
      float w[16];
      int top = 0;
      for (int q = 0; q < 16; ++q) top = std::max({top, int(tex[q][0]), int(tex[q][1]), int(tex[q][2])});
      if (top == 0) {  // all zero (patches that do not see each other): exact, as the encoder would give
        blocks[bx] = bc1_force_four_colour(0);
        continue;
      }
      for (int q = 0; q < 16; ++q) {
        const int m = std::max({int(tex[q][0]), int(tex[q][1]), int(tex[q][2])});
        w[q] = std::exp(2.0f * float(m - top) * options.shift / 255.0f) + options.weight_floor;
      }
      const uint64_t block = bc1_encode(tex, options.encoder, options.weight_floor < 1e3f ? w : nullptr);
      blocks[bx] = block;
      bc1_decode(block, dec);
      for (int q = 0; q < 16; ++q)
        for (int c = 0; c < 3; ++c) acc += double(int(dec[q][c]) - int(tex[q][c])) * (int(dec[q][c]) - int(tex[q][c]));
    }
  }

  // 6. Row factors: r_i, times (with row correction) the ratio of the exact sum of the row's texture
  // part to its decoded sum, so that each row's product with uniform light is exact.
  for (int r = 0; r < 4; ++r)
    if (4 * by + r < n) row_scale[r] = glm::vec3(rows[r].part->row_max);
  if (options.row_correction) {
    float lut[3][256];
    for (int c = 0; c < 3; ++c)
      for (int v = 0; v < 256; ++v) lut[c][v] = out.decode(c, uint8_t(v));
    // Outlier positions are made exact below, so they stay out of the texture's row sum.
    std::vector<uint8_t> outlier(size_t(4) * out.padded, 0);
    for (int r = 0; r < 4; ++r)
      if (4 * by + r < n)
        for (uint32_t j : rows[r].part->outlier_col) outlier[size_t(r) * out.padded + texture_index[j]] = 1;
    glm::dvec3 decoded[4] = {glm::dvec3(0.0), glm::dvec3(0.0), glm::dvec3(0.0), glm::dvec3(0.0)};
    uint8_t dec[16][3];
    for (uint32_t bx = 0; bx < nb; ++bx) {
      bc1_decode(blocks[bx], dec);
      for (int q = 0; q < 16; ++q) {
        const uint32_t a = 4 * by + (q >> 2), b = 4 * bx + (q & 3);
        if (a < n && b < n && !outlier[size_t(q >> 2) * out.padded + b])
          decoded[q >> 2] += glm::dvec3(glm::vec3(lut[0][dec[q][0]], lut[1][dec[q][1]], lut[2][dec[q][2]]) *
                                        out.column_scale[out.perm[b]]);
      }
    }
    for (int r = 0; r < 4; ++r) {
      if (4 * by + r >= n) continue;
      for (int c = 0; c < 3; ++c) {
        const double exact = rows[r].part->exact[c];
        if (decoded[r][c] > 0.0 && exact > 0.0) row_scale[r][c] = float(exact / decoded[r][c]);
      }
    }
  }
  // 7. Outliers as residuals (outlier rule 2): the product adds each outlier on top of the decoded
  // texel at its position, which BC1 rarely decodes to exactly zero (a block's smallest palette entry
  // is shared by its neighbours). Storing the exact entry minus that texel's contribution makes
  // texture + outlier = S_ij exactly at every outlier position.
  for (int r = 0; r < 4; ++r) {
    if (4 * by + r >= n) continue;
    RowPart& part = *rows[r].part;
    uint8_t dec[16][3];
    uint32_t decoded_bx = UINT32_MAX;
    for (size_t q = 0; q < part.outlier_col.size(); ++q) {
      const uint32_t j = part.outlier_col[q], b = texture_index[j];
      if (b / 4 != decoded_bx) {
        decoded_bx = b / 4;
        bc1_decode(blocks[decoded_bx], dec);
      }
      const int texel = 4 * r + int(b % 4);
      for (int c = 0; c < 3; ++c) part.outlier_value[q][c] -= row_scale[r][c] * out.column_scale[j][c] * out.decode(c, dec[texel][c]);
    }
  }
  return acc;
}

CompressedTransport compression::begin(uint32_t n, uint32_t bounces, const Patches& patches, const CompressOptions& options) {
  CompressedTransport out;
  out.n = n;
  out.padded = (n + 3) & ~3u;
  out.bounces = bounces;
  out.order = options.order;
  out.encoder = options.encoder;
  out.outliers_per_row = options.outliers_for(n);
  // 2. Normalisation (ours): dividing column j by the albedo of patch j and row i by its largest
  // entry leaves u_ij = S_ij / (rho_j r_i), whose three channels differ only by the multi-bounce
  // colour ((I - A)^-1 F is nearly grey), and whose rows share one range: both help BC1, which fits
  // one line through a block's colours. The factors go back in at product time (x_j rho_j, then
  // times r_i), so they cost 12 bytes a patch and nothing per element.
  out.column_scale.assign(n, glm::vec3(1.0f));
  if (options.normalize)
    for (uint32_t j = 0; j < n; ++j)
      for (int c = 0; c < 3; ++c)
        if (patches.albedo[j][c] > 0.0f) out.column_scale[j][c] = patches.albedo[j][c];
  return out;
}

void compression::set_log_scale(CompressedTransport& out, const float channel_max[3], const CompressOptions& options) {
  for (int c = 0; c < 3; ++c) {
    out.max[c] = channel_max[c] > 0.0f ? channel_max[c] : 1.0f;
    out.shift[c] = options.shift;
  }
}

void compression::finish(CompressedTransport& out, std::vector<RowPart>& parts, double squared_error) {
  const uint32_t n = out.n;
  assert(parts.size() == n);
  out.outlier_begin.assign(n + 1, 0);
  for (uint32_t i = 0; i < n; ++i) out.outlier_begin[i + 1] = out.outlier_begin[i] + uint32_t(parts[i].outlier_col.size());
  out.outlier_col.resize(out.outlier_begin[n]);
  out.outlier_value.resize(out.outlier_begin[n]);
  for (uint32_t i = 0; i < n; ++i) {
    std::copy(parts[i].outlier_col.begin(), parts[i].outlier_col.end(), out.outlier_col.begin() + out.outlier_begin[i]);
    std::copy(parts[i].outlier_value.begin(), parts[i].outlier_value.end(), out.outlier_value.begin() + out.outlier_begin[i]);
    parts[i] = {};
  }
  out.bc1_rmse = std::sqrt(squared_error / (3.0 * double(out.padded) * out.padded));
}

CompressedTransport compress(const Transport& t, const Patches& patches, const CompressOptions& options) {
  assert(t.n == patches.size() && t.n > 0);
  const uint32_t n = t.n;
  const size_t nn = size_t(n) * n;
  CompressedTransport out = compression::begin(n, t.bounces, patches, options);
  const uint32_t k = out.outliers_per_row;
  using Clock = std::chrono::steady_clock;
  auto since = [](Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  // The log codes (3 bytes per element) and the blocks (half a byte) next to the caller's S, and the
  // outliers (16 bytes each) as found and as stored.
  check_memory(uint64_t(3) * nn + nn / 2 + uint64_t(32) * n * k, "compressing the transport matrix (" + std::to_string(n) + " patches)");
  auto t0 = Clock::now();
  Progress progress("compress", uint64_t(out.padded / 4) + 2, options.progress);

  // 1. and 2. row by row: outliers, row factors (compression::split_row).
  std::vector<compression::RowPart> parts(n);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 8), [&](const tbb::blocked_range<uint32_t>& r) {
    std::vector<std::pair<float, uint32_t>> scratch;
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      const float* row[3] = {&t.s[0][size_t(i) * n], &t.s[1][size_t(i) * n], &t.s[2][size_t(i) * n]};
      parts[i] = compression::split_row(row, n, k, out.column_scale, options, scratch);
    }
  });

  // 3. Log scale per channel, paper eq. (5), over what the outliers leave.
  float channel_max[3] = {0, 0, 0};
  for (const auto& p : parts)
    for (int c = 0; c < 3; ++c) channel_max[c] = std::max(channel_max[c], p.channel_max[c]);
  compression::set_log_scale(out, channel_max, options);
  std::vector<uint8_t> codes[3];
  for (auto& c : codes) c.resize(nn);
  tbb::parallel_for(size_t(0), size_t(n), [&](size_t i) {
    const float* row[3] = {&t.s[0][i * n], &t.s[1][i * n], &t.s[2][i * n]};
    uint8_t* code[3] = {&codes[0][i * n], &codes[1][i * n], &codes[2][i * n]};
    compression::log_codes(row, n, parts[i], out.column_scale, out.max, out.shift, code);
  });
  out.seconds_log = since(t0);
  progress.advance();

  // 4. One permutation for rows and columns.
  auto t1 = Clock::now();
  out.perm = reorder(codes, n, patches, options.order, options.seed);
  out.seconds_order = since(t1);
  progress.advance();

  // 5.-7. Block rows of the permuted, zero-padded texture (compression::finish_block_row).
  auto t2 = Clock::now();
  const uint32_t nb = out.padded / 4;
  std::vector<uint32_t> texture_index(n);  // patch -> texture row/column
  for (uint32_t a = 0; a < n; ++a) texture_index[out.perm[a]] = a;
  out.blocks.resize(size_t(nb) * nb);
  out.row_scale.assign(n, glm::vec3(1.0f));
  std::vector<glm::vec3> scale(out.padded, glm::vec3(1.0f));
  const double sq = tbb::parallel_reduce(
      tbb::blocked_range<uint32_t>(0, nb), 0.0,
      [&](const tbb::blocked_range<uint32_t>& r, double acc) {
        std::vector<uint8_t> rows(size_t(12) * n);  // 4 rows x 3 channels in texture column order
        for (uint32_t by = r.begin(); by != r.end(); ++by) {
          compression::TextureRow tr[4];
          for (int y = 0; y < 4; ++y) {
            const uint32_t a = 4 * by + y;
            if (a >= n) continue;
            const size_t i = out.perm[a];
            tr[y].part = &parts[i];
            for (int c = 0; c < 3; ++c) {
              uint8_t* dst = &rows[size_t(3 * y + c) * n];
              const uint8_t* src = &codes[c][i * n];
              for (uint32_t b = 0; b < n; ++b) dst[b] = src[out.perm[b]];
              tr[y].codes[c] = dst;
            }
          }
          acc += compression::finish_block_row(out, texture_index, by, tr, options, &out.blocks[size_t(by) * nb], &scale[size_t(4) * by]);
        }
        progress.advance(r.size());
        return acc;
      },
      std::plus<double>());
  std::copy(scale.begin(), scale.begin() + n, out.row_scale.begin());
  compression::finish(out, parts, sq);  // the outliers, residuals now, in patch rows (CSR)
  out.seconds_encode = since(t2);
  return out;
}

// =============================================================================================
// CPU product with the compressed matrix (paper 3.2 step 3, CPU path)
// =============================================================================================

namespace {

// The decoded linear values of the 4 palette entries for every pair of endpoint components of one
// channel, 4-colour mode (llvmpipe's palette, as bc1_palette), through the channel's log-decode
// table: components (q0, q1) of `bits` bits at [4 (q1 << bits | q0)], the order in which PEXT of a
// block's low 32 bits with the channel's mask gathers them (endpoint 0 is the low half). 32 x 32 or
// 64 x 64 pairs, 16 or 64 kB, written at `out`.
void palette_table(const float* lut, int bits, float* out) {
  const int count = 1 << bits;
  for (int a = 0; a < count; ++a)
    for (int b = 0; b < count; ++b) {
      const int q0 = bits == 6 ? (a << 2 | a >> 4) : (a << 3 | a >> 2), q1 = bits == 6 ? (b << 2 | b >> 4) : (b << 3 | b >> 2);
      float* v = out + 4 * size_t(b << bits | a);
      v[0] = lut[q0];
      v[1] = lut[q1];
      v[2] = lut[q0 + ((85 * (q1 - q0)) >> 8)];
      v[3] = lut[q0 + ((170 * (q1 - q0)) >> 8)];
    }
}

// A block's bits of each channel's endpoint pair: the masks PEXT takes, and the same by shifts.
constexpr uint64_t kRedBits = 0xF800F800u, kGreenBits = 0x07E007E0u, kBlueBits = 0x001F001Fu;
inline uint32_t red_pair(uint64_t b) { return uint32_t(b >> 11 & 31) | uint32_t(b >> 22 & 31 << 5); }
inline uint32_t green_pair(uint64_t b) { return uint32_t(b >> 5 & 63) | uint32_t(b >> 15 & 63 << 6); }
inline uint32_t blue_pair(uint64_t b) { return uint32_t(b & 31) | uint32_t(b >> 11 & 31 << 5); }
inline bool four_colour(uint64_t b) { return (b & 0xFFFF) > (b >> 16 & 0xFFFF); }

// The three channels' tables in one allocation, ProductTables::palette (red, green, blue; in floats
// from its start), so that one base register with a constant displacement reaches each: the AVX-512
// loop has no register to spare for three table pointers. ProductTables::lut serves the 3-colour
// blocks, which the tables do not cover.
constexpr size_t kRedAt = 0, kGreenAt = kRedAt + 32 * 32 * 4, kBlueAt = kGreenAt + 64 * 64 * 4, kTableFloats = kBlueAt + 32 * 32 * 4;
// The block's palette values, v[c][0..3] per channel.
inline void block_values(uint64_t blk, const ProductTables& t, float v[3][4]) {
  if (four_colour(blk)) {
    std::memcpy(v[0], &t.palette[kRedAt + 4 * red_pair(blk)], 16);
    std::memcpy(v[1], &t.palette[kGreenAt + 4 * green_pair(blk)], 16);
    std::memcpy(v[2], &t.palette[kBlueAt + 4 * blue_pair(blk)], 16);
    return;
  }
  uint8_t pal[4][3];  // 3-colour mode (never written by our encoders; libsquish emits it)
  bc1_palette(blk, pal);
  for (int c = 0; c < 3; ++c)
    for (int p = 0; p < 4; ++p) v[c][p] = p == 3 ? 0.0f : t.lut[256 * c + pal[p][c]];
}

// One block row of the texture times x (xi: x interleaved by block column, see multiply):
// acc[row * 3 + channel]. Blocks [begin, end) of the row; the
// SIMD kernels below hand their 3-colour blocks to this one.
void block_row_product_scalar(const uint64_t* blocks, uint32_t begin, uint32_t end, const ProductTables& lut, const float* xi,
                              float acc[12]) {
  for (uint32_t bx = begin; bx < end; ++bx) {
    float v[3][4];
    block_values(blocks[bx], lut, v);
    const uint32_t idx = uint32_t(blocks[bx] >> 32);
    for (int k = 0; k < 16; ++k) {
      const uint32_t p = idx >> (2 * k) & 3;
      for (int c = 0; c < 3; ++c) acc[3 * (k >> 2) + c] += v[c][p] * xi[12 * bx + 4 * c + (k & 3)];
    }
  }
}

// The same for R block rows at once with AVX-512 (and BMI2, which every AVX-512 CPU has), adding to
// acc[r]: the 16 texels of a block in one register (row-major 4 x 4). Per block and channel: PEXT of
// the endpoints' bits is the palette's table index, its 4 values are broadcast to the 4 lanes of
// 128 bits, VPERMILPS picks each texel's value by the low 2 bits of its lane (the block's indices
// shifted by 2 k in lane k; higher bits are ignored), one FMA with x's 4 columns, whose broadcast
// the R rows share. Groups of 8 blocks holding a 3-colour block take the scalar path.
// PEXT of the block shifted left by 4, with the mask shifted by 4 and its 4 low bits set (they
// select the 4 zero bits the shift brought in), gives the pair index times 16: the entry's byte
// offset: one shift per block instead of one per channel.
// Why: the first kernel (palette indices by shifts, lane-crossing permutes, one row) ran at 8.4x
// the memory read of S at 8k patches; these changes and the outlier pass below are measured in
// RESULTS.md ("One relight, part by part"). R = 4 was the fastest of 2, 4, 6 and 8 in development
// runs once the three table pointers were one (with three, R = 2 was).
// GCC 12's avx512fintrin.h builds some intrinsics on _mm512_undefined_*(), which -Wmaybe-uninitialized
// reports inside the header; the values are fully defined.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
constexpr uint64_t kRedOffset = kRedBits << 4 | 15, kGreenOffset = kGreenBits << 4 | 15, kBlueOffset = kBlueBits << 4 | 15;
template <int R>
__attribute__((target("avx512f,bmi2"))) void block_rows_product_avx512(const uint64_t* const rows[R], uint32_t nb, const ProductTables& lut,
                                                                        const float* xi, float acc[R][12]) {
  __m512 sum[R][3];
  for (auto& s : sum) s[0] = s[1] = s[2] = _mm512_setzero_ps();
  const __m512i shifts = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  const __m512i low16 = _mm512_set1_epi64(0xFFFF);
  const char* const table = reinterpret_cast<const char*>(lut.palette.data());
  constexpr size_t at[3] = {4 * kRedAt, 4 * kGreenAt, 4 * kBlueAt};  // bytes
  for (uint32_t b0 = 0; b0 < nb; b0 += 8) {
    const uint32_t b1 = std::min(nb, b0 + 8);
    // Any 3-colour block among these 8 of any of the R rows (endpoint 0 <= endpoint 1), or fewer
    // than 8 left: the scalar path for them.
    bool clean = b1 - b0 == 8;
    for (int r = 0; r < R && clean; ++r) {
      const __m512i blk8 = _mm512_loadu_si512(rows[r] + b0);
      clean = !_mm512_cmple_epu64_mask(_mm512_and_si512(blk8, low16), _mm512_and_si512(_mm512_srli_epi64(blk8, 16), low16));
    }
    if (!clean) {
      for (int r = 0; r < R; ++r) block_row_product_scalar(rows[r], b0, b1, lut, xi, acc[r]);
      continue;
    }
    for (uint32_t bx = b0; bx < b1; ++bx) {
      __m512 x4[3];
      for (int c = 0; c < 3; ++c) x4[c] = _mm512_broadcast_f32x4(_mm_loadu_ps(xi + 12 * bx + 4 * c));
      for (int r = 0; r < R; ++r) {
        const uint64_t s = rows[r][bx] << 4;
        // The indices broadcast straight from memory (the high half of the block), not from s.
        const __m512i idx = _mm512_srlv_epi32(_mm512_set1_epi32(reinterpret_cast<const int32_t*>(rows[r] + bx)[1]), shifts);
        const uint64_t offset[3] = {_pext_u64(s, kRedOffset), _pext_u64(s, kGreenOffset), _pext_u64(s, kBlueOffset)};
        for (int c = 0; c < 3; ++c) {
          const __m512 pal = _mm512_broadcast_f32x4(_mm_loadu_ps(reinterpret_cast<const float*>(table + at[c] + offset[c])));
          sum[r][c] = _mm512_fmadd_ps(_mm512_permutevar_ps(pal, idx), x4[c], sum[r][c]);
        }
      }
    }
  }
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < 3; ++c) {
      alignas(64) float lanes[16];
      _mm512_store_ps(lanes, sum[r][c]);
      for (int k = 0; k < 4; ++k) acc[r][3 * k + c] += lanes[4 * k] + lanes[4 * k + 1] + lanes[4 * k + 2] + lanes[4 * k + 3];
    }
}
#pragma GCC diagnostic pop

// The same with AVX2 + FMA, adding to acc, for x86-64 CPUs without AVX-512: two rows of a block
// per 256-bit register, so 6 shuffles + 6 FMAs per block. Table indices by shifts, not PEXT
// (microcoded and slow on AMD before Zen 3).
__attribute__((target("avx2,fma"))) void block_row_product_avx2(const uint64_t* blocks, uint32_t nb, const ProductTables& lut, const float* xi,
                                                                float acc[12]) {
  __m256 sum[3][2];
  for (auto& s : sum) s[0] = s[1] = _mm256_setzero_ps();
  const __m256i shift01 = _mm256_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14), shift23 = _mm256_setr_epi32(16, 18, 20, 22, 24, 26, 28, 30);
  const float* const table = lut.palette.data();
  for (uint32_t bx = 0; bx < nb; ++bx) {
    const uint64_t blk = blocks[bx];
    if (!four_colour(blk)) {
      block_row_product_scalar(blocks, bx, bx + 1, lut, xi, acc);
      continue;
    }
    const __m256i word = _mm256_set1_epi32(int(blk >> 32));
    const __m256i idx[2] = {_mm256_srlv_epi32(word, shift01), _mm256_srlv_epi32(word, shift23)};
    const size_t entry[3] = {kRedAt + 4 * red_pair(blk), kGreenAt + 4 * green_pair(blk), kBlueAt + 4 * blue_pair(blk)};
    for (int c = 0; c < 3; ++c) {
      const __m256 pal = _mm256_broadcast_ps(reinterpret_cast<const __m128*>(table + entry[c]));
      const __m256 x4 = _mm256_broadcast_ps(reinterpret_cast<const __m128*>(xi + 12 * bx + 4 * c));
      for (int h = 0; h < 2; ++h) sum[c][h] = _mm256_fmadd_ps(_mm256_permutevar_ps(pal, idx[h]), x4, sum[c][h]);
    }
  }
  for (int c = 0; c < 3; ++c)
    for (int h = 0; h < 2; ++h) {
      alignas(32) float lanes[8];
      _mm256_store_ps(lanes, sum[c][h]);
      for (int r = 0; r < 2; ++r)
        acc[3 * (2 * h + r) + c] += lanes[4 * r] + lanes[4 * r + 1] + lanes[4 * r + 2] + lanes[4 * r + 3];
    }
}

// The outliers of rows [begin, end) added to y (patch order): four sums, so that consecutive
// outliers do not wait on one another's additions. Plain C++ for every kernel: an AVX-512 version
// (4 outliers a register) was no faster in development runs, as this pass is bound by reading its
// 16 bytes per outlier and the x it gathers, not by arithmetic.
void add_outlier_rows(const CompressedTransport& cm, const glm::vec4* x4, uint32_t begin, uint32_t end, glm::vec3* y) {
  for (uint32_t i = begin; i != end; ++i) {
    glm::vec4 out[4] = {glm::vec4(0.0f), glm::vec4(0.0f), glm::vec4(0.0f), glm::vec4(0.0f)};
    const uint32_t q0 = cm.outlier_begin[i], q1 = cm.outlier_begin[i + 1];
    uint32_t q = q0;
    for (; q + 4 <= q1; q += 4)
      for (int u = 0; u < 4; ++u) out[u] += glm::vec4(cm.outlier_value[q + u], 0.0f) * x4[cm.outlier_col[q + u]];
    for (; q < q1; ++q) out[0] += glm::vec4(cm.outlier_value[q], 0.0f) * x4[cm.outlier_col[q]];
    y[i] += glm::vec3((out[0] + out[1]) + (out[2] + out[3]));
  }
}

}  // namespace

Kernel best_kernel() {
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("bmi2")) return Kernel::kAvx512;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return Kernel::kAvx2;
  return Kernel::kPortable;
}

const char* kernel_name(Kernel k) {
  switch (k) {
    case Kernel::kAuto: return kernel_name(best_kernel());
    case Kernel::kPortable: return "portable";
    case Kernel::kAvx2: return "avx2";
    case Kernel::kAvx512: return "avx512";
  }
  return "?";
}

uint64_t CompressedTransport::key() const {
  // FNV-1a 64 over the sizes, the scale, and 64 blocks and outliers spread over the arrays: two
  // matrices of one key are the same matrix but by a coincidence no frame loop produces.
  uint64_t h = 0xcbf29ce484222325ull;
  auto add = [&](const void* p, size_t bytes) {
    for (size_t k = 0; k < bytes; ++k) h = (h ^ static_cast<const uint8_t*>(p)[k]) * 0x100000001b3ull;
  };
  add(&n, 4), add(&padded, 4), add(max, sizeof max), add(shift, sizeof shift);
  const size_t nb = blocks.size(), no = outlier_value.size();
  add(&nb, sizeof nb), add(&no, sizeof no);
  for (size_t k = 0; k < 64 && nb; ++k) add(&blocks[k * nb / 64], 8);
  for (size_t k = 0; k < 64 && no; ++k) add(&outlier_value[k * no / 64], 12);
  return h;
}

bool kernel_available(Kernel k) {
  const Kernel best = best_kernel();
  return k == Kernel::kAuto || k == Kernel::kPortable || k == best || (k == Kernel::kAvx2 && best == Kernel::kAvx512);
}

ProductTables product_tables(const CompressedTransport& cm) {
  ProductTables t;
  t.matrix = cm.key();
  t.lut.resize(3 * 256);
  for (int c = 0; c < 3; ++c)
    for (int v = 0; v < 256; ++v) t.lut[256 * c + v] = cm.decode(c, uint8_t(v));
  t.palette.resize(kTableFloats);
  palette_table(&t.lut[0], 5, &t.palette[kRedAt]);
  palette_table(&t.lut[256], 6, &t.palette[kGreenAt]);
  palette_table(&t.lut[512], 5, &t.palette[kBlueAt]);
  return t;
}

void multiply(const CompressedTransport& cm, std::span<const glm::vec3> x, std::span<glm::vec3> y, Kernel kernel) {
  multiply(cm, product_tables(cm), x, y, kernel);
}

void multiply(const CompressedTransport& cm, const ProductTables& pt, std::span<const glm::vec3> x, std::span<glm::vec3> y, Kernel kernel) {
  const uint32_t n = cm.n, nb = cm.padded / 4;
  assert(x.size() == n && y.size() == n);
  static const Kernel best = best_kernel();
  // Checked in every build: a kernel this CPU lacks would end in SIGILL, tables of another matrix
  // in a wrong image.
  if (!kernel_available(kernel))
    throw Error(std::string("the ") + kernel_name(kernel) + " product kernel needs instructions this CPU lacks (best: " + kernel_name(best) + ")");
  if (pt.matrix != cm.key() || pt.lut.size() != 3 * 256 || pt.palette.size() != kTableFloats)
    throw Error("multiply: the product tables were built for another compressed matrix (product_tables)");
  if (x.size() != n || y.size() != n) throw Error("multiply: the vectors do not have the matrix's " + std::to_string(n) + " entries");
  if (kernel == Kernel::kAuto) kernel = best;
  // x in texture order, times the column factors, interleaved by block column: xi[12 bx + 4 c + k]
  // is channel c of column 4 bx + k, so one block column's x is 48 contiguous bytes behind one
  // pointer (padding columns are 0).
  std::vector<float> xi(3 * size_t(cm.padded) + 48, 0.0f);
  for (uint32_t b = 0; b < n; ++b) {
    const glm::vec3 v = x[cm.perm[b]] * cm.column_scale[cm.perm[b]];
    for (int c = 0; c < 3; ++c) xi[12 * (b / 4) + 4 * c + b % 4] = v[c];
  }
  const float* const xp = xi.data();
  // Block rows kRows at a time (the AVX-512 kernel shares x's loads between them); in the last group
  // a missing row repeats the last block row (computed and stored again, with the same values).
  constexpr int kRows = 4;
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, (nb + kRows - 1) / kRows), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t group = r.begin(); group != r.end(); ++group) {
      uint32_t by[kRows];
      const uint64_t* rows[kRows];
      for (int h = 0; h < kRows; ++h) {
        by[h] = std::min(kRows * group + h, nb - 1);
        rows[h] = cm.blocks.data() + size_t(by[h]) * nb;
      }
      float acc[kRows][12] = {};
      switch (kernel) {
        case Kernel::kAvx512: block_rows_product_avx512<kRows>(rows, nb, pt, xp, acc); break;
        case Kernel::kAvx2:
          for (int h = 0; h < kRows; ++h) block_row_product_avx2(rows[h], nb, pt, xp, acc[h]);
          break;
        default:
          for (int h = 0; h < kRows; ++h) block_row_product_scalar(rows[h], 0, nb, pt, xp, acc[h]);
          break;
      }
      for (int h = 0; h < kRows; ++h)
        for (int k = 0; k < 4; ++k) {
          const uint32_t a = 4 * by[h] + k;
          if (a < n) y[cm.perm[a]] = glm::vec3(acc[h][3 * k], acc[h][3 * k + 1], acc[h][3 * k + 2]) * cm.row_scale[a];
        }
    }
  });
  add_outliers(cm, x, y);
}

void add_outliers(const CompressedTransport& cm, std::span<const glm::vec3> x, std::span<glm::vec3> y) {
  const uint32_t n = cm.n;
  assert(x.size() == n && y.size() == n);
  // x with a fourth lane: one 16-byte load per outlier.
  std::vector<glm::vec4> x4(n);
  for (uint32_t i = 0; i < n; ++i) x4[i] = glm::vec4(x[i], 0.0f);
  // In patch order: the rows are stored by patch, so this order reads them as one stream (in
  // texture order each row's run would start at a random place).
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n), [&](const tbb::blocked_range<uint32_t>& r) {
    add_outlier_rows(cm, x4.data(), r.begin(), r.end(), y.data());
  });
}

}  // namespace radiosity
