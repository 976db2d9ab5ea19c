// product.cpp - paper 3.2 step 3 on the CPU: y = S x from the BC1 blocks and the outliers, one block
// row at a time, with portable, AVX2 and AVX-512 kernels chosen at run time.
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
#include "stages/product.hpp"
#include "stages/bc1.hpp"

namespace radiosity {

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
// Why: the first kernel (palette indices by shifts, lane-crossing permutes, one row) was several
// times slower than reading S from memory; these changes, the outlier pass below and the choice of
// R = 4 among 2, 4, 6 and 8 are measured in RESULTS.md ("One relight, part by part").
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
