// results/vct35b-probe.cpp - the scratch program behind results/vct35b-bounces.txt (issue 35, the sky's
// bounces in the voxels), not part of the build: c++ -O3 -DNDEBUG -std=gnu++20 -I. -c results/vct35b-probe.cpp
// and link with build/libradiosity_core.a and the libraries of build/CMakeFiles/radiosity_tests.dir/link.txt.
// Scene: bench stability's part F (cli/experiments.cpp) with tests/test_vct.cpp's 10 x 10 points per face;
// reference: a path tracer at the points (cosine-weighted paths, albedo 0.75, the sky's radiance 1 where a
// path escapes, every bounce), and the ray-traced direct sky.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "formats/scene.hpp"
#include "methods/vct.hpp"
#include "radiosity.hpp"
#include "stages/lights.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "tests/scenes.hpp"
using namespace radiosity;
using namespace radiosity::test;

// E at p: pi x the mean radiance of cosine-weighted paths; `direct` stops at the first hit.
double traced(const Scene& s, const RayScene& rays, glm::vec3 p, glm::vec3 n, uint32_t count, uint64_t seed, bool direct) {
  Rng rng(seed, 7);
  double sum = 0.0;
  for (uint32_t k = 0; k < count; ++k) {
    glm::vec3 o = p, nn = n;
    double w = 1.0;
    for (int depth = 0; depth < 200; ++depth) {
      glm::vec3 t, b;
      basis(nn, t, b);
      const float u1 = rng.uniform(), u2 = rng.uniform(), r = std::sqrt(u1), phi = 2.0f * float(M_PI) * u2;
      const Ray ray{o + 1e-4f * nn, r * std::cos(phi) * t + r * std::sin(phi) * b + std::sqrt(1.0f - u1) * nn, 0.0f, 1e30f};
      Hit h;
      rays.intersect(std::span<const Ray>(&ray, 1), std::span<Hit>(&h, 1));
      if (h.triangle == UINT32_MAX) {
        sum += w;
        break;
      }
      if (direct || !h.front) break;
      w *= s.materials[s.triangle_material[h.triangle]].albedo.g;
      o = ray.origin + h.t * ray.dir, nn = glm::normalize(s.cross(h.triangle));
    }
  }
  return M_PI * sum / count;
}

int main(int argc, char** argv) {
  const int cones = argc > 1 ? std::atoi(argv[1]) : kVctConesSplit;
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.75f));
  const float wall = 0.002f;
  add_quad(s, {0, 0, 0}, {0, 0, 1}, {2, 0, 1}, {2, 0, 0}, m);
  add_quad(s, {1, 1, 0}, {2, 1, 0}, {2, 1, 1}, {1, 1, 1}, m);
  add_quad(s, {0, 0, 0}, {0, 1, 0}, {0, 1, 1}, {0, 0, 1}, m);
  add_quad(s, {2, 0, 0}, {2, 0, 1}, {2, 1, 1}, {2, 1, 0}, m);
  add_quad(s, {0, 0, 0}, {2, 0, 0}, {2, 1, 0}, {0, 1, 0}, m);
  add_quad(s, {0, 0, 1}, {0, 1, 1}, {2, 1, 1}, {2, 0, 1}, m);
  add_box(s, {1.0f - wall / 2, 0, 0}, {1.0f + wall / 2, 1, 1}, m, false);
  s = finished(s);
  const RayScene rays(s);
  std::vector<glm::vec3> P, N;
  for (float a = 0.05f; a < 1.0f; a += 0.1f)
    for (float b = 0.05f; b < 1.0f; b += 0.1f)
      for (int room = 0; room < 2; ++room) {
        const float x0 = room ? 1.0f + wall / 2 : 0.0f, x = x0 + a * (1.0f - wall / 2);
        const auto add = [&](glm::vec3 p, glm::vec3 n) { P.push_back(p), N.push_back(n); };
        add({x, 0, b}, {0, 1, 0});
        add({room ? 2.0f : 0.0f, a, b}, {room ? -1.0f : 1.0f, 0, 0});
        add({room ? 1.0f + wall / 2 : 1.0f - wall / 2, a, b}, {room ? 1.0f : -1.0f, 0, 0});
        add({x, b, 0}, {0, 0, 1});
        add({x, b, 1}, {0, 0, -1});
        if (room) add({x, 1, b}, {0, -1, 0});
      }
  if (argc > 2 && std::string(argv[2]) == "B") {
    // Part B's leak: room B closed too (a ceiling over room A), a point light in room A.
    add_quad(s, {0, 1, 0}, {1, 1, 0}, {1, 1, 1}, {0, 1, 1}, m);
    s = finished(s);
    const RayScene rb_rays(s);
    Light lamp;
    lamp.type = Light::Type::kPoint;
    lamp.position = {0.5f, 0.9f, 0.5f};
    lamp.intensity = glm::vec3(1.0f);
    for (int grid : {32, 64, 128}) {
      VctOptions o;
      o.grid = grid;
      VctVolume v = vct_voxelize(s, o);
      for (int bounces : {1, 0}) {
        const int passes = vct_inject(v, rb_rays, std::span<const Light>(&lamp, 1), glm::vec3(0.0f), bounces).passes;
        double ra = 0, rb = 0;
        int a = 0, b = 0;
        for (size_t i = 0; i < P.size(); ++i) {
          const double e = vct_irradiance(v, P[i], N[i], glm::vec3(0.0f), cones).g;
          if (P[i].x < 1) ra += e, ++a; else rb += e, ++b;
        }
        std::printf("B grid %d bounces %d (%d passes): indirect room A %.4g, room B / A %.3g\n", grid, bounces, passes + 1, ra / a, (rb / b) / (ra / a));
        std::fflush(stdout);
      }
    }
    return 0;
  }
  double ta = 0, da = 0;
  int na = 0;
  for (size_t i = 0; i < P.size(); ++i)
    if (P[i].x < 1) ta += traced(s, rays, P[i], N[i], 4000, 11 + i, false), da += traced(s, rays, P[i], N[i], 4000, 11 + i, true), ++na;
  std::printf("part F points, room A: path traced (all bounces) %.4f, direct sky %.4f (%d points, 4000 paths each)\n", ta / na, da / na, na);
  for (int grid : {32, 64, 128, 256}) {
    VctOptions o;
    o.grid = grid;
    VctVolume v = vct_voxelize(s, o);
    std::printf("grid %d: %zu samples, %zu surfaces\n", grid, v.sample_point.size(), v.surface_point.size());
    for (int bounces : {1, 2, 4, 8, 0}) {
      const auto t0 = std::chrono::steady_clock::now();
      const int passes = vct_inject(v, rays, {}, glm::vec3(1.0f), bounces).passes;
      const double inject = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      double ra = 0, rb = 0;
      int a = 0, b = 0;
      for (size_t i = 0; i < P.size(); ++i) {
        const double e = vct_irradiance(v, P[i], N[i], glm::vec3(1.0f), cones).g;
        if (P[i].x < 1) ra += e, ++a; else rb += e, ++b;
      }
      ra /= a, rb /= b;
      std::printf("  bounces %d (%2d passes, %.2f s): room A %.4f (%.1f%% of traced, PRT 1.519: %+.1f%%), room B / A %.2f%%\n", bounces, passes + 1,
                  inject, ra, 100 * ra / (ta / na), 100 * (ra / 1.519 - 1), 100 * rb / ra);
      std::fflush(stdout);
    }
  }
}
