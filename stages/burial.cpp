// burial.cpp - which sample points lie inside or under other geometry (radiosity.hpp, buried_points):
// the elements' sampling leaves those parts out, so no patch or receiver takes light through a wall.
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

namespace radiosity {

std::vector<uint8_t> buried_points(const RayScene& rays, std::span<const glm::vec3> points, std::span<const glm::vec3> normals,
                                   std::vector<uint8_t>* clear) {
  assert(points.size() == normals.size());
  if (clear) clear->assign(points.size(), 0);
  static_assert(kBuriedHits > 14, "below 15 the first two rays could never settle a point as open");
  std::vector<uint8_t> out(points.size(), 0);
  const float eps = rays.epsilon();
  // 4 x 4 strata of the disk lifted to the hemisphere (Malley): cosine-distributed directions,
  // stratum k at (k mod 4, k div 4). A point is buried when at least kBuriedHits of its 16 rays meet
  // the back of a surface, so once 17 - kBuriedHits of them have not, it is open whatever the rest
  // meet. The rays go in three stages: two opposite diagonal strata (0 and 15: the inner ring's
  // first quarter turn, the outer ring's last), the other two diagonal ones, then the other 12,
  // each stage cast only from the points the ones before leave in doubt (few: most of a scene's
  // points are plainly open, and two rays that miss the back of a surface settle it). The answer is
  // the one all 16 rays give, for an eighth to a quarter of the rays.
  constexpr int kOrder[16] = {0, 15, 5, 10, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 14};
  constexpr size_t kStage[4] = {0, 2, 4, 16};  // stage s casts kOrder[kStage[s] .. kStage[s + 1])
  auto direction = [](glm::vec3 n, glm::vec3 t, glm::vec3 b, int k) {
    const float u = (float(k % 4) + 0.5f) / 4.0f, v = (float(k / 4) + 0.5f) / 4.0f;
    const float rad = std::sqrt(u), phi = 6.2831853f * v;
    const float x = rad * std::cos(phi), y = rad * std::sin(phi), z = std::sqrt(std::max(0.0f, 1.0f - rad * rad));
    return x * t + y * b + z * n;
  };
  tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 64), [&](const tbb::blocked_range<size_t>& r) {
    std::vector<Ray> ray;
    std::vector<Hit> hit;
    std::vector<size_t> doubt;
    std::vector<int> back(r.size(), 0);
    auto cast = [&](std::span<const size_t> which, std::span<const int> strata) {
      ray.clear();
      for (size_t i : which) {
        glm::vec3 t, b;
        basis(normals[i], t, b);
        for (int k : strata) ray.push_back(Ray{points[i], direction(normals[i], t, b, k), eps, 1e30f});
      }
      hit.resize(ray.size());
      rays.intersect(ray, hit);
      for (size_t q = 0; q < which.size(); ++q)
        for (size_t k = 0; k < strata.size(); ++k) {
          const Hit& h = hit[q * strata.size() + k];
          back[which[q] - r.begin()] += h.triangle != UINT32_MAX && !h.front;
        }
    };
    doubt.resize(r.size());
    std::iota(doubt.begin(), doubt.end(), r.begin());
    for (size_t stage = 0; stage < 3 && !doubt.empty(); ++stage) {
      cast(doubt, std::span<const int>(kOrder + kStage[stage], kStage[stage + 1] - kStage[stage]));
      const int left = int(16 - kStage[stage + 1]);  // rays not yet cast
      std::erase_if(doubt, [&](size_t i) { return back[i - r.begin()] + left < kBuriedHits; });
    }
    for (size_t i = r.begin(); i != r.end(); ++i) {
      out[i] = back[i - r.begin()] >= kBuriedHits;
      if (clear) (*clear)[i] = back[i - r.begin()] == 0;
    }
  });
  return out;
}

double sample_unburied(Patches& p, const RayScene& rays, uint64_t seed, std::vector<double>* visible, uint32_t first_look) {
  const uint32_t n = uint32_t(p.size());
  if (visible) visible->assign(n, 1.0);
  if (p.fan_a.empty()) return 0.0;  // no elements
  // Each fan triangle is probed at 4 points (its centroid and the points 4/5 of the way from it to
  // each corner, so that a long thin triangle across a buried edge shows both sides); where they
  // disagree it is split in 4 at its edges' midpoints and its parts probed in turn, kMaxDepth times
  // at most, so the buried part is found to 1/4^kMaxDepth of the triangle however large the
  // triangle is against it. A part keeps its area times its unburied probes' share. Parts smaller
  // than 1/256 of a cell face (most of a finely meshed scene's) take their centroid alone.
  constexpr int kMaxDepth = 4;
  const float small = p.grid.cell * p.grid.cell / 256.0f;
  struct Part {
    uint32_t element, fan;  // the fan triangle it was cut from
    glm::vec3 a, b, c;
    int depth;
    double area() const { return 0.5 * glm::length(glm::cross(b - a, c - a)); }
  };
  std::vector<Part> open, next, kept;
  std::vector<double> weight;  // of `kept`
  // The first look (first_look probes an element, 0 for none): an element of many fan triangles
  // (a finely meshed surface: more probes at depth 0 than first_look) is first probed at first_look
  // points spread over its area, stratified along its fan_cdf as Patches::sample draws them. If
  // none of their rays meets the back of a surface, the element is open, as it would be after its
  // fans' probes, and they are never probed one by one: the probes follow the element's area more
  // than its tessellation. Otherwise its fans go through the probes below, as every element of a
  // coarse mesh does, but a fan below the element's area / first_look is probed at its centroid
  // alone: no more densely than the first look's points, whatever the tessellation (the centroids
  // are probes of the full search too, so an element it leaves whole stays whole).
  // The 360,000-triangle Cornell box: 2.64 M probes before, 1.06 M with the receivers' look alone
  // and the same share left out (its 36 triangles take 91,000). Sponza's patches (4 m cells) miss
  // buried parts at 16 points, a metre apart (0.07% of the area more kept, and the transport's
  // light changed by up to 0.6% in a view), not at 64 (RESULTS.md, "Costs that follow the surface").
  std::vector<uint8_t> settled(n, 0);  // open by the first look
  std::vector<float> centroid_only(n, small);  // per element: fans of this area or less, one probe
  if (first_look > 0) {
    const uint32_t kElementProbes = first_look;
    auto fan_area = [&](uint32_t f) { return 0.5f * glm::length(glm::cross(p.fan_b[f] - p.fan_a[f], p.fan_c[f] - p.fan_a[f])); };
    std::vector<uint32_t> many;
    for (uint32_t i = 0; i < n; ++i) {
      uint32_t probes = 0;  // at depth 0
      float area = 0.0f;
      for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; ++f) {
        const float a = fan_area(f);
        probes += a > small ? 4 : 1;
        area += a;
      }
      if (probes <= kElementProbes) continue;
      many.push_back(i);
      centroid_only[i] = std::max(small, area / float(kElementProbes));
    }
    std::vector<glm::vec3> point(size_t(many.size()) * kElementProbes), normal(point.size());
    tbb::parallel_for(size_t(0), many.size(), [&](size_t k) {
      for (uint32_t s = 0; s < kElementProbes; ++s) {
        // Golden-ratio second coordinate: the points spread across each fan as well as along.
        const float u = (float(s) + 0.5f) / float(kElementProbes), v = std::fmod(0.5f + 0.618034f * float(s), 1.0f);
        p.sample(many[k], u, v, point[k * kElementProbes + s], normal[k * kElementProbes + s]);
      }
    });
    std::vector<uint8_t> clear;
    buried_points(rays, point, normal, &clear);
    for (size_t k = 0; k < many.size(); ++k)
      settled[many[k]] = std::all_of(clear.begin() + std::ptrdiff_t(k * kElementProbes),
                                     clear.begin() + std::ptrdiff_t((k + 1) * kElementProbes), [](uint8_t c) { return c != 0; });
  }
  for (uint32_t i = 0; i < n; ++i)
    if (!settled[i])
      for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; ++f) open.push_back({i, f, p.fan_a[f], p.fan_b[f], p.fan_c[f], 0});
  std::vector<uint8_t> touched(n, 0);  // elements with a buried probe
  while (!open.empty()) {
    std::vector<glm::vec3> probe, normal;
    std::vector<uint32_t> first(open.size() + 1, 0);
    for (size_t k = 0; k < open.size(); ++k) {
      const Part& t = open[k];
      // The fan triangle's normal in double, as Patches::sample takes it: a micrometre sliver's
      // |cross|^2 is below float's range (a NaN direction aborts Embree); no area: the element's.
      const glm::dvec3 cr = glm::cross(glm::dvec3(p.fan_b[t.fan] - p.fan_a[t.fan]), glm::dvec3(p.fan_c[t.fan] - p.fan_a[t.fan]));
      const double length = glm::length(cr);
      const glm::vec3 g = (t.a + t.b + t.c) / 3.0f, nn = length > 0.0 ? glm::vec3(cr / length) : p.normal[t.element];
      probe.push_back(g);
      if (t.area() > centroid_only[t.element])
        for (const glm::vec3& corner : {t.a, t.b, t.c}) probe.push_back(g + 0.8f * (corner - g));
      normal.resize(probe.size(), nn);
      first[k + 1] = uint32_t(probe.size());
    }
    const std::vector<uint8_t> buried = buried_points(rays, probe, normal);
    next.clear();
    for (size_t k = 0; k < open.size(); ++k) {
      const Part& t = open[k];
      const int count = int(first[k + 1] - first[k]);
      int b = 0;
      for (uint32_t q = first[k]; q < first[k + 1]; ++q) b += buried[q];
      if (b > 0) touched[t.element] = 1;
      if (b > 0 && b < count && t.depth < kMaxDepth) {
        const glm::vec3 ab = 0.5f * (t.a + t.b), bc = 0.5f * (t.b + t.c), ca = 0.5f * (t.c + t.a);
        for (const auto& [x, y, z] : {std::tuple{t.a, ab, ca}, std::tuple{ab, t.b, bc}, std::tuple{ca, bc, t.c}, std::tuple{ab, bc, ca}})
          next.push_back({t.element, t.fan, x, y, z, t.depth + 1});
        continue;
      }
      kept.push_back(t);
      weight.push_back(t.area() * double(count - b) / count);
    }
    std::swap(open, next);
  }
  // Rebuild the fans, element by element: untouched elements as they were, the others from their
  // parts with weight (unless nothing of them is left: buried whole, they keep their sampling).
  std::vector<std::vector<size_t>> parts(n);
  for (size_t k = 0; k < kept.size(); ++k) parts[kept[k].element].push_back(k);
  Patches q;
  q.fan_begin.assign(n + 1, 0);
  double total = 0.0, left_out = 0.0;
  std::vector<uint8_t> redraw(n, 0);
  for (uint32_t i = 0; i < n; ++i) {
    double all = 0.0, sum = 0.0;
    for (size_t k : parts[i]) all += kept[k].area(), sum += weight[k];
    if (settled[i])
      for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; ++f) all += Part{i, f, p.fan_a[f], p.fan_b[f], p.fan_c[f], 0}.area();
    total += all;
    if (!touched[i] || !(sum > 0.0)) {
      for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; ++f) {
        q.fan_a.push_back(p.fan_a[f]), q.fan_b.push_back(p.fan_b[f]), q.fan_c.push_back(p.fan_c[f]);
        q.fan_triangle.push_back(p.fan_triangle[f]), q.fan_cdf.push_back(p.fan_cdf[f]);
      }
    } else {
      left_out += all - sum;
      redraw[i] = 1;
      if (visible && all > 0.0) (*visible)[i] = sum / all;
      double cum = 0.0;
      for (size_t k : parts[i]) {
        if (!(weight[k] > 0.0)) continue;
        q.fan_a.push_back(kept[k].a), q.fan_b.push_back(kept[k].b), q.fan_c.push_back(kept[k].c);
        q.fan_triangle.push_back(p.fan_triangle[kept[k].fan]);
        q.fan_cdf.push_back(float((cum += weight[k]) / sum));
      }
      q.fan_cdf.back() = 1.0f;
    }
    q.fan_begin[i + 1] = uint32_t(q.fan_a.size());
  }
  p.fan_begin = std::move(q.fan_begin);
  p.fan_a = std::move(q.fan_a), p.fan_b = std::move(q.fan_b), p.fan_c = std::move(q.fan_c);
  p.fan_triangle = std::move(q.fan_triangle), p.fan_cdf = std::move(q.fan_cdf);
  tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
    if (redraw[i]) draw_samples(p, i, seed);
  });
  return total > 0.0 ? left_out / total : 0.0;
}

void leave_out_buried(Patches& p, const RayScene& rays, uint64_t seed) {
  std::vector<double> visible;
  sample_unburied(p, rays, seed, &visible, kPatchFirstLook);
  for (size_t i = 0; i < p.size(); ++i) p.area[i] = float(double(p.area[i]) * visible[i]);
}

void Patches::sample(uint32_t i, float u, float v, glm::vec3& point, glm::vec3& normal_out) const {
  const uint32_t b = fan_begin[i], e = fan_begin[i + 1];
  const uint32_t f = std::min(uint32_t(std::upper_bound(fan_cdf.begin() + b, fan_cdf.begin() + e, u) - fan_cdf.begin()), e - 1);
  const float lo = f > b ? fan_cdf[f - 1] : 0.0f;
  const float w = std::clamp((u - lo) / std::max(fan_cdf[f] - lo, 1e-30f), 0.0f, 1.0f);
  // Uniform point in a triangle (Turk 1990): sqrt warps the first coordinate.
  const float r1 = std::sqrt(w);
  point = (1.0f - r1) * fan_a[f] + r1 * (1.0f - v) * fan_b[f] + r1 * v * fan_c[f];
  // The cross product in double: a sliver of a micrometre scene has |cross|^2 below float's range
  // (normalize would give NaN); a fan triangle with no area at all takes the patch's normal.
  const glm::dvec3 c = glm::cross(glm::dvec3(fan_b[f] - fan_a[f]), glm::dvec3(fan_c[f] - fan_a[f]));
  const double length = glm::length(c);
  normal_out = length > 0.0 ? glm::vec3(c / length) : normal[i];
}

}  // namespace radiosity
