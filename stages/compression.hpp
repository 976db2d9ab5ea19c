// compression.hpp - the compression stage (radiosity.hpp, compress; paper 3.1 steps 4-6) split at the places where it
// needs the whole matrix, so that compress() and the distributed precompute (distributed/distributed.hpp) run
// the same steps: compress() calls these on every row and block row of S in one process; the ranks
// call them on the rows they hold and reduce between the steps what crosses rows (the channel
// maxima, the column projections, the permutation). The outliers, row factors, log codes,
// BC1 blocks, row correction and residual outliers read and write one row or one texture block
// row; the similarity order's projections take any set of rows, and its chain the features of all.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

const char* order_name(Order o);
const char* encoder_name(Encoder e);

// The patch order of the texture (perm[a] = patch at row and column a) for `order`, from the log
// codes of the outlier-free matrix (codes[c][i n + j]); exposed for tests and benchmarks.
std::vector<uint32_t> reorder(const std::vector<uint8_t> codes[3], uint32_t n, const Patches& patches, Order order,
                              uint64_t seed);

}  // namespace radiosity

namespace radiosity::compression {

// The stage's start: sizes, options and the column factors (the normalisation by albedo).
CompressedTransport begin(uint32_t n, uint32_t bounces, const Patches& patches, const CompressOptions& options);
// The log scale: max[c] the largest normalised entry left in channel c over all rows (RowPart's
// channel_max; 1 where there is none), shift[c] the options'.
void set_log_scale(CompressedTransport& out, const float channel_max[3], const CompressOptions& options);

// The outliers and the row factor of compress for one row i of S (its three channels, n values each): the outliers
// (the k largest entries by the sum of the channels, ties to the lower column; sorted by column;
// zeros are never outliers), the row factor r_i (the largest entry left, each divided by its
// column's albedo, when options.normalize; else 1), and what the later steps need of the row.
struct RowPart {
  std::vector<uint32_t> outlier_col;
  std::vector<glm::vec3> outlier_value;  // S_ij exactly (made residuals by finish_block_row)
  float row_max = 1.0f;                  // r_i
  glm::dvec3 exact{0.0};                 // the sums of the entries that are not outliers (row correction)
  float channel_max[3] = {0, 0, 0};      // the largest normalised entry left, per channel (max_c of the log scale)
};
// column_scale: compress's column factors (the albedo of each patch; 1 where it is 0 or without
// normalisation). `scratch` is reused between calls (n pairs).
RowPart split_row(const float* const s[3], uint32_t n, uint32_t k, std::span<const glm::vec3> column_scale, const CompressOptions& options,
                  std::vector<std::pair<float, uint32_t>>& scratch);

// The log scale for one row: its log codes per channel (paper eq. 5), max[c] and shift[c] those of the whole
// matrix (CompressedTransport), the outliers' positions coded 0.
void log_codes(const float* const s[3], uint32_t n, const RowPart& part, std::span<const glm::vec3> column_scale, const float max[3],
               const float shift[3], uint8_t* const codes[3]);

// The similarity order's random projections (stages/order.cpp): kFeatures directions, the first
// half for rows, the second for columns. Each feature is a sum of +-codes, summed in 32-bit
// integers (exact in any order up to 2.8 M patches) and made float at the end: a column's sums over
// rows that different processes hold, added, give one process's features bit for bit.
constexpr int kFeatures = 48;
std::vector<int32_t> projection_signs(uint32_t n, uint64_t seed);  // kFeatures x n, +-1
// A row's projections (kFeatures / 2 floats, unnormalised) from its codes.
void project_row(const uint8_t* const codes[3], uint32_t n, const std::vector<int32_t>& signs, float* out);
// Adds `rows` rows of codes (codes[c] + r n, row r being patch row[r]) to the column projections
// acc (n x kFeatures / 2, column j's at j kFeatures / 2), unnormalised.
void project_columns(const uint8_t* const codes[3], std::span<const uint32_t> row, uint32_t n, const std::vector<int32_t>& signs,
                     int32_t* acc);
// The permutation from the whole n x kFeatures feature table (rows' half then columns' half of
// each patch, unnormalised sums as above): the greedy chain and 2-opt of Order::kSimilarity.
std::vector<uint32_t> similarity_order(std::vector<float> features, uint32_t n);

// BC1, the row correction and the residual outliers for texture block row `by` (texture rows a = 4 by .. 4 by + 3, patch perm[a]):
// rows[r] is row a = 4 by + r's codes in texture column order (codes[c][b] of patch perm[b]),
// nullptr past n; part[r] that row's RowPart, its outlier values made residuals in place. Writes
// the block row's padded / 4 blocks and the rows' factors row_scale[4 by + r]; returns the sum of
// squared code errors of its texels (for bc1_rmse). texture_index is perm's inverse. `out` has n,
// padded, perm, column_scale, max and shift set.
struct TextureRow {
  const uint8_t* codes[3] = {nullptr, nullptr, nullptr};
  RowPart* part = nullptr;
};
double finish_block_row(const CompressedTransport& out, std::span<const uint32_t> texture_index, uint32_t by, TextureRow rows[4],
                        const CompressOptions& options, uint64_t* blocks, glm::vec3* row_scale);

// The stage's end: parts[i], patch row i's outliers (residuals by now), into out's CSR arrays, each
// part emptied as it is stored; bc1_rmse from the texels' summed squared code errors.
void finish(CompressedTransport& out, std::vector<RowPart>& parts, double squared_error);

}  // namespace radiosity::compression
