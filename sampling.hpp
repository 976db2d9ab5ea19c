// sampling.hpp - the random numbers and local frames the Monte Carlo stages share (form factors,
// sample points, the similarity order's projections, the path tracer).
#pragma once

#include <glm/glm.hpp>

#include <cmath>
#include <cstdint>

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

// Orthonormal basis around a unit normal (Duff et al. 2017, "Building an Orthonormal Basis, Revisited").
inline void basis(glm::vec3 n, glm::vec3& t, glm::vec3& b) {
  const float s = std::copysign(1.0f, n.z), a = -1.0f / (s + n.z), c = n.x * n.y * a;
  t = {1.0f + s * n.x * n.x * a, s * c, -s * n.x};
  b = {c, s + n.y * n.y * a, -n.y};
}

}  // namespace radiosity
