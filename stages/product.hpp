// product.hpp - the CPU product's kernels and tables (stages/product.cpp) behind multiply().
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

Kernel best_kernel();
bool kernel_available(Kernel k);  // this CPU can run it
const char* kernel_name(Kernel k);
// What the CPU product needs of S besides its stored arrays, depending only on S: each channel's
// log-decode table (3 x 256) and the decoded palette of every endpoint pair (red 32 x 32, green
// 64 x 64, blue 32 x 32 entries of 4 floats). Built once per matrix and reused by every frame's
// product; the overload without it builds it on each call. Pre (multiply): t is product_tables(c)
// of this c: multiply checks it (CompressedTransport::key) and throws Error otherwise, as it does for
// a kernel the CPU lacks (kernel_available) and for vectors of the wrong size.
struct ProductTables {
  std::vector<float> lut, palette;
  uint64_t matrix = 0;  // the key of the matrix they were built for
};
ProductTables product_tables(const CompressedTransport& c);
void multiply(const CompressedTransport& c, const ProductTables& t, std::span<const glm::vec3> x, std::span<glm::vec3> y,
              Kernel kernel = Kernel::kAuto);
// The outliers' part of that product, added to y (multiply's second pass; alone for benchmarks).
void add_outliers(const CompressedTransport& c, std::span<const glm::vec3> x, std::span<glm::vec3> y);

}  // namespace radiosity
