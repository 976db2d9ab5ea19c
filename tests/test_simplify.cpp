// tests/test_simplify.cpp - voxel simplification into patches and the transfer back to the scene.
#include <catch2/catch.hpp>

#include <chrono>
#include <map>

#include "radiosity.hpp"
#include "scenes.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {
double patch_area(const Patches& p) {
  double a = 0.0;
  for (float x : p.area) a += x;
  return a;
}
}  // namespace

TEST_CASE("total patch area equals total mesh area", "[simplify]") {
  for (const char* file : {"/CornellBox-Original.obj", "/CornellBox-Sphere.obj"}) {
    Scene s = load_scene(std::string(RADIOSITY_SAMPLES) + file);
    for (uint32_t budget : {0u, 300u, 3000u}) {
      SimplifyOptions o;
      o.patch_budget = budget;
      Patches p = simplify(s, o);
      CAPTURE(file, budget, p.size());
      CHECK(patch_area(p) == Approx(s.total_area()).epsilon(0.01));
    }
  }
}

TEST_CASE("patch count follows the budget within the documented tolerance", "[simplify]") {
  Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Sphere.obj");
  for (uint32_t budget : {250u, 1000u, 1500u, 4000u}) {
    SimplifyOptions o;
    o.patch_budget = budget;
    Patches p = simplify(s, o);
    CAPTURE(budget, p.size(), p.grid.cell);
    CHECK(std::abs(double(p.size()) - budget) <= kBudgetTolerance * budget);
  }
}

TEST_CASE("the automatic patch count follows the scene's size, not its tessellation", "[simplify]") {
  // One 2 x 2 quad and the same quad as 20,000 triangles give the same patches.
  Scene coarse, fine;
  uint32_t m = add_material(coarse, glm::vec3(0.5f));
  add_material(fine, glm::vec3(0.5f));
  add_quad(coarse, {0, 0, 0}, {2, 0, 0}, {2, 2, 0}, {0, 2, 0}, m);
  const int k = 100;
  for (int i = 0; i < k; ++i)
    for (int j = 0; j < k; ++j) {
      float x0 = 2.0f * i / k, x1 = 2.0f * (i + 1) / k, y0 = 2.0f * j / k, y1 = 2.0f * (j + 1) / k;
      add_quad(fine, {x0, y0, 0}, {x1, y0, 0}, {x1, y1, 0}, {x0, y1, 0}, m);
    }
  Patches pc = simplify(finished(coarse), {}), pf = simplify(finished(fine), {});
  CHECK(pc.size() == pf.size());
  CHECK(pc.size() > 100);
}

TEST_CASE("a 1 mm wall inside a 10 cm voxel gives two opposite patches", "[simplify]") {
  Scene s;
  uint32_t m = add_material(s, glm::vec3(0.5f));
  add_box(s, {0.0f, 0.0f, 0.0f}, {1.0f, 1.0f, 0.001f}, m, /*inward=*/false);
  s = finished(s);
  SimplifyOptions o;
  o.patch_budget = 200;  // about 100 voxels per side: 10 cm cells
  Patches p = simplify(s, o);
  CAPTURE(p.grid.cell);
  REQUIRE(p.grid.cell > 0.05f);
  // Every voxel holding the front face also holds the back face, as a separate patch.
  std::map<uint32_t, std::pair<int, int>> sides;  // voxel -> (patches facing +z, facing -z)
  for (size_t i = 0; i < p.size(); ++i) {
    if (p.normal[i].z > 0.99f) sides[p.voxel[i]].first++;
    if (p.normal[i].z < -0.99f) sides[p.voxel[i]].second++;
  }
  REQUIRE(sides.size() > 50);
  for (auto [voxel, count] : sides) {
    CAPTURE(voxel);
    CHECK(count.first == 1);
    CHECK(count.second == 1);
  }
  // No patch mixes the two sides: each keeps a unit normal along +-z or along the thin edges.
  for (size_t i = 0; i < p.size(); ++i) CHECK(std::max({std::abs(p.normal[i].x), std::abs(p.normal[i].y), std::abs(p.normal[i].z)}) > 0.99f);
}

TEST_CASE("patch albedo and emission are exact area-weighted averages on a scene of two materials", "[simplify]") {
  Scene s;
  uint32_t red = add_material(s, {0.9f, 0.1f, 0.1f}), blue = add_material(s, {0.2f, 0.4f, 0.6f});
  // Two abutting quads in one plane; the seam at x = 0.37 cuts through voxels, whose patches mix them.
  add_quad(s, {0, 0, 0}, {0.37f, 0, 0}, {0.37f, 1, 0}, {0, 1, 0}, red);
  add_quad(s, {0.37f, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0.37f, 1, 0}, blue);
  // And an emitter beside them in the same plane (y from 1 to 1.5), which never mixes.
  uint32_t lamp = add_material(s, {0.5f, 0.5f, 0.5f}, {5.0f, 4.0f, 3.0f});
  add_quad(s, {0, 1, 0}, {1, 1, 0}, {1, 1.5f, 0}, {0, 1.5f, 0}, lamp);
  s = finished(s);
  SimplifyOptions o;
  o.patch_budget = 150;
  Patches p = simplify(s, o);
  const float h = p.grid.cell;
  glm::dvec3 albedo_sum(0.0), emission_sum(0.0);
  int mixed = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    albedo_sum += double(p.area[i]) * glm::dvec3(p.albedo[i]);
    emission_sum += double(p.area[i]) * glm::dvec3(p.emission[i]);
    CAPTURE(i, p.center[i].x, p.center[i].y);
    if (p.center[i].y > 1.0f) {  // the emitter's patches: exactly its material
      CHECK(p.emission[i] == glm::vec3(5.0f, 4.0f, 3.0f));
      CHECK(p.albedo[i].r == Approx(0.5f));
      continue;
    }
    CHECK(p.emission[i] == glm::vec3(0.0f));
    // Patches away from the seam hold one material exactly; across it, the area-weighted mix.
    const glm::ivec3 c = p.grid.coords(p.voxel[i]);
    const float x0 = p.grid.origin.x + c.x * h, x1 = x0 + h;
    const double lo = std::clamp(0.37f - x0, 0.0f, h), hi = std::clamp(x1 - 0.37f, 0.0f, h);
    const double t = hi / (lo + hi);  // fraction of the voxel's width on the blue side
    CAPTURE(x0, x1, t);
    CHECK(p.albedo[i].r == Approx((1 - t) * 0.9 + t * 0.2).epsilon(1e-4));
    CHECK(p.albedo[i].b == Approx((1 - t) * 0.1 + t * 0.6).epsilon(1e-4));
    mixed += t > 0.05 && t < 0.95;
  }
  CHECK(mixed > 3);
  CHECK(albedo_sum.r == Approx(0.37 * 0.9 + 0.63 * 0.2 + 0.5 * 0.5).epsilon(1e-5));
  CHECK(albedo_sum.b == Approx(0.37 * 0.1 + 0.63 * 0.6 + 0.5 * 0.5).epsilon(1e-5));
  CHECK(emission_sum.r == Approx(0.5 * 5.0).epsilon(1e-5));
  CHECK(emission_sum.b == Approx(0.5 * 3.0).epsilon(1e-5));
}

TEST_CASE("an emitter just below a parallel surface keeps its own patches", "[simplify]") {
  // The Cornell light sits 1 cm below the ceiling, inside the ceiling's voxels.
  Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  Patches p = simplify(s, {});
  double emitting_area = 0.0;
  for (size_t i = 0; i < p.size(); ++i)
    if (p.emission[i].r > 0.0f) {
      CHECK(p.emission[i] == glm::vec3(17.0f, 12.0f, 4.0f));
      CHECK(p.center[i].y == Approx(1.98f).margin(1e-4));
      emitting_area += p.area[i];
    }
  double light_area = 0.0;
  for (uint32_t t = 0; t < s.triangle_count(); ++t)
    if (s.materials[s.triangle_material[t]].emission.r > 0.0f) light_area += s.area(t);
  CHECK(emitting_area == Approx(light_area).epsilon(1e-4));
}

TEST_CASE("sample points lie on the patch's own clipped geometry", "[simplify]") {
  Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Sphere.obj");
  SimplifyOptions o;
  o.patch_budget = 800;
  Patches p = simplify(s, o);
  const float h = p.grid.cell, tol = 1e-4f * h;
  for (size_t i = 0; i < p.size(); ++i) {
    const glm::ivec3 c = p.grid.coords(p.voxel[i]);
    const glm::vec3 lo = p.grid.origin + glm::vec3(c) * h, hi = lo + h;
    for (uint32_t q = p.sample_begin[i]; q < p.sample_begin[i + 1]; ++q) {
      const glm::vec3 x = p.sample_point[q];
      CAPTURE(i, q);
      REQUIRE(glm::all(glm::greaterThanEqual(x, lo - tol)));
      REQUIRE(glm::all(glm::lessThanEqual(x, hi + tol)));
      REQUIRE(glm::dot(p.sample_normal[q], p.normal[i]) > 0.4f);
    }
  }
}

TEST_CASE("transfer weights sum to one and never mix opposite orientations", "[simplify][transfer]") {
  Scene s;
  uint32_t m = add_material(s, glm::vec3(0.5f));
  add_box(s, {0.0f, 0.0f, 0.0f}, {1.0f, 1.0f, 0.001f}, m, false);  // thin wall, both faces in each voxel
  add_box(s, {-1.0f, -1.0f, -1.0f}, {2.0f, 2.0f, 1.0f}, m, true);  // a room around it
  s = finished(s);
  SimplifyOptions o;
  o.patch_budget = 600;
  Patches p = simplify(s, o);
  uint32_t queries = 0;
  for (int i = 0; i <= 40; ++i)
    for (int j = 0; j <= 40; ++j)
      for (float side : {1.0f, -1.0f}) {
        glm::vec3 x(0.025f * i, 0.025f * j, side > 0 ? 0.001f : 0.0f), n(0, 0, side);
        Transfer t = transfer_weights(p, x, n);
        CAPTURE(i, j, side);
        REQUIRE(t.count > 0);
        float sum = 0.0f;
        for (uint32_t k = 0; k < t.count; ++k) {
          sum += t.weight[k];
          REQUIRE(t.weight[k] >= 0.0f);
          REQUIRE(glm::dot(p.normal[t.patch[k]], n) > 0.5f);
        }
        REQUIRE(sum == Approx(1.0f).epsilon(1e-5));
        ++queries;
      }
  CHECK(queries == 2 * 41 * 41);
}

TEST_CASE("a linear ramp of patch values is reproduced across a single-quad wall", "[simplify][transfer]") {
  Scene s;
  uint32_t m = add_material(s, glm::vec3(0.5f));
  add_quad(s, {0, 0, 0}, {4, 0, 0}, {4, 2, 0}, {0, 2, 0}, m);  // one quad, two triangles
  s = finished(s);
  SimplifyOptions o;
  o.patch_budget = 200;
  Patches p = simplify(s, o);
  REQUIRE(p.size() > 100);
  auto ramp = [](glm::vec3 x) { return 1.0f + 0.5f * x.x - 0.25f * x.y; };
  std::vector<float> value(p.size());
  float lo = INFINITY, hi = -INFINITY;
  for (size_t i = 0; i < p.size(); ++i) {
    value[i] = ramp(p.center[i]);
    lo = std::min(lo, value[i]), hi = std::max(hi, value[i]);
  }
  const float h = p.grid.cell;
  int interior = 0;
  for (int i = 0; i <= 80; ++i)
    for (int j = 0; j <= 40; ++j) {
      glm::vec3 x(0.05f * i, 0.05f * j, 0.0f);
      Transfer t = transfer_weights(p, x, {0, 0, 1});
      REQUIRE(t.count > 0);
      float v = 0.0f;
      for (uint32_t k = 0; k < t.count; ++k) v += t.weight[k] * value[t.patch[k]];
      CAPTURE(x.x, x.y, v, ramp(x));
      // Where the eight voxels around x are fully covered by the wall, exact; elsewhere bounded.
      const bool inner = x.x > 1.5f * h && x.x < 4.0f - 1.5f * h && x.y > 1.5f * h && x.y < 2.0f - 1.5f * h;
      if (inner) {
        CHECK(v == Approx(ramp(x)).epsilon(1e-4));
        ++interior;
      }
      CHECK(v >= lo - 1e-5f);
      CHECK(v <= hi + 1e-5f);
    }
  CHECK(interior > 1000);
}

TEST_CASE("simplification of CornellBox-Sphere runs well under a second", "[simplify]") {
  Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Sphere.obj");
  auto t0 = std::chrono::steady_clock::now();
  Patches p = simplify(s, {});
  double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  CAPTURE(seconds, p.size());
  // A sanity bound with margin for a loaded CI machine; the figure itself comes from `radiosity patches`.
  CHECK(seconds < 1.0);
}

TEST_CASE("a floor under a wall thinner than a voxel becomes separate patches on each side", "[simplify]") {
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.75f));
  add_box(s, {0, 0, 0}, {2, 1, 1}, m, /*inward=*/true);           // two rooms' shell
  add_box(s, {0.999f, 0, 0}, {1.001f, 1, 1}, m, /*inward=*/false);  // a 2 mm wall between them
  s = finished(s);
  SimplifyOptions o;
  o.patch_budget = 800;
  const Patches p = simplify(s, o);
  REQUIRE(p.grid.cell > 0.05f);
  int straddling = 0, floor_patches = 0;
  for (uint32_t i = 0; i < p.size(); ++i) {
    if (p.normal[i].y < 0.99f) continue;  // floor patches
    ++floor_patches;
    bool left = false, right = false;
    for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; ++f)
      for (const glm::vec3& v : {p.fan_a[f], p.fan_b[f], p.fan_c[f]}) {
        left |= v.x < 0.999f - 1e-4f;
        right |= v.x > 1.001f + 1e-4f;
      }
    straddling += left && right;
  }
  CHECK(floor_patches > 50);
  CHECK(straddling == 0);
}
