// tests/test_prt.cpp - precomputed radiance transfer (prt.cpp): the SH basis, a plane under a
// uniform sky and under a directional light (known answers), a closed box (no sky transfer), the
// interreflections' energy, and --method prt's frame of a lone floor under sky and sun against the path
// tracer and the closed form.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "methods/table.hpp"
#include "radiosity.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "methods/prt.hpp"
#include "methods/pathtrace.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {

// The final gather's receivers of a scene without emitters (make_receivers, kGather) at about
// `budget` patches.
Receivers gather_receivers(const Scene& s, const RayScene& rays, uint32_t budget, uint32_t gather_rays = 256) {
  SimplifyOptions so;
  so.patch_budget = budget;
  const Patches p = simplify(s, so);
  TransferOptions o;
  o.rays = gather_rays;
  return make_receivers(s, p, rays, std::vector<glm::vec3>(p.size(), glm::vec3(0.0f)), std::vector<float>(p.size(), 0.0f), o);
}

// A 4 x 4 floor facing up, nothing else.
Scene floor_scene(glm::vec3 albedo = glm::vec3(0.5f)) {
  Scene s;
  const uint32_t m = add_material(s, albedo);
  add_quad(s, {-2, 0, -2}, {-2, 0, 2}, {2, 0, 2}, {2, 0, -2}, m);
  return finished(s);
}

// The windowed order-3/4 series' irradiance from a directional light of irradiance 1 at angle
// theta to the normal, in closed form: E(theta) = sum_l h_l A_l (2l + 1) / (4 pi) P_l(cos theta),
// A_l the clamped cosine's coefficients pi, 2 pi / 3, pi / 4, 0 (Ramamoorthi and Hanrahan 2001).
double windowed_series(double c, uint32_t order) {
  const double A[4] = {M_PI, 2.0 * M_PI / 3.0, M_PI / 4.0, 0.0};
  const double P[4] = {1.0, c, 0.5 * (3.0 * c * c - 1.0), 0.5 * (5.0 * std::pow(c, 3) - 3.0 * c)};
  double e = 0.0;
  for (uint32_t l = 0; l < order; ++l) e += sh_window(l, order) * A[l] * (2.0 * l + 1.0) / (4.0 * M_PI) * P[l];
  return e;
}
// The same, normalised to 1 at theta = 0 (the light's projection is scaled so,
// sh_directional_scale), clamped at zero as prt_irradiance clamps.
double windowed_irradiance(double cos_theta, uint32_t order) {
  return std::max(0.0, windowed_series(cos_theta, order) / windowed_series(1.0, order));
}

}  // namespace

TEST_CASE("the SH basis is orthonormal up to order 4", "[prt]") {
  // Midpoint quadrature over (cos theta, phi): 400 x 800 cells, exact to about 1e-5 for these
  // polynomials of degree <= 6.
  const uint32_t K = kMaxShOrder * kMaxShOrder;
  std::vector<double> gram(K * K, 0.0);
  const int nt = 400, np = 800;
  float y[K];
  for (int i = 0; i < nt; ++i)
    for (int j = 0; j < np; ++j) {
      const double z = -1.0 + 2.0 * (i + 0.5) / nt, phi = 2.0 * M_PI * (j + 0.5) / np, r = std::sqrt(1.0 - z * z);
      sh_basis(glm::vec3(float(r * std::cos(phi)), float(r * std::sin(phi)), float(z)), kMaxShOrder, y);
      for (uint32_t a = 0; a < K; ++a)
        for (uint32_t b = 0; b < K; ++b) gram[a * K + b] += double(y[a]) * y[b] * (2.0 / nt) * (2.0 * M_PI / np);
    }
  for (uint32_t a = 0; a < K; ++a)
    for (uint32_t b = 0; b < K; ++b) {
      CAPTURE(a, b, gram[a * K + b]);
      CHECK(std::abs(gram[a * K + b] - (a == b ? 1.0 : 0.0)) < 1e-4);
    }
}

TEST_CASE("an unoccluded plane under a uniform sky of radiance L receives pi L at every SH order", "[prt]") {
  const Scene s = floor_scene();
  const RayScene rays(s);
  const Receivers r = gather_receivers(s, rays, 50);
  REQUIRE(r.size() > 0);
  const glm::vec3 L(0.3f, 0.6f, 1.2f);
  for (uint32_t order = 1; order <= kMaxShOrder; ++order) {
    PrtOptions o;
    o.order = order;
    o.rays = 64;
    const PrtVectors t = prt_transfer(r, rays, o);
    const std::vector<glm::vec3> e = prt_irradiance(t, sh_light(order, L, {}));
    // Every ray escapes, so band 0 is exactly pi y_0 (float rounding: 1e-5); the other bands meet
    // the sky's zero coefficients. Nothing is above the plane: no bounce.
    for (size_t i = 0; i < e.size(); ++i)
      for (int c = 0; c < 3; ++c) {
        CAPTURE(order, i, c, e[i][c]);
        REQUIRE(std::abs(e[i][c] - float(M_PI) * L[c]) < 1e-5f * float(M_PI) * L[c]);
      }
  }
}

TEST_CASE("a plane under a directional light receives E cos(theta) within the windowed series' ringing bound", "[prt]") {
  const Scene s = floor_scene();
  const RayScene rays(s);
  const Receivers r = gather_receivers(s, rays, 50);
  for (uint32_t order : {3u, 4u}) {
    PrtOptions o;
    o.order = order;
    o.rays = 4096;  // Monte Carlo noise of the stratified transfer well under the 2% below
    const PrtVectors t = prt_transfer(r, rays, o);
    // The bound: the largest gap between the windowed series and E max(0, cos) over all angles
    // (closed form above, 0.01 degree steps).
    double bound = 0.0;
    for (int k = 0; k <= 18000; ++k) {
      const double c = std::cos(M_PI * k / 18000.0);
      bound = std::max(bound, std::abs(windowed_irradiance(c, order) - std::max(0.0, c)));
    }
    CAPTURE(order, bound);
    // The windowed, normalised series stays within 21% of the light's irradiance at every angle
    // (0.206 at order 3 and 0.163 at order 4, both at grazing light: the blur of a delta).
    CHECK(bound < 0.21);
    // The normalisation in closed form: a facing surface gets exactly E.
    CHECK(std::abs(double(sh_directional_scale(order)) * windowed_series(1.0, order) - 1.0) < 1e-6);
    for (float deg : {0.0f, 30.0f, 60.0f, 85.0f, 120.0f}) {
      const float th = glm::radians(deg);
      Light sun;
      sun.type = Light::Type::kDirectional;
      sun.direction = -glm::vec3(std::sin(th), std::cos(th), 0.0f);  // travelling towards the floor
      sun.intensity = glm::vec3(2.0f);
      const std::vector<glm::vec3> e = prt_irradiance(t, sh_light(order, glm::vec3(0.0f), std::span<const Light>(&sun, 1)));
      const double want = 2.0 * windowed_irradiance(std::cos(th), order), exact = 2.0 * std::max(0.0f, std::cos(th));
      for (size_t i = 0; i < e.size(); ++i) {
        CAPTURE(deg, i, e[i].g, want, exact);
        REQUIRE(std::abs(e[i].g - want) < 0.02 * 2.0);            // the series' closed form, to Monte Carlo noise
        REQUIRE(std::abs(e[i].g - exact) < (bound + 0.02) * 2.0);  // E cos within the ringing bound
      }
    }
  }
}

TEST_CASE("a receiver in a closed box has zero sky transfer, with or without bounces", "[prt]") {
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.8f));
  add_box(s, glm::vec3(0.0f), glm::vec3(1.0f), m, /*inward=*/true);
  s = finished(s);
  const RayScene rays(s);
  const Receivers r = gather_receivers(s, rays, 60);
  REQUIRE(r.size() > 0);
  PrtOptions o;
  o.bounces = 8;
  const PrtVectors t = prt_transfer(r, rays, o);
  CHECK(std::all_of(t.direct.begin(), t.direct.end(), [](float v) { return v == 0.0f; }));
  CHECK(std::all_of(t.total.begin(), t.total.end(), [](float v) { return v == 0.0f; }));
  const std::vector<glm::vec3> e = prt_irradiance(t, sh_light(3, glm::vec3(5.0f), {}));
  for (const glm::vec3& v : e) REQUIRE(v == glm::vec3(0.0f));
}

TEST_CASE("interreflected transfer adds the light a facing wall reflects: a floor beside a white wall under the sky", "[prt]") {
  // A floor with a wall standing on it: each bounce adds light, never takes it away, and the
  // passes converge (the 16th adds < 1e-3 of the total).
  Scene s;
  const uint32_t m = add_material(s, glm::vec3(0.8f));
  add_quad(s, {-2, 0, -2}, {-2, 0, 2}, {2, 0, 2}, {2, 0, -2}, m);
  add_quad(s, {0, 0, -2}, {0, 2, -2}, {0, 2, 2}, {0, 0, 2}, m);  // facing -x
  s = finished(s);
  const RayScene rays(s);
  const Receivers r = gather_receivers(s, rays, 100);
  const ShLight sky = sh_light(3, glm::vec3(1.0f), {});
  double last = 0.0, step15 = 0.0;
  for (uint32_t b : {0u, 1u, 2u, 15u, 16u}) {
    PrtOptions o;
    o.bounces = b;
    const std::vector<glm::vec3> e = prt_irradiance(prt_transfer(r, rays, o), sky);
    double sum = 0.0;
    for (const glm::vec3& v : e) sum += v.g;
    CAPTURE(b, sum, last);
    CHECK(sum >= last);
    if (b == 15) step15 = sum;
    if (b == 16) CHECK((sum - step15) / sum < 1e-3);
    last = sum;
  }
}

TEST_CASE("PRT refuses point lights and emitters with one clear error", "[prt]") {
  MethodSettings ms;
  {
    Scene s = floor_scene();
    const RayScene rays(s);
    auto run = method_named("prt").create(MethodInputs{s, rays, nullptr, nullptr, nullptr, nullptr, nullptr}, ms);
    Light lamp;
    lamp.type = Light::Type::kPoint;
    lamp.name = "lamp";
    lamp.position = {0, 1, 0};
    Camera cam;
    cam.eye = {0, 3, 3}, cam.target = {0, 0, 0};
    CHECK_THROWS_WITH(run->render(std::span<const Light>(&lamp, 1), cam, 8, 8), Catch::Contains("not directional"));
  }
  Scene s = floor_scene();
  s.materials[0].emission = glm::vec3(1.0f);
  const RayScene rays(s);
  CHECK_THROWS_WITH(method_named("prt").create(MethodInputs{s, rays, nullptr, nullptr, nullptr, nullptr, nullptr}, ms), Catch::Contains("emissive"));
}

TEST_CASE("PRT's frame (--method prt) of a lone floor under the sky and the sun equals the path tracer's and rho L + rho / pi E cos", "[prt][pathtrace]") {
  // A 4 x 4 floor of albedo 0.5 sees the whole sky and nothing else. PRT (the hybrid form, the
  // default): the sky through T0, exactly pi y_0 in band 0 for an unoccluded plane, which is all a
  // uniform sky has; the sun's direct light per pixel with a shadow ray (its SH part, T0 L_sun,
  // taken out again exactly: no bounce, the floor sees nothing). The path tracer: the sun by
  // next-event estimation, the sky by every bounce ray, each exactly. Both: rho L_sky + rho / pi
  // E cos theta at every pixel, to float rounding (1e-3).
  const Scene s = floor_scene();
  const RayScene rays(s);
  MethodSettings ms;
  ms.frame.sky = {0.3f, 0.5f, 0.9f};
  ms.frame.image = ms.frame.direct = FrameSettings::Where::kCpu;
  Light sun;
  sun.type = Light::Type::kDirectional;
  sun.direction = glm::normalize(glm::vec3(0.3f, -1.0f, 0.2f));
  sun.intensity = {2.0f, 1.5f, 1.0f};
  const std::span<const Light> lights(&sun, 1);
  Camera cam;
  cam.eye = {0, 2, 2}, cam.target = {0, 0, 0}, cam.up = {0, 1, 0};
  cam.yfov = glm::radians(30.0f);
  const int size = 12;
  const float cos_sun = -sun.direction.y;
  const glm::vec3 want = 0.5f * ms.frame.sky + 0.5f / float(M_PI) * sun.intensity * cos_sun;
  auto run = method_named("prt").create(MethodInputs{s, rays, nullptr, nullptr, nullptr, nullptr, nullptr}, ms);
  const std::vector<float> prt = run->render(lights, cam, size, size).image.rgb;
  PathTraceOptions po;
  po.spp = 4;
  po.sky = ms.frame.sky;
  const std::vector<float> pt = path_trace(s, rays, lights, cam, size, size, po);
  REQUIRE(prt.size() == pt.size());
  for (size_t k = 0; k < prt.size(); ++k) {
    CAPTURE(k / 3, k % 3, prt[k], pt[k], want[int(k % 3)]);
    REQUIRE(prt[k] == Approx(want[int(k % 3)]).epsilon(1e-3));
    REQUIRE(pt[k] == Approx(want[int(k % 3)]).epsilon(1e-3));
  }
}
