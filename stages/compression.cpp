// compression.cpp - paper 3.1 steps 4-6 (and 2.2): S split into outliers and the rest, log-scaled to
// 8-bit codes, reordered (order.cpp) and BC1-encoded (bc1.cpp).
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
#include "gl/shading.hpp"
#include "stages/form_factors.hpp"
#include "stages/bc1.hpp"
#include "stages/compression.hpp"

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
  // Inverse of paper eq. (5), written once for C++ and GLSL (gl/shading.glsl).
  return shading::log_decode(float(code), max[c], shift[c]);
}

// =============================================================================================
// The compression stage
// =============================================================================================

compression::RowPart compression::split_row(const float* const s[3], uint32_t n, uint32_t k, std::span<const glm::vec3> column_scale,
                                             const CompressOptions& options, std::vector<std::pair<float, uint32_t>>& v) {
  RowPart part;
  // Outliers: the k largest entries of the row (sum of channels), kept exactly, sorted by column.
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
  // The row factor: the row's largest entry after dividing each column by its albedo (see compress).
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
  // BC1 blocks of the permuted, zero-padded texture.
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

  // Row factors: r_i, times (with row correction) the ratio of the exact sum of the row's texture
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
        // A row with nothing outside its outliers (a patch that sees nothing, or only black, in this
        // channel) takes nothing from the texture, though its texels decode to its block neighbours'
        // palette (BC1 shares one line per block): without this its product was theirs at factor 1.
        else if (exact == 0.0) row_scale[r][c] = 0.0f;
      }
    }
  }
  // Outliers as residuals (outlier rule 2): the product adds each outlier on top of the decoded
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
  // Normalisation (ours): dividing column j by the albedo of patch j and row i by its largest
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

  // Row by row: outliers, row factors (compression::split_row).
  std::vector<compression::RowPart> parts(n);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 8), [&](const tbb::blocked_range<uint32_t>& r) {
    std::vector<std::pair<float, uint32_t>> scratch;
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      const float* row[3] = {&t.s[0][size_t(i) * n], &t.s[1][size_t(i) * n], &t.s[2][size_t(i) * n]};
      parts[i] = compression::split_row(row, n, k, out.column_scale, options, scratch);
    }
  });

  // Log scale per channel, paper eq. (5), over what the outliers leave.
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

  // Reordering (paper 2.2): one permutation for rows and columns.
  auto t1 = Clock::now();
  out.perm = reorder(codes, n, patches, options.order, options.seed);
  out.seconds_order = since(t1);
  progress.advance();

  // BC1, row correction and residual outliers: block rows of the permuted, zero-padded texture (compression::finish_block_row).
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

}  // namespace radiosity
