// tests/test_vct.cpp - voxel cone tracing (vct.cpp): a uniform sky gives pi L, one bounce between two
// facing walls against a ray-traced one-bounce estimate, no light gives no indirect light, the anisotropic mips' rule, and
// a closed box under the sky stays dark.
#include <catch2/catch.hpp>

#include <cmath>

#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "methods/vct.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {

// Wall A (x = 0, facing +x) and wall B (x = 1, facing -x), 2 x 2 each, white; a spot light just in
// front of B aims at A, so B has no direct light of its own: all its light is A's first bounce.
struct Walls {
  Scene scene;
  Light spot;
};

Walls facing_walls() {
  Walls w;
  const uint32_t m = add_material(w.scene, glm::vec3(0.8f));
  add_quad(w.scene, {0, 0, -1}, {0, 2, -1}, {0, 2, 1}, {0, 0, 1}, m);  // A, facing +x
  add_quad(w.scene, {1, 0, -1}, {1, 0, 1}, {1, 2, 1}, {1, 2, -1}, m);  // B, facing -x
  w.scene = finished(w.scene);
  w.spot.type = Light::Type::kSpot;
  w.spot.position = {0.9f, 1.0f, 0.0f};
  w.spot.direction = {-1, 0, 0};
  w.spot.intensity = glm::vec3(4.0f);
  w.spot.outer_cone = glm::radians(60.0f);
  w.spot.inner_cone = glm::radians(50.0f);
  return w;
}

// The one-bounce irradiance at p (normal n) by ray tracing: cosine-weighted rays, a hit on a front
// face reflects albedo / pi times the light's direct irradiance there (shadow ray), E = pi x mean.
double one_bounce(const Scene& s, const RayScene& rays, const Light& light, glm::vec3 p, glm::vec3 n, uint32_t count, uint64_t seed) {
  Rng rng(seed, 7);
  glm::vec3 t, b;
  basis(n, t, b);
  const PreparedLight pl = prepare_light(light);
  double sum = 0.0;
  for (uint32_t k = 0; k < count; ++k) {
    const float u1 = rng.uniform(), u2 = rng.uniform(), r = std::sqrt(u1), phi = 2.0f * float(M_PI) * u2;
    const Ray ray{p + 1e-4f * n, r * std::cos(phi) * t + r * std::sin(phi) * b + std::sqrt(1.0f - u1) * n, 0.0f, 1e30f};
    Hit h;
    rays.intersect(std::span<const Ray>(&ray, 1), std::span<Hit>(&h, 1));
    if (h.triangle == UINT32_MAX || !h.front) continue;
    const glm::vec3 q = ray.origin + h.t * ray.dir, nq = glm::normalize(s.cross(h.triangle));
    Ray shadow;
    const glm::vec3 e = light_irradiance(pl, q, nq, rays.epsilon(), &shadow);
    if (e == glm::vec3(0.0f)) continue;
    uint8_t visible = 0;
    rays.occluded(std::span<const Ray>(&shadow, 1), std::span<uint8_t>(&visible, 1));
    if (visible) sum += double(s.materials[s.triangle_material[h.triangle]].albedo.g) * e.g / M_PI;
  }
  return M_PI * sum / count;
}

}  // namespace

TEST_CASE("a point whose cones leave the grid unblocked receives pi times the sky's radiance", "[vct]") {
  // A known answer: vct.cpp's six cone weights (axis cosine times solid angle) are normalised to sum
  // to 1, and a cone that meets nothing keeps its whole transmittance for the sky, so a uniform
  // radiance L gives E = pi L. The scene is two specks 1 mm across at opposite corners of a 4 m cube
  // (they fix the grid); the point at its centre has nothing around it. A speck's voxel has opacity
  // 2 x its area / a cell face (vct_voxelize): below 2e-5 at grid 16 (cell 0.27 m), so a cone that
  // crosses it loses less than that of the sky: 1e-4 is the bound. (A floor below the point would not
  // do: the 60-degree cones' lower edges run parallel to it, and at coarse levels their trilinear
  // footprints reach it: 3% of the sky at grid 16, 0.1% at 64.)
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.8f));
  const float e = 1e-3f;
  add_quad(s, {-2, -2, -2}, {-2 + e, -2, -2}, {-2 + e, -2 + e, -2}, {-2, -2 + e, -2}, m);
  add_quad(s, {2, 2, 2}, {2 - e, 2, 2}, {2 - e, 2 - e, 2}, {2, 2 - e, 2}, m);
  s = finished(s);
  const RayScene rays(s);
  const glm::vec3 sky(0.3f, 0.5f, 0.9f);
  for (int grid : {16, 32, 64})
    for (const glm::vec3& n : {glm::vec3(0, 1, 0), glm::normalize(glm::vec3(1, -2, 0.5f))}) {
      VctOptions o;
      o.grid = grid;
      VctVolume v = vct_voxelize(s, o);
      vct_inject(v, rays, {});
      const glm::vec3 got = vct_irradiance(v, {0.0f, 0.0f, 0.0f}, n, sky);
      CAPTURE(grid, n.x, n.y, n.z, got.r, got.g, got.b);
      for (int c = 0; c < 3; ++c) CHECK(got[c] == Approx(float(M_PI) * sky[c]).epsilon(1e-4));
    }
}

TEST_CASE("a lit wall facing a white wall gives one-bounce light within 50% of the ray-traced one bounce, closer at the finer grid", "[vct]") {
  // No bound is derived here: VCT has no error bound to derive one from. Its approximations (six
  // wide cones, trilinear footprints, the 2-cell start, optical depths interpolated, which make the
  // lit wall's edge voxels block and shine more than their coverage) are not controlled errors with
  // a known order. Two checks that are not tuned to a run instead. (1) A guard, +-50%: errors of
  // structure move the light by more (pi lost or doubled; the first version's opacities gave 2-4%
  // of the light); the measured +32% at grid 32 and +8% at 64 (RESULTS.md) are inside it by a
  // margin, not at its edge (the bound was 35% once). (2) What the method does promise: the
  // approximations that depend on the grid (the footprints, the start offset, the edge voxels'
  // extent) shrink with the cell, so grid 64 is closer to the ray-traced bounce than grid 32.
  const Walls w = facing_walls();
  const RayScene rays(w.scene);
  // Points over B's middle (away from its edges, where the cones leave the grid).
  std::vector<glm::vec3> pts;
  for (float y : {0.6f, 1.0f, 1.4f})
    for (float z : {-0.4f, 0.0f, 0.4f}) pts.push_back({1.0f, y, z});
  double ref = 0.0;
  for (const glm::vec3& p : pts) ref += one_bounce(w.scene, rays, w.spot, p, {-1, 0, 0}, 16384, 3);
  ref /= double(pts.size());
  REQUIRE(ref > 0.0);
  double error[2] = {0.0, 0.0};
  for (int k = 0; k < 2; ++k) {
    VctOptions o;
    o.grid = k == 0 ? 32 : 64;
    VctVolume v = vct_voxelize(w.scene, o);
    vct_inject(v, rays, std::span<const Light>(&w.spot, 1));
    double got = 0.0;
    for (const glm::vec3& p : pts) got += vct_irradiance(v, p, {-1, 0, 0}, glm::vec3(0.0f)).g;
    got /= double(pts.size());
    error[k] = got / ref - 1.0;
    CAPTURE(o.grid, got, ref, error[k]);
    CHECK(std::abs(error[k]) < 0.5);
  }
  CAPTURE(error[0], error[1]);
  CHECK(std::abs(error[1]) < std::abs(error[0]));
}

TEST_CASE("with no light injected, voxel cone tracing gives no indirect light", "[vct]") {
  const Walls w = facing_walls();
  const RayScene rays(w.scene);
  VctOptions o;
  o.grid = 32;
  VctVolume v = vct_voxelize(w.scene, o);
  vct_inject(v, rays, {});
  for (const auto& level : v.levels)
    for (const glm::vec4& c : level) REQUIRE(glm::vec3(c) == glm::vec3(0.0f));
  for (float y : {0.2f, 1.0f, 1.8f}) REQUIRE(vct_irradiance(v, {1.0f, y, 0.0f}, {-1, 0, 0}, glm::vec3(0.0f)) == glm::vec3(0.0f));
}

TEST_CASE("a mip voxel is opaque to cones crossing a wall in it, and composites its columns along the wall", "[vct]") {
  // One wall x = 0.53 (inside level-0 voxel 8 of 16, away from its faces), two specks fixing the
  // bounds to the unit cube. Crossing the wall (+x, -x) the voxels that hold it are opaque at every
  // level (the anisotropic mips of Crassin et al. sec. 4.2; the 2 x 2 x 2 mean tried first made a
  // plane 2^-l opaque at level l, 0.125 at level 3). Along it (+y) a level-1 voxel has the wall in 2 of its 4 columns:
  // opacity 1/2; each level above composites two such children front to back per column, then
  // averages the 2 of 4 columns that hold the wall: a_l = (1 - (1 - a_(l-1))^2) / 2.
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.8f));
  add_quad(s, {0.53f, 0, 0}, {0.53f, 1, 0}, {0.53f, 1, 1}, {0.53f, 0, 1}, m);
  const float e = 1e-3f;
  add_quad(s, {0, 0, 0}, {e, 0, 0}, {e, e, 0}, {0, e, 0}, m);
  add_quad(s, {1, 1, 1}, {1 - e, 1, 1}, {1 - e, 1 - e, 1}, {1, 1 - e, 1}, m);
  s = finished(s);
  const RayScene rays(s);
  VctOptions o;
  o.grid = 16;
  VctVolume v = vct_voxelize(s, o);
  vct_inject(v, rays, {});
  REQUIRE(v.levels.size() == 5);
  const glm::ivec3 wall = glm::ivec3(glm::floor((glm::vec3(0.53f, 0.5f, 0.5f) - v.origin) / v.cell));
  REQUIRE(wall.x == 8);
  const float opaque = -std::log1p(-0.999f);  // the optical depth of an opaque voxel (vct.cpp's cap)
  CHECK(v.levels[0][size_t(wall.x) + 16 * (size_t(wall.y) + 16 * size_t(wall.z))].a == Approx(opaque));
  float along_want = 0.0f;
  for (int l = 1; l < 5; ++l) {
    const int n = 16 >> l;
    const size_t n3 = size_t(n) * n * n;
    const glm::ivec3 c = wall >> l;
    const size_t at = size_t(c.x) + size_t(n) * (size_t(c.y) + size_t(n) * size_t(c.z));
    const float across_pos = v.levels[l][0 * n3 + at].a, across_neg = v.levels[l][1 * n3 + at].a;
    const float along = 1.0f - std::exp(-v.levels[l][2 * n3 + at].a), along_down = 1.0f - std::exp(-v.levels[l][3 * n3 + at].a);
    along_want = l == 1 ? 0.5f * (1.0f - 0.001f * 0.001f) : 0.5f * (1.0f - (1.0f - along_want) * (1.0f - along_want));
    CAPTURE(l, across_pos, across_neg, along, along_want);
    // Opaque but for the samples' coverage: a level-0 voxel of the wall holds 2-6 surface samples,
    // so a few fall short of opacity 1 (0.93 at two), and the coarse voxels average them.
    CHECK(1.0f - std::exp(-across_pos) > 0.9f);
    CHECK(across_neg == across_pos);
    CHECK(along == Approx(along_want).epsilon(1e-3));
    CHECK(along_down == Approx(along_want).epsilon(1e-3));
  }
}

TEST_CASE("a closed box under a uniform sky gets almost no light from voxel cone tracing, an open one does", "[vct]") {
  // The unit box facing inward, no light, sky radiance 1: the cones' sky is the transmittance left
  // when they leave the grid, which a closed box's walls take to near zero (ray traced: 0). The
  // tolerance, set after measuring: mean under 1% of the sky's irradiance pi, none over 2%; this
  // version gives 0.26-0.39% (max 0.87%), the isotropic pyramid before it 2.1-3.9% at these grids
  // (RESULTS.md). Without its top the same floor's centre must see the sky (ray traced: 24.0%; this
  // VCT 8.8% at grid 64, its six wide cones' share of the opening), so that the test cannot pass
  // by cones that see nothing: more than 5%.
  // The unit box's faces, each facing inward (as bench stability's rooms), with or without its ceiling.
  auto box = [](bool ceiling) {
    Scene s;
    const uint32_t m = add_material(s, glm::vec3(0.75f));
    add_quad(s, {0, 0, 0}, {0, 0, 1}, {1, 0, 1}, {1, 0, 0}, m);  // floor, facing up
    add_quad(s, {0, 0, 0}, {0, 1, 0}, {0, 1, 1}, {0, 0, 1}, m);  // x = 0, facing +x
    add_quad(s, {1, 0, 0}, {1, 0, 1}, {1, 1, 1}, {1, 1, 0}, m);  // x = 1, facing -x
    add_quad(s, {0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, m);  // z = 0, facing +z
    add_quad(s, {0, 0, 1}, {0, 1, 1}, {1, 1, 1}, {1, 0, 1}, m);  // z = 1, facing -z
    if (ceiling) add_quad(s, {0, 1, 0}, {1, 1, 0}, {1, 1, 1}, {0, 1, 1}, m);  // facing down
    return finished(s);
  };
  const Scene closed = box(true), o2 = box(false);
  const RayScene closed_rays(closed), open_rays(o2);
  for (int grid : {16, 32, 64}) {
    VctOptions o;
    o.grid = grid;
    VctVolume v = vct_voxelize(closed, o);
    vct_inject(v, closed_rays, {});
    double sum = 0.0, most = 0.0;
    int count = 0;
    for (float x = 0.05f; x < 1.0f; x += 0.1f)
      for (float z = 0.05f; z < 1.0f; z += 0.1f)
        for (const auto& [p, n] : {std::pair{glm::vec3(x, 0, z), glm::vec3(0, 1, 0)}, std::pair{glm::vec3(x, 1, z), glm::vec3(0, -1, 0)},
                                   std::pair{glm::vec3(0, x, z), glm::vec3(1, 0, 0)}}) {
          const double share = vct_irradiance(v, p, n, glm::vec3(1.0f)).g / M_PI;
          sum += share, most = std::max(most, share), ++count;
        }
    CAPTURE(grid, sum / count, most);
    CHECK(sum / count < 0.01);
    CHECK(most < 0.02);
    VctVolume w = vct_voxelize(o2, o);
    vct_inject(w, open_rays, {});
    const double open_share = vct_irradiance(w, {0.5f, 0.0f, 0.5f}, {0, 1, 0}, glm::vec3(1.0f)).g / M_PI;
    CAPTURE(open_share);
    CHECK(open_share > 0.05);
  }
}
