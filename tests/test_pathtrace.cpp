// tests/test_pathtrace.cpp - the reference path tracer against the furnace tests of REFERENCE.md.
#include <catch2/catch.hpp>
#include <tbb/global_control.h>

#include "radiosity.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "methods/pathtrace.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {
double mean(const std::vector<float>& img) {
  double s = 0.0;
  for (float v : img) s += v;
  return s / double(img.size());
}
// Half a unit above the plane z = 0, looking straight down with a 30 degree field: sees only the plane.
Camera camera_above_plane() {
  Camera cam;
  cam.eye = {0, 0, 0.5f};
  cam.target = {0, 0, 0};
  cam.up = {0, 1, 0};
  cam.yfov = glm::radians(30.0f);
  return cam;
}
}  // namespace

TEST_CASE("path tracer furnace: inside a closed box of albedo 0.5 and emission 1 every pixel sees 2", "[pathtrace]") {
  Scene s;
  add_box(s, {0, 0, 0}, {1, 1, 1}, add_material(s, glm::vec3(0.5f), glm::vec3(1.0f)), /*inward=*/true);
  s = finished(s);
  RayScene rays(s);
  Camera cam;
  cam.eye = {0.5f, 0.5f, 0.5f};
  cam.target = {0.2f, 0.4f, 0.0f};
  cam.yfov = glm::radians(90.0f);
  PathTraceOptions o;
  o.spp = 256;
  const std::vector<float> img = path_trace(s, rays, {}, cam, 16, 16, o);
  CHECK(mean(img) == Approx(2.0).epsilon(0.01));  // L = Ke / (1 - rho)
  for (float v : img) REQUIRE(v == Approx(2.0).epsilon(0.2));  // each pixel, with its noise at 256 spp
}

TEST_CASE("path tracer open plane: albedo 0.5 under a uniform emitter of radiance 1 has radiance 0.5", "[pathtrace]") {
  Scene s;
  const uint32_t ground = add_material(s, glm::vec3(0.5f)), sky = add_material(s, glm::vec3(0.0f), glm::vec3(1.0f));
  const float r = 200.0f;  // the emitter's half-size at height 1: it covers all but 1e-4 of the hemisphere
  add_quad(s, {-r, -r, 0}, {r, -r, 0}, {r, r, 0}, {-r, r, 0}, ground);
  add_quad(s, {-r, -r, 1}, {-r, r, 1}, {r, r, 1}, {r, -r, 1}, sky);  // faces down
  s = finished(s);
  RayScene rays(s);
  const Camera cam = camera_above_plane();
  PathTraceOptions o;
  o.spp = 128;
  const std::vector<float> img = path_trace(s, rays, {}, cam, 16, 16, o);
  CHECK(mean(img) == Approx(0.5).epsilon(0.01));
}

TEST_CASE("the path tracer is deterministic per seed whatever the thread count", "[pathtrace]") {
  Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  RayScene rays(s);
  Camera cam;
  cam.eye = {0, 1, 6.8f};
  cam.target = {0, 1, 0};
  cam.yfov = glm::radians(19.5f);
  Light l;
  l.position = {0.2f, 1.5f, 0.3f};
  PathTraceOptions o;
  o.spp = 8;
  o.seed = 5;
  auto run = [&](int threads) {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
    return path_trace(s, rays, std::span<const Light>(&l, 1), cam, 48, 48, o);
  };
  const std::vector<float> a = run(1), b = run(2);
  CHECK(a == b);
  o.seed = 6;
  CHECK(run(2) != a);
}

TEST_CASE("path tracer and radiosity under a uniform sky: an open plane of albedo 0.5 under sky radiance 1 has radiance 0.5", "[pathtrace][sky]") {
  Scene s;
  const uint32_t ground = add_material(s, glm::vec3(0.5f));
  const float r = 200.0f;  // large enough that the camera sees only the plane
  add_quad(s, {-r, -r, 0}, {r, -r, 0}, {r, r, 0}, {-r, r, 0}, ground);
  s = finished(s);
  RayScene rays(s);
  const Camera cam = camera_above_plane();
  PathTraceOptions o;
  o.spp = 64;
  o.sky = glm::vec3(1.0f);
  const std::vector<float> img = path_trace(s, rays, {}, cam, 16, 16, o);
  CHECK(mean(img) == Approx(0.5).epsilon(1e-4));  // every bounce ray escapes: no noise at all
  // Radiosity: every patch sees the whole sky, irradiance pi, reflected radiance rho pi / pi.
  SimplifyOptions so;
  so.patch_budget = 100;
  Precomputed d;
  d.patches = simplify(s, so);
  const FormFactors f = form_factors(d.patches, rays, {});
  d.emitter_irradiance = direct_from_emitters(f, d.patches);
  d.sky_visibility = f.sky;
  const std::vector<glm::vec3> e = fixed_irradiance(d, glm::vec3(1.0f));
  for (uint32_t i = 0; i < d.patches.size(); ++i) REQUIRE(e[i].g * 0.5 / M_PI == Approx(0.5).epsilon(1e-6));
}
