// metrics.cpp - how far one result is from another: images (relative RMSE, full resolution and 8 x 8
// blocks), patch values, and two patch sets of one scene at two tessellations.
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
#include "stages/simplify.hpp"
#include "methods/metrics.hpp"

namespace radiosity {

// =============================================================================================
// Image metrics
// =============================================================================================

double patch_error(const Patches& p, std::span<const glm::vec3> exact, std::span<const glm::vec3> approx) {
  assert(exact.size() == approx.size() && exact.size() == p.size());
  double num = 0.0, den = 0.0;
  for (size_t i = 0; i < exact.size(); ++i) {
    const glm::dvec3 d = glm::dvec3(approx[i]) - glm::dvec3(exact[i]);
    num += p.area[i] * glm::dot(d, d);
    den += p.area[i] * glm::dot(glm::dvec3(exact[i]), glm::dvec3(exact[i]));
  }
  return den > 0.0 ? std::sqrt(num / den) : 0.0;
}

ImageError image_error(const std::vector<float>& image, const std::vector<float>& reference, int width, int height, float cap) {
  assert(image.size() == reference.size() && image.size() == size_t(width) * height * 3);
  ImageError e;
  double num = 0.0, den = 0.0;
  for (size_t i = 0; i < image.size(); ++i) {
    const double d = double(image[i]) - reference[i];
    num += d * d;
    den += double(reference[i]) * reference[i];
  }
  e.full = den > 0.0 ? std::sqrt(num / den) : 0.0;
  // 8 x 8 block means of the capped images (partial blocks at the borders average what they hold).
  const int bw = (width + 7) / 8, bh = (height + 7) / 8;
  std::vector<glm::dvec3> a(size_t(bw) * bh, glm::dvec3(0.0)), b(a.size(), glm::dvec3(0.0));
  std::vector<int> count(a.size(), 0);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const size_t k = size_t(y / 8) * bw + x / 8, p = (size_t(y) * width + x) * 3;
      for (int c = 0; c < 3; ++c) {
        a[k][c] += std::min(image[p + c], cap);
        b[k][c] += std::min(reference[p + c], cap);
      }
      count[k]++;
    }
  num = den = 0.0;
  for (size_t k = 0; k < a.size(); ++k) {
    const glm::dvec3 d = (a[k] - b[k]) / double(count[k]), r = b[k] / double(count[k]);
    num += glm::dot(d, d);
    den += glm::dot(r, r);
  }
  e.blocks = den > 0.0 ? std::sqrt(num / den) : 0.0;
  return e;
}


PatchSetDifference compare_patch_sets(const Patches& a, const Patches& b) {
  PatchSetDifference d;
  if (a.size() != b.size() || a.grid.cell != b.grid.cell) return d;
  const float h = a.grid.cell;
  auto order = [h](const Patches& q) {
    std::vector<uint32_t> o(q.size());
    std::iota(o.begin(), o.end(), 0u);
    std::sort(o.begin(), o.end(), [&](uint32_t i, uint32_t j) {
      if (q.voxel[i] != q.voxel[j]) return q.voxel[i] < q.voxel[j];
      const glm::vec3 dn = q.normal[i] - q.normal[j], dc = q.center[i] - q.center[j];
      for (int c = 0; c < 3; ++c)
        if (std::abs(dn[c]) > 1e-3f) return dn[c] < 0.0f;
      for (int c = 0; c < 3; ++c)
        if (std::abs(dc[c]) > 1e-4f * h) return dc[c] < 0.0f;
      return false;
    });
    return o;
  };
  const std::vector<uint32_t> oa = order(a), ob = order(b);
  d.same = true;
  for (size_t k = 0; k < oa.size() && d.same; ++k) {
    const uint32_t i = oa[k], j = ob[k];
    d.same = a.voxel[i] == b.voxel[j] && glm::dot(a.normal[i], b.normal[j]) > 0.99999f;
    d.area = std::max(d.area, std::abs(double(a.area[i]) - b.area[j]) / std::max(double(a.area[i]), double(h) * h));
    d.center = std::max(d.center, double(glm::length(a.center[i] - b.center[j])) / h);
    d.albedo = std::max(d.albedo, double(glm::length(a.albedo[i] - b.albedo[j])));
  }
  return d;
}

std::pair<uint32_t, uint32_t> Patches::voxel_patches(uint32_t v) const {
  auto range = std::equal_range(voxel.begin(), voxel.end(), v);
  return {uint32_t(range.first - voxel.begin()), uint32_t(range.second - voxel.begin())};
}

}  // namespace radiosity
