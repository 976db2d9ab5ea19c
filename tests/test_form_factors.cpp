// tests/test_form_factors.cpp - form factors against the analytic answers of ../shared/REFERENCE.md.
#include <catch2/catch.hpp>
#include <tbb/global_control.h>

#include <cmath>
#include <cstring>

#include "radiosity.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "stages/form_factors.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {

struct Solved {
  Scene scene;
  Patches patches;
  FormFactors f;
};

Solved solve(Scene s, uint32_t budget, uint32_t rays_per_patch, uint64_t seed = 7) {
  Solved out;
  out.scene = finished(std::move(s));
  SimplifyOptions so;
  so.patch_budget = budget;
  out.patches = simplify(out.scene, so);
  RayScene rays(out.scene);
  FormFactorOptions fo;
  fo.rays_per_patch = rays_per_patch;
  fo.seed = seed;
  out.f = form_factors(out.patches, rays, fo);
  return out;
}

// Form factor from the surface facing `from` to the surface facing `to` (patches told apart by
// normal): F(1->2) = sum_{i in 1} A_i sum_{j in 2} F_ij / A_1.
double surface_ff(const Solved& s, glm::vec3 from, glm::vec3 to) {
  double num = 0.0, area = 0.0;
  const Patches& p = s.patches;
  for (uint32_t i = 0; i < p.size(); ++i) {
    if (glm::dot(p.normal[i], from) < 0.99f) continue;
    area += p.area[i];
    for (uint32_t j = 0; j < p.size(); ++j)
      if (glm::dot(p.normal[j], to) > 0.99f) num += double(p.area[i]) * s.f(i, j);
  }
  return num / area;
}

// Parallel rectangles a x b at distance c (REFERENCE.md closed form).
double parallel_rectangles(double a, double b, double c) {
  double X = a / c, Y = b / c;
  return 2.0 / (M_PI * X * Y) *
         (std::log(std::sqrt((1 + X * X) * (1 + Y * Y) / (1 + X * X + Y * Y))) + X * std::sqrt(1 + Y * Y) * std::atan(X / std::sqrt(1 + Y * Y)) +
          Y * std::sqrt(1 + X * X) * std::atan(Y / std::sqrt(1 + X * X)) - X * std::atan(X) - Y * std::atan(Y));
}

// Two parallel a x b rectangles at distance c, facing each other (lower faces +z, upper faces -z).
Scene parallel_scene(float a, float b, float c) {
  Scene s;
  uint32_t m = add_material(s, glm::vec3(0.5f));
  add_quad(s, {0, 0, 0}, {a, 0, 0}, {a, b, 0}, {0, b, 0}, m);
  add_quad(s, {0, 0, c}, {0, b, c}, {a, b, c}, {a, 0, c}, m);
  return s;
}

// A1 in the floor (w along x, l along y, facing +z) and A2 in the wall x = 0 (h along z, facing +x).
Scene perpendicular_scene(float l, float w, float h) {
  Scene s;
  uint32_t m = add_material(s, glm::vec3(0.5f));
  add_quad(s, {0, 0, 0}, {w, 0, 0}, {w, l, 0}, {0, l, 0}, m);
  add_quad(s, {0, 0, 0}, {0, l, 0}, {0, l, h}, {0, 0, h}, m);
  return s;
}

}  // namespace

TEST_CASE("form factors of parallel squares and rectangles match Howell C-11 within 2%", "[formfactors]") {
  struct Case { float a, b, c; double expected; };
  for (Case k : {Case{1, 1, 1, 0.199825}, Case{2, 2, 1, 0.415253}, Case{1, 2, 1, 0.285875}}) {
    CHECK(parallel_rectangles(k.a, k.b, k.c) == Approx(k.expected).epsilon(1e-5));  // the oracle itself
    Solved s = solve(parallel_scene(k.a, k.b, k.c), 64, 16384);
    double f = surface_ff(s, {0, 0, 1}, {0, 0, -1});
    CAPTURE(k.a, k.b, k.c, s.patches.size(), f);
    CHECK(f == Approx(k.expected).epsilon(0.02));
  }
}

TEST_CASE("form factors of perpendicular rectangles sharing an edge match Howell C-14", "[formfactors]") {
  struct Case { float l, w, h; double expected, tolerance; };
  for (Case k : {Case{1, 1, 1, 0.200044, 0.03}, Case{1, 1, 2, 0.232853, 0.02}, Case{2, 1, 1, 0.240636, 0.02}}) {
    Solved s = solve(perpendicular_scene(k.l, k.w, k.h), 96, 16384);
    double f = surface_ff(s, {0, 0, 1}, {1, 0, 0});
    CAPTURE(k.l, k.w, k.h, s.patches.size(), f);
    CHECK(f == Approx(k.expected).epsilon(k.tolerance));
  }
}

TEST_CASE("form factors of coaxial parallel disks match the closed form within 2%", "[formfactors]") {
  struct Case { float r1, r2, d; double expected; };
  for (Case k : {Case{1, 1, 1, 0.381966}, Case{0.1f, 0.2f, 0.5f, 0.133931}}) {
    Scene s;
    uint32_t m = add_material(s, glm::vec3(0.5f));
    add_disk(s, {0, 0, 0}, {0, 0, 1}, k.r1, 256, m);
    add_disk(s, {0, 0, k.d}, {0, 0, -1}, k.r2, 256, m);
    Solved sol = solve(std::move(s), 64, 16384);
    double f = surface_ff(sol, {0, 0, 1}, {0, 0, -1});
    CAPTURE(k.r1, k.r2, k.d, sol.patches.size(), f);
    CHECK(f == Approx(k.expected).epsilon(0.02));
  }
}

TEST_CASE("every row of the form factors of a closed box sums to one", "[formfactors]") {
  Scene s;
  add_box(s, {0, 0, 0}, {1, 1, 1}, add_material(s, glm::vec3(0.5f)), /*inward=*/true);
  Solved sol = solve(std::move(s), 150, 4096);
  REQUIRE(sol.patches.size() >= 96);  // several patches per face
  for (uint32_t i = 0; i < sol.f.n; ++i) {
    double sum = 0.0;
    for (uint32_t j = 0; j < sol.f.n; ++j) sum += sol.f(i, j);
    CAPTURE(i);
    REQUIRE(sum == Approx(1.0).epsilon(0.01));
  }
  // Closure by faces: the floor sees the ceiling (C-11) and four walls (C-14).
  CHECK(surface_ff(sol, {0, 0, 1}, {0, 0, -1}) == Approx(0.199825).epsilon(0.02));
  CHECK(surface_ff(sol, {0, 0, 1}, {1, 0, 0}) == Approx(0.200044).epsilon(0.03));
}

TEST_CASE("form factors are finite, non-negative, with row sums at most one, and reciprocal on the Cornell box", "[formfactors]") {
  Scene scene = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  SimplifyOptions so;
  so.patch_budget = 600;
  Patches p = simplify(scene, so);
  RayScene rays(scene);
  FormFactors f = form_factors(p, rays, {});
  uint32_t pairs = 0;
  double worst = 0.0;
  for (uint32_t i = 0; i < f.n; ++i) {
    double sum = 0.0;
    for (uint32_t j = 0; j < f.n; ++j) {
      float x = f(i, j);
      REQUIRE(std::isfinite(x));
      REQUIRE(x >= 0.0f);
      sum += x;
      if (x > 1e-3f) {
        double lhs = double(p.area[i]) * x, rhs = double(p.area[j]) * f(j, i);
        worst = std::max(worst, std::abs(lhs - rhs) / lhs);
        ++pairs;
      }
    }
    REQUIRE(sum <= 1.0 + 1e-5);
  }
  CAPTURE(pairs, worst);
  CHECK(pairs > 1000);
  // Symmetrised (the default): a_i F_ij = a_j F_ji = x_i x_j G_ij exactly before F is rounded to
  // float (radiosity.hpp, form_factors), so the two sides differ by the roundings of F_ij, F_ji and
  // the products (a few 2^-24 = 6e-8): 1e-5 is the bound. Unsymmetrised estimates differ by their
  // Monte Carlo noise, percents.
  REQUIRE(f.reciprocal);
  CHECK(worst <= 1e-5);
}

TEST_CASE("a plate blocking half the receiver halves the form factor", "[formfactors]") {
  // Symmetry: the unblocked half of the receiver sees exactly half of F(1 -> 2) = 0.199825.
  Scene s = parallel_scene(1, 1, 1);
  uint32_t m = add_material(s, glm::vec3(0.5f));
  const float z = 0.998f;  // just below the receiver, covering x < 0.5 (and beyond, so no ray slips past)
  add_quad(s, {-2, -2, z}, {0.5f, -2, z}, {0.5f, 3, z}, {-2, 3, z}, m);
  Solved sol = solve(std::move(s), 64, 16384);
  double f = 0.0, area = 0.0;
  const Patches& p = sol.patches;
  for (uint32_t i = 0; i < p.size(); ++i) {
    if (p.normal[i].z < 0.99f || p.center[i].z > 0.5f) continue;  // sources: the lower square
    area += p.area[i];
    for (uint32_t j = 0; j < p.size(); ++j)
      if (p.normal[j].z < -0.99f && p.center[j].z > 0.99f) f += double(p.area[i]) * sol.f(i, j);
  }
  f /= area;
  CAPTURE(f);
  CHECK(f == Approx(0.5 * 0.199825).epsilon(0.03));
}

TEST_CASE("form factors are bit-identical for one and two threads with the same seed", "[formfactors]") {
  Scene scene = load_scene(RADIOSITY_SAMPLES "/CornellBox-Sphere.obj");
  SimplifyOptions so;
  so.patch_budget = 400;
  auto run = [&](int threads) {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
    Patches p = simplify(scene, so);
    RayScene rays(scene);
    FormFactorOptions fo;
    fo.seed = 42;
    return form_factors(p, rays, fo).f;
  };
  std::vector<float> one = run(1), two = run(2);
  REQUIRE(one.size() == two.size());
  CHECK(std::memcmp(one.data(), two.data(), one.size() * sizeof(float)) == 0);
  FormFactorOptions other;
  other.seed = 43;
  CHECK(one != [&] {
    Patches p = simplify(scene, so);
    RayScene rays(scene);
    return form_factors(p, rays, other).f;
  }());
}

TEST_CASE("the memory guard refuses a matrix larger than available memory with a clear message", "[formfactors]") {
  CHECK(available_memory_bytes() > (64u << 20));
  CHECK_THROWS_WITH(check_memory(uint64_t(1) << 60, "the form-factor matrix"),
                    Catch::Matchers::Contains("the form-factor matrix needs") && Catch::Matchers::Contains("smaller --patches"));
  CHECK_NOTHROW(check_memory(1 << 20, "a small matrix"));
}

TEST_CASE("sky visibility is the open share of the hemisphere: under a coaxial disk, h^2 / (r^2 + h^2)", "[formfactors][sky]") {
  // A small floor square under a disk of radius r at height h: the disk covers r^2 / (r^2 + h^2) of
  // the cosine-weighted hemisphere (differential area to coaxial disk, REFERENCE.md), the rest is sky.
  for (float h : {1.0f, 0.5f}) {
    Scene s;
    const uint32_t m = add_material(s, glm::vec3(0.5f));
    const float a = 0.01f, r = 1.0f;
    add_quad(s, {-a, -a, 0}, {a, -a, 0}, {a, a, 0}, {-a, a, 0}, m);
    add_disk(s, {0, 0, h}, {0, 0, -1}, r, 256, m);
    s = finished(s);
    const Patches p = simplify(s, {});
    RayScene rays(s);
    FormFactorOptions o;
    o.rays_per_patch = 65536;
    const FormFactors f = form_factors(p, rays, o);
    // 256-gon: its area is r^2 pi (sin(2 pi / 256) 256 / (2 pi)) = 0.9999 r^2 pi.
    const double r2 = r * r * std::sin(6.283185307 / 256) * 256 / 6.283185307;
    const double expected = h * h / (r2 + h * h);
    uint32_t floor_patches = 0;
    for (uint32_t i = 0; i < p.size(); ++i) {
      if (p.normal[i].z < 0.99f) {  // the disk's own patches face down: all sky but the tiny floor
        CHECK(f.sky[i] == Approx(1.0).margin(1e-3));
        continue;
      }
      ++floor_patches;
      CAPTURE(h, f.sky[i], expected);
      CHECK(f.sky[i] == Approx(expected).epsilon(0.01));
    }
    CHECK(floor_patches == 1);
  }
}
