// tests/test_simplify.cpp - voxel simplification into patches and the transfer back to the scene.
#include <catch2/catch.hpp>

#include <filesystem>
#include <map>

#include "ci.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "scenes.hpp"
#include "formats/scene.hpp"
#include "stages/simplify.hpp"
#include "stages/receivers.hpp"
#include "stages/visibility.hpp"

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
      // Clipping is exact (Sutherland-Hodgman against the grid planes, radiosity.hpp, simplify): the
      // pieces tile every triangle, so the sum differs from the mesh's area by float rounding of the
      // piece areas only (~1e-7 each, summed over a few thousand): 1e-4 is the bound. A dropped
      // piece or a cut counted twice costs at least a share of a cell face, above 1e-3 here.
      CHECK(patch_area(p) == Approx(s.total_area()).epsilon(1e-4));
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
  const RayScene rays(s);
  const Receivers r = patch_receivers(s, p, rays);
  uint32_t queries = 0;
  for (int i = 0; i <= 40; ++i)
    for (int j = 0; j <= 40; ++j)
      for (float side : {1.0f, -1.0f}) {
        glm::vec3 x(0.025f * i, 0.025f * j, side > 0 ? 0.001f : 0.0f), n(0, 0, side);
        const uint32_t tri = triangle_at(s, x, n);
        CAPTURE(i, j, side);
        REQUIRE(tri != UINT32_MAX);
        LookupWeights t = transfer_at(r, tri, x, n);
        REQUIRE(t.count > 0);
        float sum = 0.0f;
        for (uint32_t k = 0; k < t.count; ++k) {
          sum += t.weight[k];
          REQUIRE(t.weight[k] >= 0.0f);
          REQUIRE(glm::dot(r.normal[t.receiver[k]], n) > 0.5f);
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
  const RayScene rays(s);
  const Receivers r = patch_receivers(s, p, rays);
  int interior = 0;
  for (int i = 0; i <= 80; ++i)
    for (int j = 0; j <= 40; ++j) {
      glm::vec3 x(0.05f * i, 0.05f * j, 0.0f);
      const uint32_t tri = triangle_at(s, x, {0, 0, 1});
      REQUIRE(tri != UINT32_MAX);
      LookupWeights t = transfer_at(r, tri, x, {0, 0, 1});
      REQUIRE(t.count > 0);
      float v = 0.0f;
      for (uint32_t k = 0; k < t.count; ++k) v += t.weight[k] * value[t.receiver[k]];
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

namespace {
void check_same_patches(const Patches& a, const Patches& b) {
  CAPTURE(a.size(), b.size(), a.grid.cell, b.grid.cell);
  const PatchSetDifference d = compare_patch_sets(a, b);
  CAPTURE(d.area, d.center, d.albedo);
  REQUIRE(d.same);
  CHECK(d.area <= 1e-4);
  CHECK(d.center <= 1e-4);
  CHECK(d.albedo <= 1e-5);
}
}  // namespace

TEST_CASE("a wall of 1 quad and the same wall in 20,000 triangles give the same patches", "[simplify]") {
  Scene coarse;
  const uint32_t m = add_material(coarse, glm::vec3(0.5f));
  add_quad(coarse, {0, 0, 0}, {2, 0, 0}, {2, 2, 0}, {0, 2, 0}, m);
  coarse = finished(coarse);
  const Scene fine = subdivide(coarse, 100);
  REQUIRE(fine.triangle_count() == 20000);
  for (uint32_t budget : {0u, 300u}) {
    SimplifyOptions o;
    o.patch_budget = budget;
    CAPTURE(budget);
    check_same_patches(simplify(coarse, o), simplify(fine, o));
  }
}

TEST_CASE("two rooms with a thin wall give the same patches however finely they are tessellated", "[simplify]") {
  // The cut along walls and the grouping see surfaces, not triangles: the floor under the 2 mm
  // wall is split the same way whether it is 2 triangles or 5,000.
  Scene coarse;
  const uint32_t m = add_material(coarse, glm::vec3(0.75f));
  add_box(coarse, {0, 0, 0}, {2, 1, 1}, m, /*inward=*/true);
  add_box(coarse, {0.999f, 0, 0.2f}, {1.001f, 0.8f, 1}, m, /*inward=*/false);  // a wall with a gap at one end
  coarse = finished(coarse);
  const Scene fine = subdivide(coarse, 20);
  SimplifyOptions o;
  o.patch_budget = 500;
  check_same_patches(simplify(coarse, o), simplify(fine, o));
}

TEST_CASE("a convex polygon cut by 50 planes keeps its area, and its last part is the 50-gon they bound", "[simplify]") {
  // 50 planes tangent to a circle of radius 0.5 round the centre of a 2 x 2 square: each cut takes a
  // part off the inner piece, which gains a corner per cut (no fixed capacity anywhere).
  std::vector<glm::vec3> inner = {{-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}}, below, above;
  const glm::vec3 n(0, 0, 1);
  double removed = 0.0;
  const int cuts = 50;
  for (int k = 0; k < cuts; ++k) {
    const float a = 6.28318531f * float(k) / cuts;
    const glm::vec3 d(std::cos(a), std::sin(a), 0);
    split_polygon(inner, d, 0.5f, below, above);
    CAPTURE(k, below.size(), above.size());
    REQUIRE(below.size() >= 3);
    if (above.size() >= 3) removed += polygon_area(above, n);
    inner = below;
  }
  CHECK(inner.size() == size_t(cuts));
  const double ngon = cuts * 0.25 * std::tan(3.14159265358979 / cuts);
  CHECK(polygon_area(inner, n) == Approx(ngon).epsilon(1e-5));
  CHECK(removed + polygon_area(inner, n) == Approx(4.0).epsilon(1e-5));
}

TEST_CASE("a floor under 60 thin walls standing on it keeps its whole area", "[simplify]") {
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.5f));
  add_quad(s, {-1, 0, 1}, {1, 0, 1}, {1, 0, -1}, {-1, 0, -1}, m);  // floor facing +y
  Rng rng(7, 0);
  for (int k = 0; k < 60; ++k) {  // 2 mm walls at random places and angles, 0.4 long and high
    const float a = 3.14159265f * rng.uniform();
    const glm::vec3 c(1.6f * rng.uniform() - 0.8f, 0, 1.6f * rng.uniform() - 0.8f), d(std::cos(a), 0, std::sin(a)), t(-d.z, 0, d.x);
    const glm::vec3 p0 = c - 0.2f * t, p1 = c + 0.2f * t, up(0, 0.4f, 0), w = 0.001f * d;
    add_quad(s, p0 - w, p1 - w, p1 - w + up, p0 - w + up, m);
    add_quad(s, p1 + w, p0 + w, p0 + w + up, p1 + w + up, m);
  }
  s = finished(s);
  for (uint32_t budget : {40u, 400u}) {
    SimplifyOptions o;
    o.patch_budget = budget;
    const Patches p = simplify(s, o);
    double floor_area = 0.0;
    for (uint32_t i = 0; i < p.size(); ++i)
      if (p.normal[i].y > 0.99f) floor_area += p.area[i];
    CAPTURE(budget, p.size(), p.grid.cell);
    CHECK(floor_area == Approx(4.0).epsilon(1e-4));
    CHECK(patch_area(p) == Approx(s.total_area()).epsilon(1e-4));
  }
}

TEST_CASE("Sponza simplifies with every invariant holding: area, unit normals, samples, transfer weights", "[simplify][sponza]") {
  const std::string path = RADIOSITY_SHARED "/scenes/sponza/Sponza.gltf";
  if (!std::filesystem::exists(path)) {
    // tests/ci.hpp: in CI a missing Sponza fails, unless RADIOSITY_ALLOW_SKIP=sponza says otherwise.
    if (test::must_run("sponza")) FAIL("no " << path << " and CI=true: set RADIOSITY_ALLOW_SKIP=sponza to skip it on purpose");
    WARN("no " << path << ": test not run");
    return;
  }
  const Scene s = load_scene(path);
  // Its textures load for per-pixel albedo: every textured material has its image and every vertex a uv.
  CHECK(s.texcoords.size() == s.positions.size());
  size_t textured = 0;
  for (const Material& m : s.materials) textured += m.albedo_texture >= 0;
  CHECK(textured == s.materials.size());
  CHECK(s.textures.size() >= 25);
  for (uint32_t budget : {0u, 4000u}) {
    SimplifyOptions o;
    o.patch_budget = budget;
    const Patches p = simplify(s, o);
    CAPTURE(budget, p.size(), p.grid.cell);
    if (budget) CHECK(std::abs(double(p.size()) - budget) <= kBudgetTolerance * budget);
    // Exact clipping, as in "total patch area" above, but a piece under an alpha mask weighs its
    // area times its covered share (radiosity.cpp, simplify): the patches hold all of the unmasked
    // materials' area (to 1e-4, rounding) and at most the whole mesh's.
    double unmasked = 0.0;
    for (uint32_t t = 0; t < s.triangle_count(); ++t)
      if (!s.materials[s.triangle_material[t]].masked) unmasked += s.area(t);
    CAPTURE(unmasked, s.total_area(), patch_area(p));
    CHECK(unmasked < s.total_area());  // Sponza has masked materials (the plants, the chains)
    CHECK(patch_area(p) >= unmasked * (1.0 - 1e-4));
    CHECK(patch_area(p) <= s.total_area() * (1.0 + 1e-4));
    const RayScene rays(s);
    const Receivers r = patch_receivers(s, p, rays);
    uint32_t bad = 0, queries = 0, unmatched = 0, elsewhere = 0;
    for (uint32_t i = 0; i < p.size(); ++i) {
      bad += !(p.area[i] > 0.0f) || std::abs(glm::length(p.normal[i]) - 1.0f) > 1e-4f || p.sample_begin[i + 1] <= p.sample_begin[i];
      // The transfer at points of the patch's own clipped geometry (a fan triangle's centroid, on
      // its scene triangle): the piece table finds the patch itself, the weights sum to one, all of
      // matching orientation.
      for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; f += 4) {
        const glm::vec3 x = (p.fan_a[f] + p.fan_b[f] + p.fan_c[f]) / 3.0f, n = glm::normalize(s.cross(p.fan_triangle[f]));
        ++queries;
        const uint32_t own = p.patch_at(p.fan_triangle[f], x);
        elsewhere += own != i;
        const LookupWeights t = transfer_at(r, p.fan_triangle[f], x, n);
        if (t.count == 0) {
          ++unmatched;
          continue;
        }
        float sum = 0.0f;
        for (uint32_t k = 0; k < t.count; ++k) {
          sum += t.weight[k];
          // Every receiver but the point's own faces its way within the angle (transfer_weights_at).
          bad += !(t.weight[k] >= 0.0f) || (t.receiver[k] != own && glm::dot(r.normal[t.receiver[k]], n) < r.cos_max - 1e-5f);
        }
        bad += std::abs(sum - 1.0f) > 1e-4f;
      }
    }
    CAPTURE(queries, unmatched, elsewhere);
    CHECK(bad == 0);
    CHECK(unmatched == 0);
    // A fan triangle's centroid within rounding of a cell face can fall in the neighbouring voxel,
    // whose piece then holds it: at most one query in 10,000.
    CHECK(elsewhere <= queries / 10000);
  }
}

TEST_CASE("a scene 1e-6 or 1e6 units across gives the unit scene's patches scaled", "[simplify]") {
  // Every tolerance of the simplification is relative to the cell, so only the scale changes.
  auto room = [](float s) {
    Scene r;
    const uint32_t m = add_material(r, glm::vec3(0.5f));
    add_box(r, glm::vec3(0.0f), glm::vec3(2, 1, 1) * s, m, /*inward=*/true);
    add_box(r, glm::vec3(0.999f, 0, 0) * s, glm::vec3(1.001f, 1, 1) * s, m, /*inward=*/false);
    return finished(r);
  };
  SimplifyOptions o;
  o.patch_budget = 400;
  const Patches unit = simplify(room(1.0f), o);
  for (float s : {1e-6f, 1e6f}) {
    const Patches p = simplify(room(s), o);
    CAPTURE(s, unit.size(), p.size(), unit.grid.cell, p.grid.cell);
    CHECK(p.size() == unit.size());
    CHECK(p.grid.cell == Approx(unit.grid.cell * s).epsilon(1e-4));
    double area = 0.0;
    for (float a : p.area) area += a;
    CHECK(area == Approx(room(s).total_area()).epsilon(1e-4));
  }
}

namespace {
// A 2 x 1 quad in the z = 0 plane, uv (0, 0) .. (1, 1) over it (u = x / 2, v = y), of a material
// whose albedo is `t` (clamped at its edges).
Scene textured_quad(Texture t) {
  Scene s;
  const uint32_t m = test::add_textured_material(s, glm::vec3(1.0f));
  t.wrap_s = t.wrap_t = Texture::Wrap::kClamp;
  s.textures.push_back(std::move(t));
  s.positions = {{0, 0, 0}, {2, 0, 0}, {2, 1, 0}, {0, 1, 0}};
  s.texcoords = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  s.triangles = {{0, 1, 2}, {0, 2, 3}};
  s.triangle_material = {m, m};
  s.triangle_group = {0, 0};
  s.groups = {"quad"};
  return test::finished(s);
}

// Patch i's albedo integrated independently of piece_surface: the area-weighted mean over its fan
// triangles of `albedo(x)`, each triangle on an L x L lattice of its sub-triangles' centroids.
template <class Albedo>
glm::dvec3 integrated_albedo(const Patches& p, uint32_t i, int L, Albedo albedo) {
  glm::dvec3 sum(0.0);
  double area = 0.0;
  for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; ++f) {
    const glm::vec3 a = p.fan_a[f], b = p.fan_b[f], c = p.fan_c[f];
    const double w = 0.5 * glm::length(glm::cross(b - a, c - a));
    glm::dvec3 tri(0.0);
    for (int u = 0; u < L; ++u)
      for (int v = 0; u + v < L; ++v) tri += glm::dvec3(albedo(a + (b - a) * ((u + 1.0f / 3) / L) + (c - a) * ((v + 1.0f / 3) / L)));
    sum += w * tri / double(L * (L + 1) / 2);
    area += w;
  }
  return sum / area;
}
}  // namespace

TEST_CASE("a patch on a two-colour texture gets the area-weighted mean of the texture where it lies", "[simplify][texture]") {
  // A 2 x 1 quad whose 64 x 1 texture is red on its left half (u < 0.5) and blue on its right. Each
  // patch's albedo must equal the texture integrated over the patch's own clipped triangles (done
  // here independently, on a 64 x 64 lattice per triangle), not the material's 50/50 mean.
  const Texture t = test::make_texture(64, 1, [](int x, int) { return std::array<uint8_t, 3>{uint8_t(x < 32 ? 255 : 0), 0, uint8_t(x < 32 ? 0 : 255)}; });
  const Scene s = textured_quad(t);
  SimplifyOptions o;
  o.patch_budget = 20;
  const Patches p = simplify(s, o);
  REQUIRE(p.size() >= 4);
  // u of a point of the quad is x / 2 (a texel is 1/32 wide in x).
  const Texture& clamped = s.textures[0];
  size_t red = 0, blue = 0;
  for (uint32_t i = 0; i < p.size(); ++i) {
    const glm::dvec3 expected = integrated_albedo(p, i, 64, [&](glm::vec3 x) { return glm::vec3(sample_texture(clamped, {x.x / 2.0f, 0.5f})); });
    CAPTURE(i, p.center[i].x, p.albedo[i].r, p.albedo[i].b, expected.r, expected.b);
    CHECK(std::abs(p.albedo[i].r - expected.r) < 0.01);
    CHECK(std::abs(p.albedo[i].b - expected.b) < 0.01);
    red += p.albedo[i].r > 0.95f;
    blue += p.albedo[i].b > 0.95f;
  }
  CHECK(red >= 1);  // patches wholly on one half take its colour, not the mean
  CHECK(blue >= 1);
}

TEST_CASE("a patch hundreds of texels long integrates a fine texture to within 1.5% of its integral", "[simplify][texture]") {
  // The quad above with a 1024 x 8 texture: red on its left half; on its right half blue with a
  // green stripe 4 texels wide every 16 (a quarter green where a patch covers whole periods), the
  // edges off the powers of two (red ends at texel 501; the stripes are texels 511-514, 527-530,
  // ...). Pieces of about 150 texels take 16 points along an edge (piece_surface), a step of 9
  // texels over a pattern of 16; the patch's albedo must still be the texture's integral over its
  // triangles, here on a 256 x 256 lattice per triangle (a step under a texel). Measured on this
  // scene's pieces (a step of 9 texels over a period of 16 aliases; another grid may measure
  // otherwise): 1.06% at worst; 6 points an edge alias the stripes (25%), and a pyramid of texel
  // boxes read at 8 points an edge, tried for speed, measured 9.9%.
  const Scene s = textured_quad(test::make_texture(1024, 8, [](int x, int) {
    const bool green = x >= 501 && ((x + 1) / 4) % 4 == 0;
    return std::array<uint8_t, 3>{uint8_t(x < 501 ? 255 : 0), uint8_t(green ? 255 : 0), uint8_t(x >= 501 && !green ? 255 : 0)};
  }));
  SimplifyOptions o;
  o.patch_budget = 20;
  const Patches p = simplify(s, o);
  REQUIRE(p.size() >= 4);
  REQUIRE(p.grid.cell * 512.0f > 100.0f);  // the pieces are longer in texels than their 16 points
  const Texture& t = s.textures[0];
  size_t striped = 0;
  double worst = 0.0;
  for (uint32_t i = 0; i < p.size(); ++i) {
    const glm::dvec3 expected = integrated_albedo(p, i, 256, [&](glm::vec3 x) { return glm::vec3(sample_texture(t, {x.x / 2.0f, x.y})); });
    for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(p.albedo[i][c] - expected[c]));
    striped += expected.g > 0.2 && expected.r < 0.01;
  }
  CAPTURE(p.size(), worst);
  CHECK(worst < 0.015);
  CHECK(striped >= 1);  // some patch lies wholly on the striped half: a quarter of its light green
}

namespace {
// A 4 x 4 m floor and a slab 3 m long, 1 m wide and 0.2 m thick pierced through it at angle a (radians).
Scene slab_through_floor(float a) {
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.5f));
  add_quad(s, {-2, 0, -2}, {-2, 0, 2}, {2, 0, 2}, {2, 0, -2}, m);
  const size_t first = s.positions.size();
  add_box(s, {-1.5f, -0.1f, -0.5f}, {1.5f, 0.1f, 0.5f}, m, /*inward=*/false);
  for (size_t k = first; k < s.positions.size(); ++k) {
    const glm::vec3 q = s.positions[k];
    s.positions[k] = {q.x * std::cos(a) - q.y * std::sin(a), q.x * std::sin(a) + q.y * std::cos(a), q.z};
  }
  return finished(std::move(s));
}
}  // namespace

TEST_CASE("the part of a floor buried inside a slab through it is left out of the floor's sampling", "[simplify][transfer]") {
  // A 4 x 4 m floor and a slab 3 m long, 1 m wide and 0.2 m thick pierced through it at 20 degrees:
  // the slab's broad faces are not walls of the floor (steeper than 60 degrees), so the floor around
  // the slab stays whole patches, each with the strip inside the slab (|x| < 0.1 / sin 20 deg, |z| <
  // 0.5: 0.585 m^2) buried, where every ray hits the inside of the slab (buried_points).
  const float a = glm::radians(20.0f);
  const Scene s = slab_through_floor(a);
  const RayScene rays(s);
  SimplifyOptions so;
  so.cell = 1.3f;
  so.samples_per_patch = 16384;  // for the bound on `before` below
  Patches p = simplify(s, so);
  const float half = 0.1f / std::sin(a);
  // The floor's area in the strip by its samples: each stands for its patch's area / its count.
  auto floor_samples_in_slab = [half](const Patches& q) {
    double in = 0.0, floor = 0.0;
    for (uint32_t i = 0; i < q.size(); ++i)
      for (uint32_t k = q.sample_begin[i]; k < q.sample_begin[i + 1]; ++k) {
        const glm::vec3 x = q.sample_point[k];
        if (std::abs(x.y) > 1e-4f || q.sample_normal[k].y < 0.99f) continue;
        const double w = q.area[i] / double(q.sample_begin[i + 1] - q.sample_begin[i]);
        floor += w;
        if (std::abs(x.x) < half && std::abs(x.z) < 0.5f) in += w;
      }
    return in / floor;
  };
  // The spread of `before` (stratified sampling, Cochran, "Sampling Techniques", 5.2): patch i's m_i
  // samples are one per stratum of its area coordinate, independent. `before` is N / D, the
  // samples' weights a_i / m_i summed over those in the strip (N, expected 0.585) and over those on
  // the floor (D, expected the floor's 16 m^2; some patches hold the slab's face beside the floor).
  // To first order (the delta method) before - 0.585 / 16 = sum of (a_i / m_i)(c - b 0.585 / 16) / 16
  // over the samples, c and b their being in the strip and on the floor: one term per stratum with
  // a range of 1, so a variance of at most 1/4 each: in all sum_i (a_i / 16)^2 / (4 m_i) over the
  // patches with samples on the floor.
  const double floor_area = 16.0;
  double variance = 0.0;
  for (uint32_t i = 0; i < p.size(); ++i) {
    bool on_floor = false;
    for (uint32_t k = p.sample_begin[i]; k < p.sample_begin[i + 1]; ++k)
      on_floor = on_floor || (std::abs(p.sample_point[k].y) <= 1e-4f && p.sample_normal[k].y >= 0.99f);
    if (on_floor) variance += double(p.area[i]) * p.area[i] / (floor_area * floor_area * 4.0 * double(p.sample_begin[i + 1] - p.sample_begin[i]));
  }
  // The resolution of sample_unburied's subdivision: a fan triangle of edge h is split kMaxDepth = 4
  // times where its probes disagree, so the parts left across an edge of the buried region have
  // edge h / 16 and lie in a band that wide along the region's boundary: on the floor the strip's
  // perimeter 2 (2 x 0.292 + 1) = 3.17 m, on the slab the 1 m where it crosses the floor (its other
  // edges are the face's own). Each such part counts between all and none of its area.
  double edge = 0.0;
  for (size_t f = 0; f < p.fan_a.size(); ++f)
    edge = std::max({edge, double(glm::length(p.fan_b[f] - p.fan_a[f])), double(glm::length(p.fan_c[f] - p.fan_b[f])),
                  double(glm::length(p.fan_a[f] - p.fan_c[f]))});
  const double band = edge / 16.0, strip = 4.0 * half * 0.5, face = 0.1 / std::tan(a);
  const double before = floor_samples_in_slab(p);
  const double share = sample_unburied(p, rays, so.seed);
  const double after = floor_samples_in_slab(p);
  double total = 0.0;
  for (float x : p.area) total += x;
  CAPTURE(before, after, share, share * total, total, std::sqrt(variance), band);
  // The strip is 2 x 0.292 x 1 = 0.585 of the floor's 16 m^2: the expected share of its samples,
  // within 4 standard deviations of the bound above (+-0.006 at 16,384 samples a patch, 16%; it was
  // a margin of 0.015, 41%, at 64).
  CHECK(std::abs(before - strip / 16.0) <= 4.0 * std::sqrt(variance));
  // After: only in the parts of the band the strip's edge runs through (at most band x perimeter /
  // the floor's area; measured 0.0005).
  CHECK(after <= band * 3.17 / 16.0);
  // Left out: at least the strip (inside the slab every ray meets its inner faces: buried), at most
  // the strip and the slab's upper face below the floor (1 x (1.5 - 0.1 cot 20 deg) = 1.225 m^2,
  // which faces the floor's back; near the slab's lower end some of its rays pass the floor's edge,
  // so less of it may count), each to within the band along its boundary. (It was 0.5 x the strip
  // to 1.2 x both, a window of 7 x.)
  CHECK(share * total >= strip - band * 3.17);
  CHECK(share * total <= strip + (1.5 - face) + band * (3.17 + 1.0));
  // The samples drawn again still lie in their own patch's voxel, on its surface.
  const float h = p.grid.cell, tol = 1e-4f * h;
  for (uint32_t i = 0; i < p.size(); ++i) {
    const glm::vec3 lo = p.grid.origin + glm::vec3(p.grid.coords(p.voxel[i])) * h, hi = lo + h;
    for (uint32_t k = p.sample_begin[i]; k < p.sample_begin[i + 1]; ++k) {
      CAPTURE(i, k);
      REQUIRE(glm::all(glm::greaterThanEqual(p.sample_point[k], lo - tol)));
      REQUIRE(glm::all(glm::lessThanEqual(p.sample_point[k], hi + tol)));
      REQUIRE(glm::dot(p.sample_normal[k], p.normal[i]) > 0.4f);
    }
  }
}

TEST_CASE("the receivers' first look leaves the strip inside the slab out of a finely meshed floor, and no element that probing every fan leaves whole", "[simplify][transfer]") {
  // The slab through the floor above, every triangle split 40 x 40 (the floor's fans 0.1 m on a
  // side, about 60 of them a receiver of 0.65 m cells): the first look probes each receiver at 16
  // points and settles those whose rays meet no back face; the rest go fan by fan, each fan below
  // the receiver's area / 16 probed at its centroid alone. So:
  // - a fan wholly inside the strip has its centroid inside the slab, where every ray meets the
  //   slab's inside (buried): no sample point is drawn that deep inside the strip (a first look
  //   that settled the strip's receivers would draw 3.7% of the floor's samples there);
  // - the centroids it probes are probes of the full search too, so an element that the full
  //   search leaves whole (no probe of it buried) the first look leaves whole, with its sampling.
  const float tilt = glm::radians(20.0f);
  const Scene fine = subdivide(slab_through_floor(tilt), 40);
  const RayScene rays(fine);
  SimplifyOptions so;
  so.cell = 0.65f;
  so.samples_per_patch = 256;
  const Patches p = simplify(fine, so);
  Patches all = p, first_look = p;
  const double share_all = sample_unburied(all, rays, so.seed);
  const double share_first = sample_unburied(first_look, rays, so.seed, nullptr, kReceiverFirstLook);
  double edge = 0.0;
  for (size_t f = 0; f < p.fan_a.size(); ++f)
    edge = std::max({edge, double(glm::length(p.fan_b[f] - p.fan_a[f])), double(glm::length(p.fan_c[f] - p.fan_b[f])),
                     double(glm::length(p.fan_a[f] - p.fan_c[f]))});
  const double half = 0.1 / std::sin(tilt);  // the strip: |x| < half, |z| < 0.5
  CAPTURE(share_all, share_first, p.size(), p.fan_a.size(), edge);
  REQUIRE(half - edge > 0.1);  // a region of the strip that only fans wholly inside it reach
  size_t deep = 0, floor = 0;
  for (uint32_t i = 0; i < first_look.size(); ++i)
    for (uint32_t k = first_look.sample_begin[i]; k < first_look.sample_begin[i + 1]; ++k) {
      const glm::vec3 x = first_look.sample_point[k];
      if (std::abs(x.y) > 1e-4f || first_look.sample_normal[k].y < 0.99f) continue;
      ++floor;
      deep += std::abs(x.x) < half - edge && std::abs(x.z) < 0.5 - edge;
    }
  CHECK(floor > 1000);
  CHECK(deep == 0);
  CHECK(share_first > 0.0);
  for (uint32_t i = 0; i < p.size(); ++i) {
    const bool whole = all.fan_begin[i + 1] - all.fan_begin[i] == p.fan_begin[i + 1] - p.fan_begin[i] &&
                       std::equal(p.fan_cdf.begin() + p.fan_begin[i], p.fan_cdf.begin() + p.fan_begin[i + 1], all.fan_cdf.begin() + all.fan_begin[i]);
    if (!whole) continue;
    CAPTURE(i);
    REQUIRE(first_look.fan_begin[i + 1] - first_look.fan_begin[i] == p.fan_begin[i + 1] - p.fan_begin[i]);
    CHECK(std::equal(p.fan_cdf.begin() + p.fan_begin[i], p.fan_cdf.begin() + p.fan_begin[i + 1], first_look.fan_cdf.begin() + first_look.fan_begin[i]));
    CHECK(std::equal(p.sample_point.begin() + p.sample_begin[i], p.sample_point.begin() + p.sample_begin[i + 1],
                     first_look.sample_point.begin() + first_look.sample_begin[i]));
  }
}

TEST_CASE("a point is buried exactly where 15 of its 16 strata's rays meet a back face, its first four rays settling most points", "[simplify]") {
  // An open-topped box whose faces point outwards (from inside, every wall is a back face) with a
  // tilted slab through it, and points drawn inside, around and above it with normals of every
  // tilt: buried_points must give the answer of all 16 rays (4 x 4 strata of the disk, Malley's
  // lift) at every point, whichever it casts.
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.5f));
  add_box(s, {0, 0, 0}, {1, 1, 1}, m, /*inward=*/false);
  // No lid: add_box's fourth face is the one at y = hi (triangles 6 and 7).
  s.triangles.erase(s.triangles.begin() + 6, s.triangles.begin() + 8);
  s.triangle_material.erase(s.triangle_material.begin() + 6, s.triangle_material.begin() + 8);
  s.triangle_group.erase(s.triangle_group.begin() + 6, s.triangle_group.begin() + 8);
  const size_t first = s.positions.size();
  add_box(s, {-0.2f, 0.4f, 0.3f}, {1.2f, 0.5f, 0.7f}, m, /*inward=*/false);
  for (size_t k = first; k < s.positions.size(); ++k) {
    const glm::vec3 q = s.positions[k] - glm::vec3(0.5f);
    s.positions[k] = glm::vec3(0.5f) + glm::vec3(q.x * 0.94f - q.y * 0.34f, q.x * 0.34f + q.y * 0.94f, q.z);
  }
  s = finished(std::move(s));
  const RayScene rays(s);
  Rng rng(11, 0);
  std::vector<glm::vec3> points, normals;
  for (int i = 0; i < 4000; ++i) {
    points.push_back(glm::vec3(-0.3f, -0.2f, -0.3f) + glm::vec3(1.6f * rng.uniform(), 1.6f * rng.uniform(), 1.6f * rng.uniform()));
    const float z = 2.0f * rng.uniform() - 1.0f, phi = 6.2831853f * rng.uniform(), r = std::sqrt(std::max(0.0f, 1.0f - z * z));
    normals.push_back({r * std::cos(phi), z, r * std::sin(phi)});
  }
  const std::vector<uint8_t> got = buried_points(rays, points, normals);
  int buried = 0, settled_by_four = 0, near_the_line = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    glm::vec3 t, b;
    basis(normals[i], t, b);
    std::vector<Ray> ray;
    for (int k = 0; k < 16; ++k) {
      const float u = (float(k % 4) + 0.5f) / 4.0f, v = (float(k / 4) + 0.5f) / 4.0f;
      const float rad = std::sqrt(u), phi = 6.2831853f * v;
      const float x = rad * std::cos(phi), y = rad * std::sin(phi), z = std::sqrt(std::max(0.0f, 1.0f - rad * rad));
      ray.push_back(Ray{points[i], x * t + y * b + z * normals[i], rays.epsilon(), 1e30f});
    }
    std::vector<Hit> hit(ray.size());
    rays.intersect(ray, hit);
    int back = 0, back_diagonal = 0;
    for (int k = 0; k < 16; ++k) {
      const bool is_back = hit[size_t(k)].triangle != UINT32_MAX && !hit[size_t(k)].front;
      back += is_back;
      back_diagonal += is_back && k % 5 == 0;
    }
    CAPTURE(i, back, back_diagonal);
    CHECK(bool(got[i]) == (back >= kBuriedHits));
    buried += got[i];
    settled_by_four += back_diagonal <= 2;
    near_the_line += back >= 13 && back <= 15 && back_diagonal == 3;
  }
  // The sample holds buried and open points, most settled by four rays, and points where the
  // second stage decides (three of the four back, the rest deciding).
  CHECK(buried > 100);
  CHECK(settled_by_four > 2000);
  CHECK(near_the_line > 10);
}
