// tests/test_baselines.cpp - the per-frame baselines: emitter samples, instant radiosity (VPL) and
// light propagation volumes (LPV), against known answers.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "fixtures.hpp"
#include "gl/passes.hpp"
#include "radiosity.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "stages/transport.hpp"
#include "methods/vpl.hpp"

using namespace radiosity;

namespace {

const double kPi = 3.14159265358979323846;

// 2-band SH (x, y, z order) of the clamped cosine lobe around n, and the basis at w.
glm::dvec4 sh_cos(glm::dvec3 n) { return {0.886226925, 1.023326708 * n.x, 1.023326708 * n.y, 1.023326708 * n.z}; }
glm::dvec4 sh_dir(glm::dvec3 w) { return {0.282094792, 0.488602512 * w.x, 0.488602512 * w.y, 0.488602512 * w.z}; }

// Two tiny triangles at opposite corners: bounds [0, 1]^3 and an all but empty geometry volume.
Scene empty_unit_cube() {
  Scene s;
  const uint32_t m = test::add_material(s, glm::vec3(0.5f));
  const float e = 1e-3f;
  s.positions = {{0, 0, 0}, {e, 0, 0}, {0, e, 0}, {1, 1, 1}, {1 - e, 1, 1}, {1, 1 - e, 1}};
  s.triangles = {{0, 1, 2}, {3, 4, 5}};
  s.triangle_material = {m, m};
  s.triangle_group = {0, 0};
  s.groups = {"g"};
  return test::finished(s);
}

}  // namespace

// ---- emitter samples ----

TEST_CASE("emitter samples carry exactly the emitters' flux and lie on them", "[baselines]") {
  const Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  double want = 0.0;
  for (uint32_t t = 0; t < s.triangle_count(); ++t) want += kPi * s.area(t) * s.materials[s.triangle_material[t]].emission.g;
  for (uint32_t count : {1u, 7u, 64u}) {
    const std::vector<Light> l = emitter_lights(s, count, 3);
    REQUIRE(l.size() == count);
    double flux = 0.0;
    for (const Light& x : l) {
      CHECK(x.type == Light::Type::kCosine);
      CHECK(x.direction.y == Approx(-1.0f).margin(1e-5));  // the Cornell light faces down
      CHECK(x.position.y == Approx(1.98f).margin(0.01));
      flux += kPi * x.intensity.g;
    }
    CAPTURE(count);
    CHECK(flux == Approx(want).epsilon(1e-5));
  }
}

TEST_CASE("a cosine light lights a point at I cos(theta_light) cos(theta) / d^2, the same in GL and on the CPU", "[baselines][gl]") {
  // A floor and a cosine light 1 above it, tilted 45 degrees about z.
  Scene s;
  const uint32_t m = test::add_material(s, glm::vec3(0.5f));
  add_quad(s, {-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}, m);
  s = test::finished(s);
  Light l;
  l.type = Light::Type::kCosine;
  l.position = {0, 0, 1};
  l.direction = glm::normalize(glm::vec3(1, 0, -1));
  l.intensity = glm::vec3(3.0f);
  const test::DirectLight d = test::direct_light_cpu_and_gl(s, l, 100);
  const std::vector<glm::vec3>& cpu = d.cpu;
  const std::vector<glm::vec3>& gpu = d.gpu;
  for (uint32_t i = 0; i < d.patches.size(); ++i) {
    double analytic = 0.0;
    for (uint32_t q = d.patches.sample_begin[i]; q < d.patches.sample_begin[i + 1]; ++q) {
      const glm::dvec3 to = glm::dvec3(l.position - d.patches.sample_point[q]);
      const double r = glm::length(to);
      analytic += 3.0 * std::max(0.0, glm::dot(glm::dvec3(l.direction), -to / r)) * (to.z / r) / (r * r);
    }
    analytic /= d.patches.sample_begin[i + 1] - d.patches.sample_begin[i];
    CAPTURE(i);
    CHECK(cpu[i].g == Approx(analytic).epsilon(1e-4).margin(1e-6));
    CHECK(gpu[i].g == Approx(analytic).epsilon(0.01).margin(1e-4));
  }
}

// ---- instant radiosity ----

TEST_CASE("VPL first bounce from a disk under a point light matches the analytic irradiance above it", "[baselines][vpl]") {
  // Disk of radius 4 and albedo 0.5 at z = 0, point light of intensity 1 at height h = 1. A
  // receiver on the axis at height z facing down gets, from the disk's radiance
  // L(s) = rho I h / (pi (h^2 + s^2)^1.5), E(z) = int_0^R L(s) z^2 / (z^2 + s^2)^2 2 pi s ds.
  Scene s;
  const float rho = 0.5f, R = 4.0f, h = 1.0f;
  const uint32_t m = test::add_material(s, glm::vec3(rho));
  test::add_disk(s, {0, 0, 0}, {0, 0, 1}, R, 256, m);
  s = test::finished(s);
  RayScene rays(s);
  Light l;
  l.position = {0, 0, h};
  l.intensity = glm::vec3(1.0f);
  VplOptions o;
  o.paths = 40000;
  o.max_bounces = 1;
  o.clamp = 0.0f;
  o.seed = 7;
  const Vpls v = trace_vpls(s, rays, std::span<const Light>(&l, 1), o);
  // About (1 - h / sqrt(h^2 + R^2)) / 2 = 38% of the paths reach the disk.
  CHECK(double(v.size()) / o.paths == Approx(0.5 * (1.0 - h / std::sqrt(h * h + R * R))).margin(0.01));
  for (float z : {0.5f, 2.0f}) {
    double analytic = 0.0;
    const int steps = 20000;
    for (int k = 0; k < steps; ++k) {  // midpoint rule
      const double r = (k + 0.5) * R / steps;
      const double L = rho * h / (kPi * std::pow(h * h + r * r, 1.5));
      analytic += L * z * z / std::pow(z * z + r * r, 2.0) * 2.0 * kPi * r * (R / steps);
    }
    // Above the light the receiver also sees it directly: I / (z - h)^2.
    if (z > h) analytic += 1.0 / ((z - h) * (z - h));
    const glm::vec3 p(0, 0, z), n(0, 0, -1);
    const std::vector<glm::vec3> e = vpl_irradiance(v, rays, std::span<const glm::vec3>(&p, 1), std::span<const glm::vec3>(&n, 1));
    CAPTURE(z, analytic, e[0].g);
    CHECK(e[0].g == Approx(analytic).epsilon(0.03));
  }
}

TEST_CASE("VPL paths and images are deterministic per seed and differ between seeds", "[baselines][vpl]") {
  const Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  RayScene rays(s);
  VplOptions o;
  o.paths = 64;
  const Vpls a = trace_vpls(s, rays, {}, o), b = trace_vpls(s, rays, {}, o);
  o.seed = 2;
  const Vpls c = trace_vpls(s, rays, {}, o);
  REQUIRE(a.size() > 64);  // every path leaves at least one VPL in the closed box, most several
  CHECK(a.position == b.position);
  CHECK(a.flux == b.flux);
  CHECK(a.position != c.position);
  Camera cam;
  cam.eye = {0, 1, 3.5f};
  cam.target = {0, 1, 0};
  o.seed = 1;
  const std::vector<float> i1 = render_vpl(s, rays, a, cam, 24, 24, o), i2 = render_vpl(s, rays, b, cam, 24, 24, o);
  CHECK(i1 == i2);
}

TEST_CASE("VPL clamping only removes light, and only near the VPLs", "[baselines][vpl]") {
  const Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  RayScene rays(s);
  VplOptions o;
  o.paths = 128;
  o.clamp = 0.0f;
  Vpls v = trace_vpls(s, rays, {}, o);
  std::vector<glm::vec3> p, n;
  for (int k = 0; k < 200; ++k) {  // floor points, out to the walls
    p.push_back({-0.99f + 1.98f * float(k % 20) / 19.0f, 0.001f, -0.99f + 1.98f * float(k / 20) / 9.0f});
    n.push_back({0, 1, 0});
  }
  const std::vector<glm::vec3> open = vpl_irradiance(v, rays, p, n);
  v.clamp = 0.25f;
  const std::vector<glm::vec3> clamped = vpl_irradiance(v, rays, p, n);
  double lost = 0.0, total = 0.0;
  for (size_t k = 0; k < p.size(); ++k) {
    CHECK(clamped[k].g <= open[k].g + 1e-6f);
    lost += open[k].g - clamped[k].g;
    total += open[k].g;
  }
  CHECK(lost > 0.0);
  CHECK(lost < 0.2 * total);
}

// ---- light propagation volumes ----

TEST_CASE("LPV: one propagation step moves a single VPL's flux to its six neighbours, conserved and shaped by the face solid angles",
          "[baselines][lpv]") {
  const Scene s = empty_unit_cube();
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, s, Precomputed{});
  gl::LpvOptions o;
  o.grid = 8;
  rt.lpv_configure(o);
  const glm::ivec3 dims = rt.lpv_dims();
  REQUIRE(dims == glm::ivec3(8));
  const double cell = rt.lpv_cell();
  CHECK(cell == Approx(0.125).epsilon(1e-5));
  const glm::dvec3 nv(1, 0, 0);
  const glm::dvec3 phi(1.0, 0.5, 0.25);
  const glm::ivec3 src(3, 4, 4);
  // Injection moves a VPL half a cell along its normal: put it half a cell before the centre.
  const glm::vec3 pos = rt.lpv_origin() + float(cell) * (glm::vec3(src) + 0.5f) - 0.5f * float(cell) * glm::vec3(nv);
  const glm::vec3 normal(nv), flux(phi);
  rt.lpv_inject(std::span<const glm::vec3>(&pos, 1), std::span<const glm::vec3>(&normal, 1), std::span<const glm::vec3>(&flux, 1));
  auto at = [&](const std::vector<float>& c, glm::ivec3 q, int colour) {
    const size_t k = (size_t(q.z) * dims.y + q.y) * dims.x + q.x;
    return glm::dvec4(c[k * 12 + 4 * colour], c[k * 12 + 4 * colour + 1], c[k * 12 + 4 * colour + 2], c[k * 12 + 4 * colour + 3]);
  };
  const std::vector<float> injected = rt.lpv_coefficients();
  for (int c = 0; c < 3; ++c) {
    const glm::dvec4 want = sh_cos(nv) * (phi[c] / kPi), got = at(injected, src, c);
    for (int i = 0; i < 4; ++i) CHECK(got[i] == Approx(want[i]).margin(1e-6));
  }
  rt.lpv_propagate(1);
  const std::vector<float> after = rt.lpv_coefficients();
  // Expected, per neighbour src + d: sum over its faces f != -d of dOmega_f I(w_f) / pi x the lobe
  // around n_f, with I(w) = (Phi / pi) (0.25 + 0.5 n . w) the injected lobe.
  const glm::ivec3 axes[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  double moved = 0.0, front = 0.0, side = 0.0;
  for (const glm::ivec3& d : axes) {
    glm::dvec4 want(0.0);
    for (const glm::ivec3& f : axes) {
      if (f == -d) continue;
      const glm::dvec3 w = glm::normalize(glm::dvec3(d) + 0.5 * glm::dvec3(f));
      const double omega = f == d ? 0.4006696846 : 0.4234413544;
      want += sh_cos(glm::dvec3(f)) * (omega * glm::dot(sh_cos(nv) / kPi, sh_dir(w)) / kPi);
    }
    for (int c = 0; c < 3; ++c) {
      const glm::dvec4 got = at(after, src + d, c);
      CAPTURE(d.x, d.y, d.z, c);
      for (int i = 0; i < 4; ++i) CHECK(got[i] == Approx(want[i] * phi[c]).margin(1e-6));
    }
    // A lobe's flux is its integral over the sphere: c00 x Y00 x 4 pi.
    const double f = at(after, src + d, 1).x * 0.282094792 * 4.0 * kPi;
    moved += f;
    if (d == glm::ivec3(1, 0, 0)) front = f;
    if (d == glm::ivec3(0, 1, 0)) side = f;
  }
  CHECK(moved == Approx(phi[1]).epsilon(1e-4));  // the step conserves flux (no occlusion)
  CHECK(front > side);                           // most goes where the VPL faces
  // The source keeps only its injected lobe and nothing reaches two cells away.
  for (int c = 0; c < 3; ++c) {
    const glm::dvec4 d0 = at(after, src, c) - at(injected, src, c);
    CHECK(glm::length(d0) < 1e-7);
    CHECK(glm::length(at(after, src + glm::ivec3(2, 0, 0), c)) < 1e-9);
    CHECK(glm::length(at(after, src + glm::ivec3(1, 1, 0), c)) < 1e-9);
  }
  // The lookup: irradiance E = max(0, c . z(-n)) / s^2 from the trilinear grid half a cell along n.
  // At the front neighbour's centre, facing back at the VPL, it samples halfway between the two cells.
  const glm::vec3 p = rt.lpv_origin() + float(cell) * (glm::vec3(src + glm::ivec3(1, 0, 0)) + 0.5f), n(-1, 0, 0);
  const std::vector<glm::vec3> e = rt.lpv_irradiance(std::span<const glm::vec3>(&p, 1), std::span<const glm::vec3>(&n, 1));
  const glm::dvec4 mid = 0.5 * (at(after, src, 1) + at(after, src + glm::ivec3(1, 0, 0), 1));
  CHECK(e[0].g == Approx(std::max(0.0, glm::dot(mid, sh_cos(-glm::dvec3(n)))) / (cell * cell)).epsilon(1e-4));
  // Farther along the axis the light falls off: one and a half, two cells from the source.
  const glm::vec3 q1 = p + glm::vec3(0.5f * float(cell), 0, 0), q2 = p + glm::vec3(float(cell), 0, 0);
  const glm::vec3 pts[2] = {q1, q2}, nrm[2] = {n, n};
  const std::vector<glm::vec3> far = rt.lpv_irradiance(pts, nrm);
  CHECK(far[0].g < e[0].g);
  CHECK(far[1].g < far[0].g);
}

TEST_CASE("LPV: a thin wall's geometry volume passes a quarter (one face) to a half (two faces) of the light: it leaks", "[baselines][lpv]") {
  // A wall across a unit cube at x = 0.5, on a plane of the geometry volume's corners, a VPL on the
  // left facing it. Per face of area s^2 per corner the blocking potential is the clamped cosine
  // lobe around -n, 0.25 + 0.5 (-n . w) in 2 bands: 3/4 for light striking the face, and with both
  // faces (0.25 + 0.5 c) + (0.25 - 0.5 c) = 1/2 whatever the direction.
  Scene s;
  const uint32_t m = test::add_material(s, glm::vec3(0.5f));
  const float e = 1e-3f;  // two specks at opposite corners make the bounds the unit cube
  add_quad(s, {0, 0, 0}, {e, 0, 0}, {e, e, 0}, {0, e, 0}, m);
  add_quad(s, {1, 1, 1}, {1 - e, 1, 1}, {1 - e, 1 - e, 1}, {1, 1 - e, 1}, m);
  Scene front = s, back = s, two;
  add_quad(front, {0.5f, 0, 0}, {0.5f, 0, 1}, {0.5f, 1, 1}, {0.5f, 1, 0}, m);  // faces -x, towards the VPL
  add_quad(back, {0.5f, 0, 0}, {0.5f, 1, 0}, {0.5f, 1, 1}, {0.5f, 0, 1}, m);   // faces +x, away from it
  two = front;
  add_quad(two, {0.5f, 0, 0}, {0.5f, 1, 0}, {0.5f, 1, 1}, {0.5f, 0, 1}, m);
  front = test::finished(front);
  back = test::finished(back);
  two = test::finished(two);
  auto behind = [&](const Scene& s, bool occlusion) {
    auto ctx = gl::create_context(gl::Backend::kOsmesa);
    gl::Runtime rt(*ctx, s, Precomputed{});
    gl::LpvOptions o;
    o.grid = 16;
    o.occlusion = occlusion;
    rt.lpv_configure(o);
    const glm::vec3 pos(0.1f, 0.5f, 0.5f), normal(1, 0, 0), flux(1e4f);
    rt.lpv_inject(std::span<const glm::vec3>(&pos, 1), std::span<const glm::vec3>(&normal, 1), std::span<const glm::vec3>(&flux, 1));
    rt.lpv_propagate(16);
    const glm::vec3 p(0.9f, 0.5f, 0.5f), n(-1, 0, 0);  // right of the wall, facing it
    return rt.lpv_irradiance(std::span<const glm::vec3>(&p, 1), std::span<const glm::vec3>(&n, 1))[0].g;
  };
  const float open = behind(two, false), two_faces = behind(two, true), facing = behind(front, true), away = behind(back, true);
  CAPTURE(open, two_faces, facing, away);
  REQUIRE(open > 0.0f);
  // Straight through, the wall passes 1/4 (facing) or 1/2 (two faces); light that crosses obliquely
  // (side faces) is blocked less, and a face turned away blocks only that oblique light (its lobe is
  // clamped at 0 head-on). So two faces block less than one: the back face's lobe cancels part of
  // the front's, a property of 2 bands.
  CHECK(away / open > 0.9);
  CHECK(facing / open > 0.2);
  CHECK(facing / open < 0.5);
  CHECK(two_faces / open > 0.4);
  CHECK(two_faces / open < 0.7);
  CHECK(facing < two_faces);
}

TEST_CASE("LPV frames are deterministic and light the Cornell box beyond its direct light", "[baselines][lpv]") {
  const Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, s, Precomputed{});
  gl::LpvOptions o;
  o.grid = 16;
  o.iterations = 32;
  o.rsm_size = 16;
  rt.lpv_configure(o);
  const std::vector<Light> lights = emitter_lights(s, 8, 1);
  rt.set_lights(lights);
  rt.lpv_update();
  const std::vector<float> a = rt.lpv_coefficients();
  rt.lpv_update();
  const std::vector<float> b = rt.lpv_coefficients();
  CHECK(a == b);
  // The ceiling sees no direct light (the lamp faces down) but the LPV's indirect light. No
  // tolerance is derived: LPV (2 SH bands propagated cell to cell, Kaplanyan and Dachsbacher 2010)
  // has no error bound, and on a 16^3 grid it delivers only a small share of the light that the
  // exact transport brings to the ceiling with the same lights (measured 0.019 against 0.250, 7.6%;
  // stated in the comment, not used as a bound). The claim is the light's arrival: at least 1% of
  // the exact indirect irradiance at the ceiling patch nearest the point (a floor for "arrived",
  // under the measured share by 7 x, not a tolerance).
  const glm::vec3 p(0, 1.98f, 0.5f), n(0, -1, 0);
  const glm::vec3 e = rt.lpv_irradiance(std::span<const glm::vec3>(&p, 1), std::span<const glm::vec3>(&n, 1))[0];
  const test::Precompute& pre = test::cornell_precompute(600);
  const uint32_t count = pre.t.n;
  const RayScene rays(pre.scene);
  const std::vector<glm::vec3> direct = direct_from_lights(pre.patches, rays, lights);
  std::vector<glm::vec3> indirect(count);
  multiply_dense(pre.t, direct, indirect);
  uint32_t at = 0;
  float nearest = INFINITY;
  for (uint32_t i = 0; i < count; ++i)
    if (pre.patches.normal[i].y < -0.9f && glm::length(pre.patches.center[i] - p) < nearest) nearest = glm::length(pre.patches.center[i] - p), at = i;
  CAPTURE(e.g, indirect[at].g, direct[at].g, nearest);
  REQUIRE(direct[at].g == 0.0f);  // the ceiling gets no direct light: all of it is indirect
  CHECK(e.g > 0.01f * indirect[at].g);
}

TEST_CASE("LPV: the reflective shadow maps inject the flux a lit floor reflects, rho I Omega (point) or rho E A (directional)",
          "[baselines][lpv]") {
  // An 8 x 8 floor of albedo 0.5 (a speck 8 above makes the grid a cube). Injected flux is the sum
  // over cells of each lobe's integral, c00 Y00 4 pi.
  Scene s;
  const uint32_t m = test::add_material(s, glm::vec3(0.5f));
  add_quad(s, {-4, 0, -4}, {-4, 0, 4}, {4, 0, 4}, {4, 0, -4}, m);
  const float e = 1e-3f;
  add_quad(s, {-4, 8, -4}, {-4 + e, 8, -4}, {-4 + e, 8, -4 + e}, {-4, 8, -4 + e}, m);
  s = test::finished(s);
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, s, Precomputed{});
  gl::LpvOptions o;
  o.grid = 16;
  o.iterations = 0;
  o.rsm_size = 256;  // the floor's edges fall between texels: about 1% at this size
  rt.lpv_configure(o);
  auto injected = [&](const Light& l) {
    rt.set_lights(std::span<const Light>(&l, 1));
    rt.lpv_update();
    const std::vector<float> c = rt.lpv_coefficients();
    double flux = 0.0;
    for (size_t k = 0; k < c.size(); k += 12) flux += c[k + 4] * 0.282094792 * 4.0 * kPi;  // green
    return flux;
  };
  Light point;
  point.position = {0, 1, 0};
  point.intensity = glm::vec3(1.0f);
  // Solid angle of a square of half-side a seen from height h on its axis: 4 asin(a^2 / (a^2 + h^2)).
  CHECK(injected(point) == Approx(0.5 * 4.0 * std::asin(16.0 / 17.0)).epsilon(0.01));
  Light sun;
  sun.type = Light::Type::kDirectional;
  sun.direction = glm::normalize(glm::vec3(0.3f, -1.0f, 0.0f));
  sun.intensity = glm::vec3(2.0f);
  // Irradiance on the floor E cos(theta), over its 64 m^2.
  CHECK(injected(sun) == Approx(0.5 * 2.0 * (1.0 / std::sqrt(1.09)) * 64.0).epsilon(0.02));
}
