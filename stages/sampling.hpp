// sampling.hpp - the random numbers and local frames the Monte Carlo stages share (form factors,
// sample points, the similarity order's projections, the path tracer).
#pragma once

#include <glm/glm.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace radiosity {

// splitmix64 (Steele et al. 2014): a tiny, well-mixed generator. One stream per patch, path or
// pixel keeps results independent of the thread schedule.
struct Rng {
  uint64_t state;
  Rng(uint64_t seed, uint64_t stream) : state(seed * 0x9E3779B97F4A7C15ull ^ (stream + 1) * 0xD1B54A32D192ED03ull) {}
  explicit Rng(uint64_t raw_state) : state(raw_state) {}
  uint64_t next() {
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  float uniform() { return float(next() >> 40) * (1.0f / 16777216.0f); }  // [0, 1)
};

// The base-2 radical inverse of k (van der Corput) in [0, 1): k's bits mirrored about the binary
// point. With (k + 1/2) / n it makes the n-point Hammersley set, stratified in every elementary
// interval of area 1 / n (a (0, m, 2)-net for n = 2^m).
inline float radical_inverse2(uint32_t k) {
  k = (k << 16) | (k >> 16);
  k = ((k & 0x55555555u) << 1) | ((k & 0xAAAAAAAAu) >> 1);
  k = ((k & 0x33333333u) << 2) | ((k & 0xCCCCCCCCu) >> 2);
  k = ((k & 0x0F0F0F0Fu) << 4) | ((k & 0xF0F0F0F0u) >> 4);
  k = ((k & 0x00FF00FFu) << 8) | ((k & 0xFF00FF00u) >> 8);
  return float(k) * 2.3283064e-10f;
}

// Orthonormal basis around a unit normal (Duff et al. 2017, "Building an Orthonormal Basis, Revisited").
inline void basis(glm::vec3 n, glm::vec3& t, glm::vec3& b) {
  const float s = std::copysign(1.0f, n.z), a = -1.0f / (s + n.z), c = n.x * n.y * a;
  t = {1.0f + s * n.x * n.x * a, s * c, -s * n.x};
  b = {c, s + n.y * n.y * a, -n.y};
}

// The 26 unit directions from a cube's centre to its face centres, edge midpoints and corners:
// the probes that tell whether a point is in open space or inside closed geometry.
inline std::vector<glm::vec3> cube_directions() {
  std::vector<glm::vec3> d;
  for (int x = -1; x <= 1; ++x)
    for (int y = -1; y <= 1; ++y)
      for (int z = -1; z <= 1; ++z)
        if (x || y || z) d.push_back(glm::normalize(glm::vec3(x, y, z)));
  return d;
}

// Primary rays of a pinhole camera through image positions (x, y in pixels from the top-left
// corner; a pixel's area is [x, x + 1) x [y, y + 1)), as the per-pixel baselines cast them.
struct PixelRays {
  glm::vec3 eye, forward, right, up;
  float th, tw;
  PixelRays(glm::vec3 e, glm::vec3 target, glm::vec3 up_hint, float yfov, float aspect, int width, int height)
      : eye(e), forward(glm::normalize(target - e)), right(glm::normalize(glm::cross(forward, up_hint))),
        up(glm::cross(right, forward)), th(std::tan(0.5f * yfov)), tw(th * aspect), w(float(width)), h(float(height)) {}
  // Unit direction through (x, y).
  glm::vec3 dir(float x, float y) const {
    return glm::normalize(forward + ((2.0f * x / w - 1.0f) * tw) * right + ((1.0f - 2.0f * y / h) * th) * up);
  }
  float w, h;
};

// A point uniform in area on triangle (a, b, c) for (u, v) uniform in [0, 1)^2: barycentrics
// (1 - sqrt u, sqrt u (1 - v), sqrt u v) (Turk 1990; pbrt-v4's SampleUniformTriangle is the same
// warp). Stratifying u stratifies the points.
inline glm::vec3 sample_triangle(glm::vec3 a, glm::vec3 b, glm::vec3 c, float u, float v) {
  const float r1 = std::sqrt(u);
  return (1.0f - r1) * a + r1 * (1.0f - v) * b + r1 * v * c;
}

// Multiple importance sampling's power heuristic with beta = 2 (Veach 1997, sec. 9.2): the weight of
// a sample of the strategy with a = n_a p_a against one with b = n_b p_b (sample counts times
// densities in the same measure); 0 where both densities vanish.
inline float power_heuristic(float a, float b) { return a * a / std::max(a * a + b * b, 1e-30f); }

struct Scene;

// The emissive triangles for next-event estimation, each chosen with probability proportional to
// its power (area x brightest channel of its emitted radiance): the path tracer's light sampling and
// the final gather's direct light at receivers.
struct Emitters {
  std::vector<uint32_t> triangle;
  std::vector<double> cdf;          // cumulative weight, normalised to 1
  std::vector<float> pdf;           // probability of choosing each, divided by its area: the area density
  std::vector<float> triangle_pdf;  // the same by scene triangle (0: not an emitter), for MIS
  bool empty() const { return triangle.empty(); }
  // The emitter for u in [0, 1) (by the cdf).
  size_t pick(double u) const;
};
Emitters find_emitters(const Scene& scene);

}  // namespace radiosity
