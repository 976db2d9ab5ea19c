// tests/test_lights.cpp - punctual lights and shading normals against closed forms (issue 31,
// point 6): the spot cone's falloff (gl/shading.glsl: t = clamp((cos - cos_outer) / (cos_inner -
// cos_outer)), smoothstep t^2 (3 - 2t), glTF's reference), its direct light on patches on the CPU and
// in GL, smooth shading with tilted vertex normals in the CPU and GL images and the path tracer,
// glTF's spot and directional lights as loaded, and the automatic placement of the frame's parts.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <cstring>
#include <fstream>

#include "fixtures.hpp"
#include "stages/frame.hpp"
#include "radiosity.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "formats/files.hpp"
#include "stages/lights.hpp"
#include "methods/pathtrace.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {

// The spot falloff written out from its definition, in double.
double spot_falloff(double cos_angle, double inner, double outer) {
  const double t = std::clamp((cos_angle - std::cos(outer)) / (std::cos(inner) - std::cos(outer)), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

// A spot 1 above the floor's origin pointing down, cones 20 and 30 degrees, coloured intensity.
Light down_spot() {
  Light l;
  l.type = Light::Type::kSpot;
  l.position = {0.0f, 1.0f, 0.0f};
  l.direction = {0.0f, -1.0f, 0.0f};
  l.inner_cone = float(glm::radians(20.0));
  l.outer_cone = float(glm::radians(30.0));
  l.intensity = {1.0f, 2.0f, 3.0f};
  return l;
}

// E at floor point x (normal +y) from down_spot, closed form: I falloff(cos) cos / d^2.
glm::dvec3 spot_on_floor(const Light& l, glm::vec3 x) {
  const glm::dvec3 to = glm::dvec3(l.position) - glm::dvec3(x);
  const double d2 = glm::dot(to, to), c = to.y / std::sqrt(d2);  // the angle off the axis is the angle to the normal
  return glm::dvec3(l.intensity) * (spot_falloff(c, l.inner_cone, l.outer_cone) * c / d2);
}

Scene floor_scene(float half, glm::vec3 albedo) {
  Scene s;
  add_quad(s, {-half, 0, half}, {half, 0, half}, {half, 0, -half}, {-half, 0, -half}, add_material(s, albedo));
  return finished(s);
}

Camera look(glm::vec3 eye, glm::vec3 target, float fov_deg) {
  Camera c;
  c.eye = eye;
  c.target = target;
  c.up = {0, 1, 0};
  c.yfov = glm::radians(fov_deg);
  return c;
}

}  // namespace

TEST_CASE("a spot light at 25 degrees off its axis, between inner 20 and outer 30, gives I smoothstep(cos) cos / d^2", "[lights]") {
  // Floor points at angle a off the axis of a spot 1 above them: d = 1 / cos a, surface cosine cos a.
  // Inside the inner cone the full I cos^3 a, beyond the outer none, between them the smoothstep of
  // t = (cos a - cos 30) / (cos 20 - cos 30); at 25 degrees t = 0.5468, smoothstep 0.5700. The same
  // formula text runs in GL (gl/shading.glsl): float rounding only, but cos a - cos 30 cancels near
  // the outer cone (at 29.5 degrees t = 0.059: a float ulp of the cosines is 1.4e-5 of the difference,
  // twice that in t^2), so 1e-4 relative; a wrong falloff (linear t: 0.059 at 29.5 degrees against
  // smoothstep's 0.010) is off by far more.
  const Light l = down_spot();
  CHECK(spot_falloff(std::cos(glm::radians(25.0)), l.inner_cone, l.outer_cone) == Approx(0.5700).epsilon(2e-4));
  for (double deg : {0.0, 10.0, 19.5, 20.5, 25.0, 29.5, 30.5, 45.0}) {
    for (double azimuth : {0.0, 2.0}) {
      const double r = std::tan(glm::radians(deg));
      const glm::vec3 x(float(r * std::cos(azimuth)), 0.0f, float(r * std::sin(azimuth)));
      Ray shadow;
      const glm::vec3 e = light_irradiance(l, x, glm::vec3(0, 1, 0), 1e-4f, &shadow);
      const glm::dvec3 want = spot_on_floor(l, x);
      CAPTURE(deg, azimuth, e.b, want.b);
      for (int c = 0; c < 3; ++c) CHECK(double(e[c]) == Approx(want[c]).epsilon(1e-4).margin(1e-7));
    }
  }
}

TEST_CASE("a spot light's direct light on patches equals the mean of the closed form over their sample points, on the CPU and in GL within 1%", "[lights][gl]") {
  // A 3 x 3 floor (nothing occludes it) under down_spot. The CPU (direct_from_lights) evaluates the
  // same formula at the same sample points: 1e-4 (float rounding of the mean). GL's pass takes the
  // same points and formula with shadow maps for visibility (PCF on an unoccluded floor: 1): 1%,
  // per patch where the light is more than 1% of its peak and over the whole floor.
  const Scene s = floor_scene(1.5f, glm::vec3(0.5f));
  const Light l = down_spot();
  const DirectLight d = direct_light_cpu_and_gl(s, l, 300);
  const Patches& p = d.patches;
  double peak = 0.0, sum_exact = 0.0, sum_cpu = 0.0, sum_gl = 0.0;
  std::vector<double> exact(p.size(), 0.0);
  for (uint32_t i = 0; i < p.size(); ++i) {
    for (uint32_t q = p.sample_begin[i]; q < p.sample_begin[i + 1]; ++q) exact[i] += spot_on_floor(l, p.sample_point[q]).g;
    exact[i] /= double(p.sample_begin[i + 1] - p.sample_begin[i]);
    peak = std::max(peak, exact[i]);
    sum_exact += p.area[i] * exact[i], sum_cpu += p.area[i] * d.cpu[i].g, sum_gl += p.area[i] * d.gpu[i].g;
  }
  REQUIRE(peak > 1.0);  // I_g = 2 at distance 1 below the spot
  int lit = 0, penumbra = 0;
  for (uint32_t i = 0; i < p.size(); ++i) {
    CAPTURE(i, p.center[i].x, p.center[i].z, exact[i], d.cpu[i].g, d.gpu[i].g);
    CHECK(double(d.cpu[i].g) == Approx(exact[i]).epsilon(1e-4).margin(1e-6));
    if (exact[i] > 0.01 * peak) {
      ++lit;
      penumbra += exact[i] < 0.9 * peak * std::pow(std::cos(glm::radians(20.0)), 3.0);
      CHECK(double(d.gpu[i].g) == Approx(exact[i]).epsilon(0.01));
    }
  }
  CAPTURE(lit, penumbra, sum_exact, sum_cpu, sum_gl);
  CHECK(penumbra > 4);  // patches between the cones, where the smoothstep decides
  CHECK(sum_cpu == Approx(sum_exact).epsilon(1e-4));
  CHECK(sum_gl == Approx(sum_exact).epsilon(0.01));
}

TEST_CASE("smooth shading: a floor whose vertex normals lean 60 degrees, under a vertical light, has radiance rho / pi E cos 60", "[lights][gl][pathtrace]") {
  // The floor's geometric normal is +y; every vertex normal leans 60 degrees towards +x. A
  // directional light straight down of irradiance E = 2 then gives E cos 60 at the shading normal
  // (Scene::shading_normal), radiance 0.5 / pi x 2 x 0.5 = 0.159: in the CPU final image, the GL
  // final pass and the path tracer. Nothing else lights the floor (no emitter, no sky, nothing to
  // bounce from), so the answer is exact to float rounding: 1e-3 (GL's 8-bit-free float target).
  Scene s;
  add_quad(s, {-2, 0, 2}, {2, 0, 2}, {2, 0, -2}, {-2, 0, -2}, add_material(s, glm::vec3(0.5f)));
  const glm::vec3 lean(std::sin(glm::radians(60.0f)), std::cos(glm::radians(60.0f)), 0.0f);
  s.normals.assign(s.positions.size(), lean);
  s = finished(s);
  REQUIRE(glm::dot(s.shading_normal(0, 0.3f, 0.3f), lean) == Approx(1.0f).epsilon(1e-6));
  Light sun;
  sun.type = Light::Type::kDirectional;
  sun.direction = {0, -1, 0};
  sun.intensity = glm::vec3(2.0f);
  const std::span<const Light> lights(&sun, 1);
  const float want = 0.5f / float(M_PI) * 2.0f * 0.5f;
  const Camera cam = look({0, 2, 1}, {0, 0, 0}, 30.0f);
  const int size = 16;
  auto all_equal = [&](const std::vector<float>& img, const char* what) {
    CAPTURE(what);
    REQUIRE(img.size() == size_t(size) * size * 3);
    for (size_t k = 0; k < img.size(); ++k) {
      CAPTURE(k / 3, img[k]);
      REQUIRE(img[k] == Approx(want).epsilon(1e-3));
    }
  };
  const RayScene rays(s);
  // The frame (patches, no transport to speak of: the floor sees nothing), CPU and GL images.
  Precomputed d;
  SimplifyOptions so;
  so.patch_budget = 16;
  d.patches = simplify(s, so);
  const FormFactors f = form_factors(d.patches, rays, {});
  d.transport = compress(transport(f, d.patches, {}), d.patches, {});
  d.emitter_irradiance = direct_from_emitters(f, d.patches);
  d.sky_visibility = f.sky;
  TransferOptions to;
  to.kind = TransferKind::kPatches;
  d.receivers = make_receivers(s, d.patches, rays, d.emitter_irradiance, d.sky_visibility, to);
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  for (FrameSettings::Where where : {FrameSettings::Where::kCpu, FrameSettings::Where::kGl}) {
    FrameSettings fs;
    fs.image = fs.direct = where;
    FrameRenderer fr(s, d, ctx.get(), rays, fs);
    all_equal(fr.render(lights, cam, size, size, fr.compressed_cpu()).image.rgb, where == FrameSettings::Where::kCpu ? "CPU image" : "GL image");
  }
  PathTraceOptions po;
  po.spp = 4;
  all_equal(path_trace(s, rays, lights, cam, size, size, po), "path tracer");
}

TEST_CASE("glTF spot and directional lights load with their node's position and direction, cones and colour x intensity", "[lights][scene]") {
  // KHR_lights_punctual: a light shines along its node's -z; the spot's node is turned -90 degrees
  // about x (-z -> -y) and placed at (1, 2, 3) under a parent at (0, 10, 0); intensity is colour x
  // intensity. The directional light's node is not turned: it shines along -z.
  const float pos[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
  const uint16_t idx[6] = {0, 1, 2, 0, 2, 3};
  std::vector<uint8_t> buf(sizeof pos + sizeof idx);
  std::memcpy(buf.data(), pos, sizeof pos);
  std::memcpy(buf.data() + sizeof pos, idx, sizeof idx);
  const std::string json = R"({
  "asset": {"version": "2.0"},
  "extensionsUsed": ["KHR_lights_punctual"],
  "scene": 0,
  "scenes": [{"nodes": [0, 1, 3]}],
  "nodes": [
    {"name": "quad", "mesh": 0},
    {"name": "rig", "translation": [0, 10, 0], "children": [2]},
    {"name": "spot", "translation": [1, 2, 3], "rotation": [-0.70710678, 0, 0, 0.70710678], "extensions": {"KHR_lights_punctual": {"light": 0}}},
    {"name": "sun", "extensions": {"KHR_lights_punctual": {"light": 1}}}
  ],
  "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
  "materials": [{"name": "white", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0]}}],
  "extensions": {"KHR_lights_punctual": {"lights": [
    {"name": "cone", "type": "spot", "color": [1.0, 0.5, 0.25], "intensity": 8.0, "range": 20.0,
     "spot": {"innerConeAngle": 0.3, "outerConeAngle": 0.6}},
    {"name": "sunlight", "type": "directional", "color": [1.0, 0.9, 0.8], "intensity": 3.0}]}},
  "buffers": [{"uri": "data:application/octet-stream;base64,)" + base64(buf) + R"(", "byteLength": 60}],
  "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 12}],
  "accessors": [
    {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
    {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"}
  ]
})";
  const std::string path = temp_path("lights.gltf");
  std::ofstream(path, std::ios::binary) << json;
  const Scene s = load_scene(path);
  REQUIRE(s.lights.size() == 2);
  const Light& spot = s.lights[0].type == Light::Type::kSpot ? s.lights[0] : s.lights[1];
  const Light& sun = s.lights[0].type == Light::Type::kSpot ? s.lights[1] : s.lights[0];
  REQUIRE(spot.type == Light::Type::kSpot);
  REQUIRE(sun.type == Light::Type::kDirectional);
  CHECK(spot.name == "cone");
  for (int k = 0; k < 3; ++k) {
    CHECK(spot.position[k] == Approx(glm::vec3(1, 12, 3)[k]).margin(1e-5));
    CHECK(glm::normalize(spot.direction)[k] == Approx(glm::vec3(0, -1, 0)[k]).margin(1e-5));
    CHECK(spot.intensity[k] == Approx(glm::vec3(8, 4, 2)[k]).epsilon(1e-6));
    CHECK(glm::normalize(sun.direction)[k] == Approx(glm::vec3(0, 0, -1)[k]).margin(1e-6));
    CHECK(sun.intensity[k] == Approx(glm::vec3(3.0f, 2.7f, 2.4f)[k]).epsilon(1e-6));
  }
  CHECK(spot.inner_cone == Approx(0.3f));
  CHECK(spot.outer_cone == Approx(0.6f));
  CHECK(spot.range == Approx(20.0f));
  // Loaded, the spot lights a point 1 below it and 0.45 rad off its axis (between its cones) by
  // the closed form: I falloff cos / d^2 with the file's own cones.
  const glm::vec3 x = spot.position + glm::vec3(std::tan(0.45f), -1.0f, 0.0f);
  Ray shadow;
  const glm::vec3 e = light_irradiance(spot, x, glm::vec3(0, 1, 0), 1e-4f, &shadow);
  const double c = std::cos(0.45), want = 8.0 * spot_falloff(c, 0.3, 0.6) * c * c * c;
  CHECK(double(e.r) == Approx(want).epsilon(1e-5));
}

TEST_CASE("on a software rasteriser the automatic placement puts the frame's direct light and image on the CPU", "[lights][gl]") {
  // FrameSettings::kAuto (--image auto, --direct auto): the CPU where the GL device is llvmpipe or
  // softpipe (OSMesa here is llvmpipe), as the settings' comment says; named places are kept.
  const Scene s = floor_scene(1.0f, glm::vec3(0.5f));
  const RayScene rays(s);
  Precomputed d;
  SimplifyOptions so;
  so.patch_budget = 8;
  d.patches = simplify(s, so);
  const FormFactors f = form_factors(d.patches, rays, {});
  d.transport = compress(transport(f, d.patches, {}), d.patches, {});
  d.emitter_irradiance = direct_from_emitters(f, d.patches);
  d.sky_visibility = f.sky;
  d.receivers = make_receivers(s, d.patches, rays, d.emitter_irradiance, d.sky_visibility, {});
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  REQUIRE(software_renderer(*ctx));
  FrameRenderer automatic(s, d, ctx.get(), rays, FrameSettings{});
  CHECK(automatic.direct_on_cpu());
  CHECK(automatic.image_on_cpu());
  FrameSettings gl_both;
  gl_both.image = gl_both.direct = FrameSettings::Where::kGl;
  FrameRenderer named(s, d, ctx.get(), rays, gl_both);
  CHECK(!named.direct_on_cpu());
  CHECK(!named.image_on_cpu());
}

TEST_CASE("a light with a negative or non-finite intensity or position is refused when the scene is finished", "[lights][scene]") {
  // The loaders' boundary (a glTF intensity of 1e40 is infinity as a float): one Error, not NaN pixels.
  for (int bad = 0; bad < 3; ++bad) {
    Scene s;
    s.materials.push_back(Material{"m", glm::vec3(0.5f), glm::vec3(0.0f), false});
    add_quad(s, {-1, 0, -1}, {-1, 0, 1}, {1, 0, 1}, {1, 0, -1}, 0);
    Light l;
    l.name = "lamp";
    if (bad == 0) l.intensity = glm::vec3(1.0f, std::numeric_limits<float>::infinity(), 1.0f);
    if (bad == 1) l.intensity = glm::vec3(-1.0f);
    if (bad == 2) l.position = glm::vec3(std::numeric_limits<float>::quiet_NaN());
    s.lights.push_back(l);
    CAPTURE(bad);
    CHECK_THROWS_WITH(finish_scene(s, "lights.gltf"), Catch::Contains("light 'lamp'"));
  }
}
