// tests/test_vct.cpp - voxel cone tracing (vct.cpp): a uniform sky gives pi L, one bounce between two
// facing walls against a ray-traced one-bounce estimate, no light gives no indirect light, the anisotropic mips' rule,
// a closed box under the sky stays dark while an open one sees its share of the sky, and a closed room beside an open
// one, split by a wall thinner than a voxel, stays dark.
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

// The share of the sky seen from p (normal n) by ray tracing: cosine-weighted rays that hit nothing.
double sky_share(const RayScene& rays, glm::vec3 p, glm::vec3 n, uint32_t count, uint64_t seed) {
  Rng rng(seed, 7);
  glm::vec3 t, b;
  basis(n, t, b);
  uint32_t open = 0;
  for (uint32_t k = 0; k < count; ++k) {
    const float u1 = rng.uniform(), u2 = rng.uniform(), r = std::sqrt(u1), phi = 2.0f * float(M_PI) * u2;
    const Ray ray{p + 1e-4f * n, r * std::cos(phi) * t + r * std::sin(phi) * b + std::sqrt(1.0f - u1) * n, 0.0f, 1e30f};
    Hit h;
    rays.intersect(std::span<const Ray>(&ray, 1), std::span<Hit>(&h, 1));
    if (h.triangle == UINT32_MAX) ++open;
  }
  return double(open) / count;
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

// bench stability's part F, smaller: two rooms 2 x 1 x 1 split by a 2 mm wall (grid 64: cells of
// 32 mm, 16 times the wall), room A (x < 1) open to a uniform sky of radiance 1 through its missing
// ceiling, room B closed, all white 0.75; a 10 x 10 grid of points on each room's floor and walls
// (and B's ceiling).
struct TwoRooms {
  Scene scene;
  std::vector<glm::vec3> points, normals;
};
TwoRooms two_rooms_under_sky() {
  TwoRooms r;
  Scene& s = r.scene;
  const uint32_t m = add_material(s, glm::vec3(0.75f));
  const float wall = 0.002f;
  add_quad(s, {0, 0, 0}, {0, 0, 1}, {2, 0, 1}, {2, 0, 0}, m);  // floor, facing up
  add_quad(s, {1, 1, 0}, {2, 1, 0}, {2, 1, 1}, {1, 1, 1}, m);  // room B's ceiling, facing down
  add_quad(s, {0, 0, 0}, {0, 1, 0}, {0, 1, 1}, {0, 0, 1}, m);  // x = 0, facing +x
  add_quad(s, {2, 0, 0}, {2, 0, 1}, {2, 1, 1}, {2, 1, 0}, m);  // x = 2, facing -x
  add_quad(s, {0, 0, 0}, {2, 0, 0}, {2, 1, 0}, {0, 1, 0}, m);  // z = 0, facing +z
  add_quad(s, {0, 0, 1}, {0, 1, 1}, {2, 1, 1}, {2, 0, 1}, m);  // z = 1, facing -z
  add_box(s, {1.0f - wall / 2, 0, 0}, {1.0f + wall / 2, 1, 1}, m, false);
  s = finished(s);
  for (float a = 0.05f; a < 1.0f; a += 0.1f)
    for (float b = 0.05f; b < 1.0f; b += 0.1f)
      for (int room = 0; room < 2; ++room) {
        const float x0 = room ? 1.0f + wall / 2 : 0.0f, x = x0 + a * (1.0f - wall / 2);
        const auto add = [&](glm::vec3 p, glm::vec3 n) { r.points.push_back(p), r.normals.push_back(n); };
        add({x, 0, b}, {0, 1, 0});
        add({room ? 2.0f : 0.0f, a, b}, {room ? -1.0f : 1.0f, 0, 0});
        add({room ? 1.0f + wall / 2 : 1.0f - wall / 2, a, b}, {room ? 1.0f : -1.0f, 0, 0});
        add({x, b, 0}, {0, 0, 1});
        add({x, b, 1}, {0, 0, -1});
        if (room) add({x, 1, b}, {0, -1, 0});
      }
  return r;
}

// The irradiance at p (normal n) under a uniform sky of radiance 1 with every bounce, by path
// tracing: cosine-weighted paths, each hit's albedo (green) the path's weight, a back face ends it,
// a path that escapes brings the sky; E = pi x the mean.
double path_traced_sky(const Scene& s, const RayScene& rays, glm::vec3 p, glm::vec3 n, uint32_t count, uint64_t seed) {
  Rng rng(seed, 9);
  double sum = 0.0;
  for (uint32_t k = 0; k < count; ++k) {
    glm::vec3 o = p, nn = n;
    double w = 1.0;
    for (int depth = 0; depth < 100 && w > 1e-4; ++depth) {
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
      if (!h.front) break;
      w *= s.materials[s.triangle_material[h.triangle]].albedo.g;
      o = ray.origin + h.t * ray.dir, nn = glm::normalize(s.cross(h.triangle));
    }
  }
  return M_PI * sum / count;
}

}  // namespace

TEST_CASE("a point whose cones leave the grid unblocked receives pi times the sky's radiance", "[vct]") {
  // A known answer: vct.cpp's six cone weights (each cone's cosine-weighted share of the
  // hemisphere, the side cones' parts their shares of its cap) sum to 1, and a cone that meets
  // nothing keeps its whole transmittance for the sky, so a uniform radiance L gives E = pi L, with
  // the cones whole or split. The scene is two specks 1 mm across at opposite corners of a 4 m cube
  // (they fix the grid); the point at its centre has nothing around it. A speck's voxel has opacity
  // its area / a cell face (vct_voxelize): below 2e-5 at grid 16 (cell 0.27 m), so a cone that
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
    for (const glm::vec3& n : {glm::vec3(0, 1, 0), glm::normalize(glm::vec3(1, -2, 0.5f))})
      for (int cones : {kVctConesWhole, kVctConesSplit}) {
        VctOptions o;
        o.grid = grid;
        VctVolume v = vct_voxelize(s, o);
        vct_inject(v, rays, {});
        const glm::vec3 got = vct_irradiance(v, {0.0f, 0.0f, 0.0f}, n, sky, cones);
        CAPTURE(grid, cones, n.x, n.y, n.z, got.r, got.g, got.b);
        for (int c = 0; c < 3; ++c) CHECK(got[c] == Approx(float(M_PI) * sky[c]).epsilon(1e-4));
      }
}

TEST_CASE("a lit wall facing a white wall gives one-bounce light within 15% of the ray-traced one bounce, closer at the finer grid", "[vct]") {
  // No bound is derived here: VCT has no error bound to derive one from. Its approximations (six
  // wide cones, trilinear footprints, the 2-cell start) are not controlled errors with a known
  // order. Two checks that are not tuned to a run instead. (1) 15%, issue 35's target: this version
  // gives +12.8% at grid 32 and +4.4% at 64 (RESULTS.md); the version before it +32% and +8%, with
  // a 50% bound, because the receiver's own voxels darkened its central cone and the lit wall's edge
  // voxels shone more than their coverage, two errors that cancelled in part. (2) What the method
  // does promise: the approximations that depend on the grid (the footprints, the start offset)
  // shrink with the cell, so grid 64 is closer to the ray-traced bounce than grid 32.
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
    CHECK(std::abs(error[k]) < 0.15);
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
  // One bounce, and bounces to convergence with no sky either: the passes gather nothing.
  for (int bounces : {1, 0}) {
    vct_inject(v, rays, {}, glm::vec3(0.0f), bounces);
    for (const auto& level : v.levels)
      for (const glm::vec4& c : level) REQUIRE(glm::vec3(c) == glm::vec3(0.0f));
    for (const glm::vec4& f : v.faces) REQUIRE(glm::vec3(f) == glm::vec3(0.0f));
    for (float y : {0.2f, 1.0f, 1.8f}) REQUIRE(vct_irradiance(v, {1.0f, y, 0.0f}, {-1, 0, 0}, glm::vec3(0.0f)) == glm::vec3(0.0f));
  }
}

TEST_CASE("a mip voxel is opaque to cones crossing a wall in it, and composites its columns along the wall", "[vct]") {
  // One wall x = 0.53 (inside level-0 voxel 8 of 16, away from its faces), two specks fixing the
  // bounds to the unit cube. The wall covers its voxels whole (the triangles clipped to the cells:
  // coverage 1, not the samples' 0.93-0.99). Crossing the wall (+x, -x) the voxels that hold it are
  // opaque at every level (the anisotropic mips of Crassin et al. sec. 4.2; the 2 x 2 x 2 mean tried
  // first made a plane 2^-l opaque at level l, 0.125 at level 3). Along it (+y) a level-1 voxel has
  // the wall in 2 of its 4 columns: opacity 1/2; each level above composites two such children
  // front to back per column, then averages the 2 of 4 columns that hold the wall:
  // a_l = (1 - (1 - a_(l-1))^2) / 2.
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
  CHECK(v.levels[0][size_t(wall.x) + 16 * (size_t(wall.y) + 16 * size_t(wall.z))].a == Approx(1.0f));
  // The share of a level-0 cell k (along y or z) the wall's extent [0, 1] covers: 1 inside, 1/2 at
  // the grid's border cells (the bounds lie half a cell in from the grid's faces).
  auto covered = [&](int axis, int k) {
    const float lo = v.origin[axis] + float(k) * v.cell;
    return std::max(0.0f, std::min(lo + v.cell, 1.0f) - std::max(lo, 0.0f)) / v.cell;
  };
  float along_want = 0.0f;
  for (int l = 1; l < 5; ++l) {
    const int n = 16 >> l, span = 1 << l;
    const size_t n3 = size_t(n) * n * n;
    const glm::ivec3 c = wall >> l;
    const size_t at = size_t(c.x) + size_t(n) * (size_t(c.y) + size_t(n) * size_t(c.z));
    const float across_pos = v.levels[l][0 * n3 + at].a, across_neg = v.levels[l][1 * n3 + at].a;
    const float along = v.levels[l][2 * n3 + at].a, along_down = v.levels[l][3 * n3 + at].a;
    // Across: the mean over the voxel's columns of the wall's coverage (levels 3 and 4 reach the
    // border cells, which the wall half covers: (7.5 / 8)^2 and (15 / 16)^2).
    float across_want = 1.0f;
    for (int axis : {1, 2}) {
      float sum = 0.0f;
      for (int k = c[axis] * span; k < (c[axis] + 1) * span; ++k) sum += covered(axis, k);
      across_want *= sum / float(span);
    }
    along_want = l == 1 ? 0.5f : 0.5f * (1.0f - (1.0f - along_want) * (1.0f - along_want));
    CAPTURE(l, across_pos, across_want, across_neg, along, along_want);
    CHECK(across_pos == Approx(across_want).epsilon(1e-4));
    CHECK(across_neg == across_pos);
    if (l <= 2) {  // voxels clear of the border cells, where the columns' rule holds as written
      CHECK(along == Approx(along_want).epsilon(1e-3));
      CHECK(along_down == Approx(along_want).epsilon(1e-3));
    }
  }
}

TEST_CASE("a closed box under a uniform sky gets almost no light from voxel cone tracing, an open one its share of the sky", "[vct]") {
  // The unit box facing inward, no light, sky radiance 1: the cones' sky is the transmittance left
  // when they leave the grid, which a closed box's walls take to near zero (ray traced: 0). The
  // tolerance, set after measuring: mean under 0.25% of the sky's irradiance pi, none over 0.5%;
  // this version gives 0 at grids 16 and 32 and 0.11% (max 0.36%) at 64 (a cone stopped by the
  // walls' opacity gets no sky), the versions before 0.13-0.23% (max 0.58%) while the last 1% of
  // an opaque cone's transmittance still saw the sky, 0.26-0.39% before that, the isotropic
  // pyramid 2.1-3.9% (RESULTS.md). Without its top the same
  // floor's centre must see its share of the sky (ray traced: 0.240): within 10%, issue 35's target
  // 15% tightened to what the method reaches (+4.3%); the version before gave 0.09-0.15
  // (its receiver's own voxels closed its central cone at coarse levels).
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
  const double ray_traced = sky_share(open_rays, {0.5f, 0.0f, 0.5f}, {0, 1, 0}, 100000, 5);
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
    CHECK(sum / count < 0.0025);
    CHECK(most < 0.005);
    VctVolume w = vct_voxelize(o2, o);
    vct_inject(w, open_rays, {});
    const double open_share = vct_irradiance(w, {0.5f, 0.0f, 0.5f}, {0, 1, 0}, glm::vec3(1.0f)).g / M_PI;
    CAPTURE(open_share, ray_traced);
    CHECK(std::abs(open_share / ray_traced - 1.0) < 0.10);
  }
}

TEST_CASE("a closed room beside one open to the sky, split by a wall thinner than a voxel, gets at most 0.5% of its light", "[vct]") {
  // bench stability's part F, smaller (two_rooms_under_sky). Ray traced, room B gets none. Room B
  // at most 0.5% of room A (issue 35's target 2%; this version 0, with the last 1% of an opaque
  // cone's transmittance seeing the sky 0.9%, the version before 5%); room A
  // within 35% of its ray-traced sky (this version 26% dark, the version before 79%: its
  // receivers' own voxels and its edge voxels blocked the sky). One bounce (Crassin et al.'s): the
  // voxels hold no light, the sky comes in through the cones' transmittance alone.
  const TwoRooms r = two_rooms_under_sky();
  const RayScene rays(r.scene);
  VctOptions o;
  o.grid = 64;
  VctVolume v = vct_voxelize(r.scene, o);
  vct_inject(v, rays, {});
  double a = 0.0, b = 0.0, traced = 0.0;
  size_t na = 0, nb = 0;
  for (size_t i = 0; i < r.points.size(); ++i) {
    const double e = vct_irradiance(v, r.points[i], r.normals[i], glm::vec3(1.0f)).g;
    if (r.points[i].x < 1.0f) {
      a += e, ++na;
      traced += M_PI * sky_share(rays, r.points[i], r.normals[i], 1000, 11 + i);
    } else {
      b += e, ++nb;
    }
  }
  a /= double(na), b /= double(nb), traced /= double(na);
  CAPTURE(a, b, b / a, traced, a / traced);
  CHECK(b / a < 0.005);
  CHECK(std::abs(a / traced - 1.0) < 0.35);
}

TEST_CASE("with the sky's bounces in the voxels, a room open to the sky gets within 25% of its path-traced light and the closed room beside it at most 0.5%", "[vct]") {
  // The same rooms, the voxels carrying bounces (vct_inject's passes, the sky's light gathered at
  // their surfaces and injected again) against a path tracer at the points (cosine-weighted paths,
  // albedo 0.75 at every bounce, the sky's radiance 1 where a path escapes): room A 1.52 where the
  // sky seen directly gives 0.63 (bench stability's PRT, 16 bounces, 1.52). Tolerance set after
  // measuring: to convergence 17% dark at grid 64 (the sky's direct share is already 27% dark), so
  // 25%; room B 0.10% of room A, bound 0.5% (with the voxels' light the mean of a thin wall's two
  // sides, 2.1%). Each bounce adds light: 1, 2 and 4 bounces and convergence in increasing order.
  const TwoRooms r = two_rooms_under_sky();
  const RayScene rays(r.scene);
  double traced = 0.0;
  size_t count = 0;
  for (size_t i = 0; i < r.points.size(); i += 2)
    if (r.points[i].x < 1.0f) traced += path_traced_sky(r.scene, rays, r.points[i], r.normals[i], 1000, 23 + i), ++count;
  traced /= double(count);
  VctOptions o;
  o.grid = 64;
  VctVolume v = vct_voxelize(r.scene, o);
  double previous = 0.0;
  for (int bounces : {1, 2, 4, 0}) {
    const VctInjected injected = vct_inject(v, rays, {}, glm::vec3(1.0f), bounces);
    const int passes = injected.passes;
    if (bounces != 0) CHECK(passes == bounces - 1);
    CHECK(injected.converged == (bounces == 0));
    double a = 0.0, b = 0.0, am = 0.0;
    size_t na = 0, nb = 0, nm = 0;
    for (size_t i = 0; i < r.points.size(); ++i) {
      const double e = vct_irradiance(v, r.points[i], r.normals[i], glm::vec3(1.0f)).g;
      if (r.points[i].x < 1.0f) {
        a += e, ++na;
        if (i % 2 == 0) am += e, ++nm;
      } else {
        b += e, ++nb;
      }
    }
    a /= double(na), b /= double(nb), am /= double(nm);
    CAPTURE(bounces, passes, a, b, b / a, traced, am / traced);
    CHECK(a > previous);
    previous = a;
    CHECK(b / a < 0.005);
    if (bounces == 0) {
      CHECK(passes > 3);  // more than the 4 bounces before it (else the light could not grow)
      CHECK(std::abs(am / traced - 1.0) < 0.25);
    }
  }
}

TEST_CASE("a voxel holding both sides of a thin wall shows each side only its own side's light", "[vct]") {
  // A wall 2 mm thick (a closed box, both faces white) in 32 mm voxels, a spot light lighting its
  // -x face. Points 0.5 m in front of each face, facing it: the lit side's get the wall's one
  // bounce, the dark side's none (ray traced: exactly none; the wall is all there is). Measured:
  // 0.01% of the lit side's 0.5 m off, 0 at 0.1 m; with the voxels' light the mean of both faces
  // 125% and 100%; with the faces by side but the mean of edge-on faces in level 1's blocks along
  // the wall, 5.6% 0.5 m off. Bound: 0.5%.
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.8f));
  add_box(s, {0.999f, 0.0f, -1.0f}, {1.001f, 2.0f, 1.0f}, m, false);
  // A speck 0.5 m behind the dark side moves the grid's centre off the wall: centred on it, the
  // grid's middle cell boundary split its two faces into two voxels (grid 64: the wall at 24.1-24.2
  // cells from the grid's side, both faces in one voxel).
  add_quad(s, {1.5f, 1.0f, 0.0f}, {1.5f, 1.001f, 0.0f}, {1.5f, 1.001f, 0.001f}, {1.5f, 1.0f, 0.001f}, m);
  s = finished(s);
  const RayScene rays(s);
  Light spot;
  spot.type = Light::Type::kSpot;
  spot.position = {0.2f, 1.0f, 0.0f};
  spot.direction = {1, 0, 0};
  spot.intensity = glm::vec3(4.0f);
  spot.outer_cone = glm::radians(60.0f);
  spot.inner_cone = glm::radians(50.0f);
  VctOptions o;
  o.grid = 64;
  VctVolume v = vct_voxelize(s, o);
  vct_inject(v, rays, std::span<const Light>(&spot, 1));
  // 0.5 m off, the cones see the wall through level 1's blocks; 0.1 m off, through level 0's
  // voxels themselves.
  for (float off : {0.5f, 0.1f}) {
    double lit = 0.0, dark = 0.0;
    for (float y = 0.6f; y < 1.45f; y += 0.2f)
      for (float z = -0.4f; z < 0.45f; z += 0.2f) {
        lit += vct_irradiance(v, {1.0f - off, y, z}, {1, 0, 0}, glm::vec3(0.0f)).g;
        dark += vct_irradiance(v, {1.0f + off, y, z}, {-1, 0, 0}, glm::vec3(0.0f)).g;
      }
    CAPTURE(off, lit, dark, dark / lit);
    REQUIRE(lit > 0.0);
    CHECK(dark / lit < 0.005);
  }
}
