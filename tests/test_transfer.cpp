// tests/test_transfer.cpp - the transfer of patch light to the full-resolution scene (transfer.cpp,
// gl/shading.glsl) and the final images that use it, checked on the rendered image: the dark room
// behind a 2 cm wall, a lookup on either side of a wall, the energy the transfer carries, the sky,
// and the CPU image against the GL one.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "stages/frame.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "stages/receivers.hpp"
#include "stages/final_image.hpp"
#include "stages/form_factors.hpp"
#include "methods/pathtrace.hpp"
#include "methods/vpl.hpp"
#include "methods/metrics.hpp"

using namespace radiosity;

namespace {

// A scene precomputed at about `budget` patches (exact S, compressed), with the receivers of `kind`.
struct Solved {
  Scene scene;
  std::unique_ptr<RayScene> rays;
  Precomputed d;
  FormFactors f;
};

Solved solve(Scene s, uint32_t budget, TransferKind kind) {
  Solved out;
  out.scene = std::move(s);
  out.rays = std::make_unique<RayScene>(out.scene);
  SimplifyOptions so;
  so.patch_budget = budget;
  out.d.patches = simplify(out.scene, so);
  out.f = form_factors(out.d.patches, *out.rays, {});
  out.d.transport = compress(transport(out.f, out.d.patches, {}), out.d.patches, {});
  out.d.emitter_irradiance = direct_from_emitters(out.f, out.d.patches);
  out.d.sky_visibility = out.f.sky;
  TransferOptions to;
  to.kind = kind;
  out.d.receivers = make_receivers(out.scene, out.d.patches, *out.rays, out.d.emitter_irradiance, out.d.sky_visibility, to);
  return out;
}

Camera look(glm::vec3 eye, glm::vec3 target, float fov_deg) {
  Camera c;
  c.eye = eye;
  c.target = target;
  c.up = {0, 1, 0};
  c.yfov = glm::radians(fov_deg);
  return c;
}

// The frame of the compressed method, on the CPU or in GL (osmesa), with the given lights.
std::vector<float> frame_image(const Solved& s, FrameSettings::Where where, const Camera& cam, int size, std::span<const Light> lights = {},
                               glm::vec3 sky = glm::vec3(0.0f), bool adaptive = true, int supersample = 2) {
  static auto ctx = gl::create_context(gl::Backend::kOsmesa);
  FrameSettings fs;
  fs.image = fs.direct = where;
  fs.sky = sky;
  fs.adaptive = adaptive;
  fs.supersample = supersample;
  FrameRenderer fr(s.scene, s.d, ctx.get(), *s.rays, fs);
  return fr.render(lights, cam, size, size, fr.compressed_cpu()).image.rgb;
}

double mean(const std::vector<float>& rgb) {
  double sum = 0.0;
  for (float v : rgb) sum += v;
  return sum / double(rgb.size());
}

}  // namespace

TEST_CASE("the dark room behind a 2 cm wall renders exactly black, with either transfer and either final image", "[transfer]") {
  // samples/TwoRooms.obj: each room's floor, ceiling and side walls are its own faces, meeting the
  // shared wall (x in [-0.01, 0.01]); the light is in room A (x < 0). Cells of about 0.2 hold both
  // sides of the wall and both rooms' coplanar floors.
  const Scene scene = load_scene(RADIOSITY_SAMPLES "/TwoRooms.obj");
  for (TransferKind kind : {TransferKind::kGather, TransferKind::kPatches}) {
    const Solved s = solve(scene, 800, kind);
    CAPTURE(transfer_kind_name(kind), s.d.patches.grid.cell, s.d.receivers.grid.cell);
    REQUIRE(s.d.patches.grid.cell > 0.02f);  // the wall is thinner than a cell
    for (FrameSettings::Where where : {FrameSettings::Where::kCpu, FrameSettings::Where::kGl}) {
      CAPTURE(where == FrameSettings::Where::kCpu ? "CPU" : "GL");
      // From room B towards the shared wall (the frame of every junction in view), and from room A.
      const std::vector<float> dark = frame_image(s, where, look({1.9f, 1.2f, 1.0f}, {0.0f, 1.0f, 1.0f}, 80.0f), 48);
      const std::vector<float> lit = frame_image(s, where, look({-1.9f, 1.2f, 1.0f}, {0.0f, 1.0f, 1.0f}, 80.0f), 48);
      CHECK(*std::max_element(dark.begin(), dark.end()) == 0.0f);
      CHECK(mean(lit) > 0.2);
    }
  }
}

TEST_CASE("with a door in the wall, the dark room's image is within 5% block error of the path tracer", "[transfer][pathtrace]") {
  // samples/TwoRooms-door.obj: room B lit only through a 0.4 x 1.6 door (reference: 1,024 paths a
  // pixel, about 1.5% block error of noise against a 4,096-path one).
  const Scene scene = load_scene(RADIOSITY_SAMPLES "/TwoRooms-door.obj");
  const Camera cam = look({1.9f, 1.2f, 1.6f}, {0.0f, 1.0f, 0.6f}, 70.0f);
  const int size = 48;
  const RayScene rays(scene);
  PathTraceOptions po;
  po.spp = 1024;
  po.seed = 7;
  const std::vector<float> ref = path_trace(scene, rays, {}, cam, size, size, po);
  for (TransferKind kind : {TransferKind::kGather, TransferKind::kPatches}) {
    const Solved s = solve(scene, 1500, kind);
    const std::vector<float> img = frame_image(s, FrameSettings::Where::kCpu, cam, size);
    const ImageError e = image_error(img, ref, size, size);
    CAPTURE(transfer_kind_name(kind), e.blocks, mean(img) / mean(ref));
    CHECK(e.blocks < 0.05);
    CHECK(mean(img) / mean(ref) == Approx(1.0).epsilon(0.05));
  }
}

TEST_CASE("points on either side of a wall inside one voxel take their own side's receiver", "[transfer]") {
  // The two rooms' floors, ceilings and side walls all meet the 2 cm wall at x = -0.01 and 0.01:
  // along every junction, points a millimetre either side of the wall share a voxel. Each takes a
  // receiver of its own side, and every receiver it blends lies on its side too.
  // Where a grid's cell face falls on the wall no voxel holds both sides: a speck of floor outside
  // the rooms moves the grids' origins until the wall lies inside voxels of both grids.
  const Scene rooms = load_scene(RADIOSITY_SAMPLES "/TwoRooms.obj");
  auto with_speck = [&](float x) {
    Scene s = rooms;
    add_quad(s, {x, 0, 0}, {x, 0, 0.01f}, {x + 0.01f, 0, 0.01f}, {x + 0.01f, 0, 0}, 0);
    return test::finished(s);
  };
  auto straddles = [](const VoxelGrid& g) { return g.cell_of({-0.011f, 0.0f, 1.0f}) == g.cell_of({0.011f, 0.0f, 1.0f}); };
  Scene scene;
  for (float x = 2.1f;; x += 0.03f) {
    REQUIRE(x < 3.0f);
    scene = with_speck(x);
    SimplifyOptions so;
    so.patch_budget = 800;
    const Patches p = simplify(scene, so);
    so.patch_budget = 0;
    so.cell = std::min(p.grid.cell / 2.0f, scene.bounds.diagonal() / TransferOptions{}.cells_per_diagonal);  // the receivers' cell
    if (straddles(p.grid) && straddles(simplify(scene, so).grid)) break;
  }
  for (TransferKind kind : {TransferKind::kGather, TransferKind::kPatches}) {
    const Solved s = solve(scene, 800, kind);
    const Receivers& r = s.d.receivers;
    int shared_voxel = 0, queries = 0;
    struct Face {
      glm::vec3 n;
      float level;  // the face's plane along its normal's axis
    };
    // Floors (y = 0, up), ceilings (y = 2, down), the z = 0 and z = 2 side walls.
    const Face faces[4] = {{{0, 1, 0}, 0.0f}, {{0, -1, 0}, 2.0f}, {{0, 0, 1}, 0.0f}, {{0, 0, -1}, 2.0f}};
    for (const Face& face : faces)
      for (int k = 1; k < 40; ++k) {
        const float along = 2.0f * float(k) / 40.0f;  // along the junction
        for (float side : {-1.0f, 1.0f}) {
          const float x = side * 0.011f;
          const glm::vec3 p = face.n.y != 0.0f ? glm::vec3(x, face.level, along) : glm::vec3(x, along, face.level);
          const uint32_t t = test::triangle_at(scene, p, face.n);
          REQUIRE(t != UINT32_MAX);
          const glm::vec3 q(-x, p.y, p.z);
          shared_voxel += r.grid.cell_of(p) == r.grid.cell_of(q);
          const uint32_t own = r.pieces.at(r.grid, t, p);
          const LookupWeights w = transfer_at(r, t, p, face.n);
          CAPTURE(transfer_kind_name(kind), p.x, p.y, p.z, own);
          REQUIRE(own != UINT32_MAX);
          CHECK(r.center[own].x * side > 0.0f);
          REQUIRE(w.count > 0);
          for (uint32_t j = 0; j < w.count; ++j) CHECK(r.center[w.receiver[j]].x * side > 0.0f);
          ++queries;
        }
      }
    CAPTURE(transfer_kind_name(kind), queries, shared_voxel);
    CHECK(shared_voxel > queries / 2);  // most of them: the test is about shared voxels
  }
}

TEST_CASE("a closed box lit on one wall reflects the same light in total through the transfer as from its receivers", "[transfer]") {
  // The 1 x 1 x 1 room (albedo 0.6) with a spot light on one wall: the light the pixels get from
  // the transfer, integrated over every surface (uniform points on the triangles), equals sum over
  // the patches of area x rho x (their irradiance less the lights' direct light, which the pixels
  // take themselves) within 1%, at coarse and fine patch counts, with either transfer.
  Scene scene;
  add_box(scene, {0, 0, 0}, {1, 1, 1}, test::add_material(scene, glm::vec3(0.6f)), /*inward=*/true);
  scene = test::finished(scene);
  Light spot;
  spot.type = Light::Type::kSpot;
  spot.position = {0.5f, 0.5f, 0.9f};
  spot.direction = {0, 0, -1};
  spot.outer_cone = glm::radians(30.0f);
  spot.intensity = glm::vec3(1.0f);
  for (uint32_t budget : {150u, 1500u})
    for (TransferKind kind : {TransferKind::kPatches, TransferKind::kGather}) {
      const Solved s = solve(scene, budget, kind);
      const Patches& p = s.d.patches;
      const Receivers& r = s.d.receivers;
      const std::span<const Light> lights(&spot, 1);
      std::vector<glm::vec3> x = direct_from_lights(p, *s.rays, lights), y(p.size());
      for (size_t i = 0; i < x.size(); ++i) x[i] += s.d.emitter_irradiance[i];
      multiply(s.d.transport, x, y);
      const std::vector<glm::vec3> direct_r =
          kind == TransferKind::kGather ? direct_at_samples(r.sample_point, r.sample_normal, r.samples, *s.rays, lights) : std::vector<glm::vec3>(r.size());
      const std::vector<glm::vec3> e = receiver_light(r, direct_r, y, glm::vec3(0.0f));
      double patches = 0.0;
      for (size_t i = 0; i < p.size(); ++i) patches += p.area[i] * 0.6 * (y[i].g + s.d.emitter_irradiance[i].g);
      Rng rng(5, 0);
      double transferred = 0.0;
      const int points = 200000;
      for (int k = 0; k < points; ++k) {
        const uint32_t t = uint32_t(rng.next() % scene.triangle_count());  // the triangles have equal areas
        const float r1 = std::sqrt(rng.uniform()), r2 = rng.uniform();
        const glm::vec3 q = (1.0f - r1) * scene.vertex(t, 0) + r1 * (1.0f - r2) * scene.vertex(t, 1) + r1 * r2 * scene.vertex(t, 2);
        const LookupWeights w = transfer_at(r, t, q, scene.cross(t));
        for (uint32_t j = 0; j < w.count; ++j) transferred += w.weight[j] * e[w.receiver[j]].g;
      }
      transferred *= 0.6 * scene.total_area() / points;
      CAPTURE(budget, transfer_kind_name(kind), patches, transferred);
      CHECK(transferred == Approx(patches).epsilon(0.01));
    }
}

TEST_CASE("where the camera sees no surface, every method shows the sky radiance, and a lone floor rho times it", "[transfer][sky]") {
  // A 4 x 4 floor seen from above its edge, looking at the horizon: the upper half of the image is
  // sky. Every method's pixels there are the sky's radiance exactly, the floor's lit by it.
  Scene scene;
  add_quad(scene, {-2, 0, -2}, {-2, 0, 2}, {2, 0, 2}, {2, 0, -2}, test::add_material(scene, glm::vec3(0.5f)));
  scene = test::finished(scene);
  const glm::vec3 sky(0.3f, 0.5f, 0.9f);
  const Camera cam = look({0.0f, 0.5f, 1.9f}, {0.0f, 0.5f, -10.0f}, 40.0f);
  const int size = 16;
  auto top_rows_are_sky = [&](const std::vector<float>& img, const char* method) {
    CAPTURE(method);
    for (int y = 0; y < size / 2 - 1; ++y)
      for (int x = 0; x < size; ++x)
        for (int c = 0; c < 3; ++c) REQUIRE(img[(size_t(y) * size + x) * 3 + c] == sky[c]);
    // The floor in view is lit by the sky alone and sees all of it (nothing above a lone plane):
    // irradiance pi L_sky, radiance rho L_sky exactly. Every gather ray and form-factor ray escapes
    // (sky visibility 1 exactly) and every path's bounce ray leaves the scene (weight rho exactly), so
    // the only error is float rounding: 1e-3 is the bound. The bottom three rows look 12.5 degrees
    // or more down, onto the floor (z > -0.4, |x| < 0.9).
    for (int y = size - 3; y < size; ++y)
      for (int x = 0; x < size; ++x)
        for (int c = 0; c < 3; ++c) {
          CAPTURE(y, x, c);
          REQUIRE(img[(size_t(y) * size + x) * 3 + c] == Approx(0.5f * sky[c]).epsilon(1e-3));
        }
  };
  for (TransferKind kind : {TransferKind::kGather, TransferKind::kPatches}) {
    CAPTURE(transfer_kind_name(kind));
    const Solved s = solve(scene, 64, kind);
    top_rows_are_sky(frame_image(s, FrameSettings::Where::kCpu, cam, size, {}, sky), "radiosity, CPU image");
    top_rows_are_sky(frame_image(s, FrameSettings::Where::kGl, cam, size, {}, sky), "radiosity, GL image");
  }
  const Solved s = solve(scene, 64, TransferKind::kGather);
  PathTraceOptions po;
  po.spp = 16;
  po.sky = sky;
  top_rows_are_sky(path_trace(scene, *s.rays, {}, cam, size, size, po), "path tracer");
  VplOptions vo;
  vo.sky = sky;
  vo.paths = 16;
  // VPL and LPV have no sky light: only the image's background is checked for them.
  const std::vector<float> vpl = render_vpl(scene, *s.rays, trace_vpls(scene, *s.rays, {}, vo), cam, size, size, vo);
  for (int x = 0; x < size; ++x) CHECK(vpl[size_t(x) * 3 + 2] == sky.b);
  auto ctx = gl::create_context(gl::Backend::kOsmesa);
  gl::Runtime lpv(*ctx, scene, Precomputed{});
  lpv.lpv_configure(gl::LpvOptions{});
  const std::vector<float> lpv_img = lpv.render(cam, size, size, {}, sky).rgb;
  for (int x = 0; x < size; ++x) CHECK(lpv_img[size_t(x) * 3 + 2] == sky.b);
}

TEST_CASE("the CPU final image equals the GL final pass's", "[transfer][gl]") {
  // The Cornell box: the same receivers and the same formulas (gl/shading.glsl). At the GL pass's
  // samples (every pixel 2 x 2), with the area light alone (the transfer), within 1e-3 (float
  // rounding, and which triangle the rasteriser and the rays take on a shared edge); with a
  // point light under the ceiling too (shadow rays against 4-tap PCF shadow maps) and with the CPU's
  // adaptive sampling (one sample inside a surface, 2 x 2 at edges, 4 x 4 at the emitter's edges)
  // against GL's 4 x 4 everywhere, within 2.5% over 8 x 8 blocks and 1% in the mean.
  const Solved s = solve(load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj"), 600, TransferKind::kGather);
  const Camera cam = look({0, 1, 6.8f}, {0, 1, 0}, 19.5f);
  Light lamp;
  lamp.position = {0.2f, 1.6f, 0.3f};
  lamp.intensity = glm::vec3(0.6f);
  const int size = 96;
  {
    const std::vector<float> cpu = frame_image(s, FrameSettings::Where::kCpu, cam, size, {}, glm::vec3(0.0f), /*adaptive=*/false);
    const std::vector<float> gl = frame_image(s, FrameSettings::Where::kGl, cam, size);
    const ImageError e = image_error(cpu, gl, size, size);
    CAPTURE(e.blocks, e.full);
    CHECK(e.full < 1e-3);
  }
  const std::vector<float> cpu = frame_image(s, FrameSettings::Where::kCpu, cam, size, std::span<const Light>(&lamp, 1));
  const std::vector<float> gl =
      frame_image(s, FrameSettings::Where::kGl, cam, size, std::span<const Light>(&lamp, 1), glm::vec3(0.0f), true, /*supersample=*/4);
  const ImageError e = image_error(cpu, gl, size, size);
  CAPTURE(e.blocks, e.full, mean(cpu) / mean(gl));
  CHECK(e.blocks < 0.025);
  CHECK(mean(cpu) / mean(gl) == Approx(1.0).epsilon(0.01));
}

TEST_CASE("a sliver of light narrower than a pixel gets its width's share of the image, wherever it falls", "[transfer]") {
  // A white wall (z = 0) seen through a vertical gap 0.6 pixels wide between two black plates at
  // different depths (z = 0.5 and 0.55, so that their edges are edges to the first pass), lit by a
  // point light at the eye, which lights exactly what the camera sees. The wall's light in a row is
  // the integral of its radiance over the gap's image, here from 4,096 rays across the row. A
  // regular 2 x 2 grid gets 0, 1/2 or 1 of a pixel's width from each of its columns (up to 40% of
  // the sliver off); the refinement's nine points take nine columns, so within 1/9 of a pixel
  // (18% of 0.6), and close to exact over sub-pixel positions. Eight positions across a pixel.
  const int w = 32, h = 16;
  const Camera cam = look({0, 0, 5}, {0, 0, 0}, 20.0f);
  const PixelRays pr(cam.eye, cam.target, cam.up, cam.yfov, float(w) / float(h), w, h);
  Light headlight;
  headlight.position = cam.eye;
  headlight.intensity = glm::vec3(25.0f);
  const float pixel_at_plates = 2.0f * 4.5f * std::tan(0.5f * cam.yfov) / float(h);  // a pixel's width at depth 4.5
  const int row = h / 2;
  double worst = 0.0, sum_ratio = 0.0;
  for (int phase = 0; phase < 8; ++phase) {
    Scene s;
    const uint32_t white = test::add_material(s, glm::vec3(0.8f)), black = test::add_material(s, glm::vec3(0.0f), glm::vec3(0.0f), "black");
    const float left = (float(phase) / 8.0f - 0.3f) * pixel_at_plates, right = left + 0.6f * pixel_at_plates;
    add_quad(s, {-2, -2, 0}, {2, -2, 0}, {2, 2, 0}, {-2, 2, 0}, white);
    add_quad(s, {-2, -2, 0.5f}, {left, -2, 0.5f}, {left, 2, 0.5f}, {-2, 2, 0.5f}, black);
    // The right plate, nearer the eye: its edge sits where the left one's would appear from there.
    const float r = right * 4.45f / 4.5f;
    add_quad(s, {r, -2, 0.55f}, {2, -2, 0.55f}, {2, 2, 0.55f}, {r, 2, 0.55f}, black);
    s = test::finished(std::move(s));
    const RayScene rays(s);
    const FinalImage image(s, rays);
    const std::vector<float> rgb = image.render(nullptr, {}, std::span<const Light>(&headlight, 1), cam, w, h, ImageOptions{});
    double rendered = 0.0;
    for (int x = 0; x < w; ++x) rendered += rgb[(size_t(row) * w + x) * 3];
    // The exact row: the wall's radiance 0.8 / pi x I cos / d^2 along the row's centre line.
    constexpr int kRays = 4096;
    std::vector<Ray> line(kRays);
    for (int k = 0; k < kRays; ++k) line[k] = Ray{cam.eye, pr.dir(float(w) * (float(k) + 0.5f) / float(kRays), float(row) + 0.5f), 0.0f, 1e30f};
    std::vector<Hit> hits(kRays);
    rays.intersect(line, hits, true);
    double exact = 0.0;
    for (int k = 0; k < kRays; ++k) {
      if (hits[k].triangle == UINT32_MAX || s.triangle_material[hits[k].triangle] != white) continue;
      const glm::vec3 p = line[k].origin + hits[k].t * line[k].dir, to = cam.eye - p;
      exact += 0.8 / M_PI * 25.0 * double(glm::normalize(to).z) / double(glm::dot(to, to));
    }
    exact *= double(w) / kRays;
    REQUIRE(exact > 0.0);
    CAPTURE(phase, rendered, exact);
    worst = std::max(worst, std::abs(rendered / exact - 1.0));
    sum_ratio += rendered / exact;
  }
  CAPTURE(worst, sum_ratio / 8.0);
  CHECK(worst < 0.19);
  CHECK(sum_ratio / 8.0 == Approx(1.0).epsilon(0.04));
}

namespace {

// A floor (y = 0, albedo 0.5) in front of a black wall 1 high and 60 long standing on it at z = 0,
// facing the floor: under a uniform sky a floor point at distance d from the wall sees the sky
// but for the wall, whose view factor from it is (1 - d / sqrt(d^2 + 1)) / 2 (an infinitely long
// strip seen from a planar element, Howell's catalogue: (sin a2 - sin a1) / 2 over the strip's
// angles from the normal); the part of the wall beyond 30 of length adds under H^2 d / (3 pi 30^3)
// < 1e-5 for d <= 2. So the floor's irradiance is pi L (1 + d / sqrt(d^2 + 1)) / 2: 0.52 pi L at the
// wall's foot, 0.95 pi L two heights away.
Scene floor_before_wall() {
  Scene s;
  const uint32_t floor = test::add_material(s, glm::vec3(0.5f)), wall = test::add_material(s, glm::vec3(0.0f), glm::vec3(0.0f), "black");
  add_quad(s, {-30, 0, 0}, {-30, 0, 10}, {30, 0, 10}, {30, 0, 0}, floor);
  add_quad(s, {-30, 0, 0}, {30, 0, 0}, {30, 1, 0}, {-30, 1, 0}, wall);
  return test::finished(std::move(s));
}

double sky_share_before_wall(double d) { return 0.5 * (1.0 + d / std::sqrt(d * d + 1.0)); }

// A directional light of irradiance 2 at normal incidence, from (0, 0.5, 1) / sqrt(1.25): it lights
// floor_before_wall's floor and the wall's front, and nothing shadows either.
Light sun_on_the_wall() {
  Light sun;
  sun.type = Light::Type::kDirectional;
  sun.direction = glm::normalize(glm::vec3(0.0f, -0.5f, -1.0f));
  sun.intensity = glm::vec3(2.0f);
  return sun;
}

}  // namespace

TEST_CASE("the first bounce gathered at a point follows the point: a floor before a wall gets its own sky share", "[transfer][gather]") {
  // gather_at with every receiver's radiosity 0 (the wall black; the floor cannot see itself):
  // E = pi L x the point's sky share, at four distances from the wall's foot. 64 x 64 strata: each
  // stratum the wall's top edge crosses can be counted wrong by its whole share 1 / s^2, and the
  // edge, a curve of length at most pi in the concentric map's square of side 2, crosses at most
  // pi s / 2 + 1 columns and as many rows: the bound is (pi s + 2) / s^2 of pi L.
  const Scene scene = floor_before_wall();
  const RayScene rays(scene);
  const Patches p = simplify(scene, {});
  const Receivers r = test::patch_receivers(scene, p, rays);
  const std::vector<glm::vec3> zero(r.size(), glm::vec3(0.0f));
  const glm::vec3 sky(1.0f, 0.5f, 0.25f);
  const std::vector<glm::vec3> points = {{0, 0, 0.05f}, {0, 0, 0.25f}, {0, 0, 1.0f}, {2.0f, 0, 2.0f}}, normals(points.size(), {0, 1, 0});
  const uint32_t s = 64;
  GatherOptions go;
  go.count = s * s, go.sky = sky;
  const std::vector<glm::vec3> e = gather_at(r, zero, rays, points, normals, go).irradiance;
  const double bound = (M_PI * s + 2.0) / double(s * s);
  for (size_t k = 0; k < points.size(); ++k)
    for (int c = 0; c < 3; ++c) {
      const double share = double(e[k][c]) / (M_PI * sky[c]), expected = sky_share_before_wall(points[k].z);
      CAPTURE(points[k].z, c, share, expected, bound);
      CHECK(std::abs(share - expected) <= bound);
    }
  // And the receivers' radiosity comes back in full at a point that sees only them: 1e-3 in front
  // of the wall, facing it, every ray meets the wall's front but those within 1 / 500 of grazing
  // (about 1e-5 of the cosine-weighted ones); the wall's receivers at radiosity 2.
  std::vector<glm::vec3> lit(r.size(), glm::vec3(0.0f));
  for (size_t j = 0; j < r.size(); ++j)
    if (r.normal[j].z > 0.5f) lit[j] = glm::vec3(2.0f);
  const std::vector<glm::vec3> point = {{0, 0.5f, 1e-3f}}, facing = {{0, 0, -1}};
  go.sky = glm::vec3(0.0f);
  const glm::vec3 back = gather_at(r, lit, rays, point, facing, go).irradiance[0];
  CAPTURE(back.r);
  CHECK(back.r == Approx(2.0f).epsilon(1e-3));
}

TEST_CASE("the gather's rays take the lights' direct light at the points they hit, a shadow ray each", "[transfer][gather]") {
  // The wall (its receivers' albedo rho, here 0 in the scene, so set on the receivers) lit by a
  // directional light of irradiance I at normal incidence from (0, 0.5, 1) / sqrt(1.25): its front
  // gets I / sqrt(1.25) wherever nothing shadows it (nothing does: the light comes from above the
  // floor, in front). A point 1e-3 in front of the wall, facing it, sees the wall alone (all but
  // about 1e-5 of the cosine-weighted rays): E = rho I / sqrt(1.25), with the receivers' own
  // radiosity 0 (without the lights the gather gives exactly that 0).
  Scene scene = floor_before_wall();
  const RayScene rays(scene);
  const Patches p = simplify(scene, {});
  Receivers r = test::patch_receivers(scene, p, rays);
  for (glm::vec3& a : r.albedo) a = glm::vec3(0.5f);
  const std::vector<glm::vec3> zero(r.size(), glm::vec3(0.0f));
  const Light sun = sun_on_the_wall();
  const PreparedLight prepared = prepare_light(sun);
  const std::vector<glm::vec3> point = {{0, 0.5f, 1e-3f}}, facing = {{0, 0, -1}};
  GatherOptions go;
  go.count = 64 * 64, go.scene = &scene, go.lights = std::span<const PreparedLight>(&prepared, 1);
  const glm::vec3 e = gather_at(r, zero, rays, point, facing, go).irradiance[0];
  const float expected = 0.5f * 2.0f / std::sqrt(1.25f);
  CAPTURE(e.r, expected);
  CHECK(e.r == Approx(expected).epsilon(1e-3));
  go.lights = {};
  CHECK(gather_at(r, zero, rays, point, facing, go).irradiance[0].r == 0.0f);  // without the lights: the receivers' 0
}

TEST_CASE("direct_at_samples marks which of an element's sample points see each light: all, none, some, or none facing it", "[transfer][gather]") {
  // A floor 2 x 2 under an occluder over its half x < 0, a directional light straight down: a
  // receiver whose sample points all lie at x > 0 sees it (kLightSeen), all at x < 0 does not
  // (kLightHidden), one across x = 0 has both bits; a light from below faces none of them (0).
  Scene scene;
  const uint32_t white = test::add_material(scene, glm::vec3(0.5f));
  add_quad(scene, {-1, 0, -1}, {-1, 0, 1}, {1, 0, 1}, {1, 0, -1}, white);
  add_quad(scene, {-1, 1, -1}, {0, 1, -1}, {0, 1, 1}, {-1, 1, 1}, white);  // facing down
  scene = test::finished(std::move(scene));
  const RayScene rays(scene);
  const Receivers r = test::patch_receivers(scene, simplify(scene, {}), rays);
  Light down, up;
  down.type = up.type = Light::Type::kDirectional;
  down.direction = {0, -1, 0}, up.direction = {0, 1, 0};
  down.intensity = up.intensity = glm::vec3(1.0f);
  const std::vector<Light> lights = {down, up};
  std::vector<uint8_t> seen;
  direct_at_samples(r.sample_point, r.sample_normal, r.samples, rays, lights, &seen);
  REQUIRE(seen.size() == r.size() * 2);
  size_t counted[4] = {};
  for (size_t e = 0; e < r.size(); ++e) {
    if (r.normal[e].y < 0.5f) continue;  // the floor's receivers (the occluder's face down, away from `down`)
    bool left = false, right = false;
    for (uint32_t q = 0; q < r.samples; ++q) (r.sample_point[e * r.samples + q].x < 0.0f ? left : right) = true;
    const uint8_t expected = uint8_t((right ? kLightSeen : 0) | (left ? kLightHidden : 0));
    CAPTURE(e, int(seen[2 * e]), int(expected));
    CHECK(seen[2 * e] == expected);
    CHECK(seen[2 * e + 1] == 0);  // the light from below faces none of its points
    ++counted[expected];
  }
  CHECK(counted[kLightSeen] > 0);
  CHECK(counted[kLightHidden] > 0);
  CHECK(counted[kLightSeen | kLightHidden] > 0);
}

TEST_CASE("beyond lights_near a gather hit takes the light as its receiver's sample points see it, and casts a shadow ray where they differ", "[transfer][gather]") {
  // The wall and floor of the test above under the same sun, which every sample point sees, from a
  // point 3 m before the wall facing it: its hits are all farther than one receiver cell. With the
  // sample points' own marks the far hits take the sun unshadowed, as the shadow rays find it (to
  // the sums' order); marked hidden they take none; marked both (they differ) they cast the rays
  // of lights_near = infinity, bit for bit; and within lights_near the marks are not read.
  Scene scene = floor_before_wall();
  const RayScene rays(scene);
  Receivers r = test::patch_receivers(scene, simplify(scene, {}), rays);
  for (glm::vec3& a : r.albedo) a = glm::vec3(0.5f);
  const std::vector<glm::vec3> zero(r.size(), glm::vec3(0.0f));
  const Light sun = sun_on_the_wall();
  const PreparedLight prepared = prepare_light(sun);
  std::vector<uint8_t> seen;
  direct_at_samples(r.sample_point, r.sample_normal, r.samples, rays, std::vector<Light>{sun}, &seen);
  CHECK(std::all_of(seen.begin(), seen.end(), [](uint8_t s) { return s == kLightSeen; }));
  REQUIRE(3.0f > r.grid.cell);
  const std::vector<glm::vec3> point = {{0, 0.5f, 3.0f}}, facing = {{0, 0, -1}};
  GatherOptions go;
  go.count = 32 * 32, go.scene = &scene, go.lights = std::span<const PreparedLight>(&prepared, 1);
  const glm::vec3 exact = gather_at(r, zero, rays, point, facing, go).irradiance[0];
  REQUIRE(exact.r > 0.1f);
  go.lights_near = 0.0f, go.light_state = seen;
  const glm::vec3 marked = gather_at(r, zero, rays, point, facing, go).irradiance[0];
  CAPTURE(exact.r, marked.r);
  CHECK(marked.r == Approx(exact.r).epsilon(1e-5));
  const std::vector<uint8_t> hidden(seen.size(), kLightHidden), differ(seen.size(), kLightSeen | kLightHidden);
  go.light_state = hidden;
  CHECK(gather_at(r, zero, rays, point, facing, go).irradiance[0] == glm::vec3(0.0f));
  go.light_state = differ;
  CHECK(gather_at(r, zero, rays, point, facing, go).irradiance[0] == exact);
  go.light_state = hidden, go.lights_near = 1e6f;
  CHECK(gather_at(r, zero, rays, point, facing, go).irradiance[0] == exact);
  // Near hits and far ones at the same point (the wall's foot is 3.04 m away, the floor's hits
  // from 0.5 m on): marked as differing, every hit casts its ray, in the rays' order, bit for bit;
  // marked hidden, the near hits keep their light and the far ones lose theirs.
  go.lights_near = 3.2f / r.grid.cell;
  go.light_state = differ;
  CHECK(gather_at(r, zero, rays, point, facing, go).irradiance[0] == exact);
  go.light_state = hidden;
  const glm::vec3 part = gather_at(r, zero, rays, point, facing, go).irradiance[0];
  CAPTURE(part.r);
  CHECK(part.r > 0.05f * exact.r);
  CHECK(part.r < 0.95f * exact.r);
  // Two lights, the marks per receiver and light (at receiver x 2 + light): the second light, from
  // behind the wall, marked hidden everywhere and the first seen, the far hits take the first alone.
  Light behind = sun;
  behind.direction = glm::normalize(glm::vec3(0.3f, -0.5f, 1.0f));
  const std::vector<PreparedLight> both = {prepared, prepare_light(behind)};
  std::vector<uint8_t> marks(r.size() * 2);
  for (size_t j = 0; j < r.size(); ++j) marks[2 * j] = kLightSeen, marks[2 * j + 1] = kLightHidden;
  go.lights = both, go.light_state = marks, go.lights_near = 0.0f;
  const glm::vec3 first_alone = gather_at(r, zero, rays, point, facing, go).irradiance[0];
  CAPTURE(first_alone.r);
  CHECK(first_alone.r == Approx(exact.r).epsilon(1e-5));
}

TEST_CASE("the gather's emitters' light at a point is the rectangle's analytic form factor, next to it and far", "[transfer][gather]") {
  // A rectangle a x b of radiance L facing down at height h over a floor; at the floor point under
  // its corner E = pi L F, F = (1 / 2 pi) (A / sqrt(1 + A^2) atan(B / sqrt(1 + A^2)) + B / sqrt(1 + B^2)
  // atan(A / sqrt(1 + B^2))) for A = a / h, B = b / h (the differential element parallel to a
  // rectangle at its corner: Howell's catalogue, factor B-3). At h = 1 the next-event samples carry
  // most of it; at h = 0.02 (A = B = 50) their 1 / d^2 has no bound near the corner and the gather
  // rays, weighted against them, carry it. 64 x 64 rays and 256 samples: within 2%. Without the
  // emitters the rays bring the receivers' radiosity only (0 here).
  for (const float h : {1.0f, 0.02f}) {
    Scene scene;
    const uint32_t floor = test::add_material(scene, glm::vec3(0.5f));
    const uint32_t lamp = test::add_material(scene, glm::vec3(0.0f), glm::vec3(3.0f, 2.0f, 1.0f), "lamp");
    add_quad(scene, {-5, 0, -5}, {-5, 0, 5}, {5, 0, 5}, {5, 0, -5}, floor);
    add_quad(scene, {0, h, 0}, {1, h, 0}, {1, h, 1}, {0, h, 1}, lamp);
    scene = test::finished(std::move(scene));
    const RayScene rays(scene);
    const Patches p = simplify(scene, {});
    const Receivers r = test::patch_receivers(scene, p, rays);
    const std::vector<glm::vec3> zero(r.size(), glm::vec3(0.0f));
    const Emitters emitters = find_emitters(scene);
    GatherOptions go;
    go.count = 64 * 64, go.scene = &scene, go.emitters = &emitters, go.emitter_rays = 256;
    const std::vector<glm::vec3> point = {{0, 0, 0}}, up = {{0, 1, 0}};
    const glm::vec3 e = gather_at(r, zero, rays, point, up, go).irradiance[0];
    const double a = 1.0 / h, ra = std::sqrt(1.0 + a * a);
    const double f = (2.0 * a / ra * std::atan(a / ra)) / (2.0 * M_PI);
    for (int c = 0; c < 3; ++c) {
      const double expected = M_PI * scene.materials[lamp].emission[c] * f;
      CAPTURE(h, c, e[c], expected);
      CHECK(double(e[c]) == Approx(expected).epsilon(0.02));
    }
    go.emitters = nullptr;
    CHECK(gather_at(r, zero, rays, point, up, go).irradiance[0].r == 0.0f);
  }
}

TEST_CASE("with the per-pixel gather, the CPU image shows each pixel's own sky share, not its receiver's mean", "[transfer][gather]") {
  // The floor before the wall seen from 0.6 up, looking at the wall's foot, sky L: a floor pixel's
  // radiance is rho / pi x pi L x its point's sky share (the wall reflects nothing, the floor sees
  // no floor), 0.52 to 0.75 of rho L over the floor in view, varying most within a receiver's cell
  // (about 1) of the wall. With 4096 rays a pixel (s = 64) from every pixel, the bound of the test
  // above, (pi s + 2) / s^2 = 5% of rho L, per pixel; through the lookup alone a pixel gets its
  // receivers' mean (CAPTUREd beside it).
  const Scene scene = floor_before_wall();
  const Solved s = solve(scene, 200, TransferKind::kGather);
  const glm::vec3 sky(1.0f);
  const Camera cam = look({0, 0.6f, 0.9f}, {0, 0, 0.15f}, 50.0f);
  const int size = 16;
  auto render = [&](uint32_t gather) {  // the frame's CPU image, one sample a pixel
    FrameSettings fs;
    fs.image = fs.direct = FrameSettings::Where::kCpu;
    fs.sky = sky;
    fs.supersample = 1;
    fs.pixel_gather = gather;
    fs.pixel_gather_spacing = 1;
    FrameRenderer fr(s.scene, s.d, nullptr, *s.rays, fs);
    return fr.render({}, cam, size, size, fr.compressed_cpu()).image.rgb;
  };
  const std::vector<float> gathered = render(4096), looked_up = render(0);
  const PixelRays pr(cam.eye, cam.target, cam.up, cam.yfov, 1.0f, size, size);
  std::vector<Ray> centre;
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) centre.push_back(Ray{cam.eye, pr.dir(float(x) + 0.5f, float(y) + 0.5f), 0.0f, 1e30f});
  std::vector<Hit> hits(centre.size());
  s.rays->intersect(centre, hits);
  const double bound = (M_PI * 64 + 2.0) / (64.0 * 64.0);
  int floor_pixels = 0;
  double worst_lookup = 0.0;
  for (size_t k = 0; k < centre.size(); ++k) {
    const glm::vec3 q = centre[k].origin + hits[k].t * centre[k].dir;
    if (hits[k].triangle == UINT32_MAX || std::abs(q.y) > 1e-4f) continue;  // the floor's pixels
    ++floor_pixels;
    const double expected = sky_share_before_wall(q.z), got = gathered[k * 3] / 0.5, lookup = looked_up[k * 3] / 0.5;
    worst_lookup = std::max(worst_lookup, std::abs(lookup - expected));
    CAPTURE(k, q.z, got, expected, lookup, bound);
    CHECK(std::abs(got - expected) <= bound);
  }
  CAPTURE(worst_lookup);
  CHECK(floor_pixels > size * size / 4);
}

namespace {

// The relit-frame tests' frames: on the CPU under a sky, the view kept up to cache_bytes, the
// per-pixel gather of `gather` rays from every second pixel (its lights at the hits; 0: the lookup).
FrameSettings relit_settings(size_t cache_bytes, uint32_t gather) {
  FrameSettings fs;
  fs.image = fs.direct = FrameSettings::Where::kCpu;
  fs.sky = glm::vec3(0.2f);
  fs.pixel_gather = gather, fs.pixel_gather_spacing = 2, fs.pixel_gather_lights = gather > 0;
  fs.pixel_gather_lights_near = kGatherLightsNear;  // the command line's: far hits marked in the kept paths
  fs.view_cache_bytes = cache_bytes;
  return fs;
}

// A point light in the Cornell box, at x along its width.
std::vector<Light> point_light_at(float x) {
  Light l;
  l.type = Light::Type::kPoint;
  l.position = glm::vec3(x, 1.2f, 0.3f);
  l.intensity = glm::vec3(2.0f);
  return {l};
}

struct RelitStep {
  Camera camera;
  std::vector<Light> lights;
  size_t reused;  // frames of this view that took what it keeps, after this one
};

// The Cornell box from the front, and from 2 mm to the side.
std::pair<Camera, Camera> two_views_2mm_apart() { return {look({0, 1, 3.5f}, {0, 1, 0}, 50.0f), look({0.002f, 1, 3.5f}, {0, 1, 0}, 50.0f)}; }

// The step's frame from `kept`, and the same frame from a renderer that keeps nothing.
std::pair<std::vector<float>, std::vector<float>> relit_and_afresh(FrameRenderer& kept, const Solved& s, const FrameSettings& none,
                                                                   const RelitStep& step, int size) {
  std::vector<float> relit = kept.render(step.lights, step.camera, size, size, kept.compressed_cpu()).image.rgb;
  FrameRenderer fresh(s.scene, s.d, nullptr, *s.rays, none);
  CHECK(fresh.view_cache().bytes() == 0);
  return {std::move(relit), fresh.render(step.lights, step.camera, size, size, fresh.compressed_cpu()).image.rgb};
}

}  // namespace

TEST_CASE("a relit frame from the kept gather paths is the image traced afresh under its own lights, exactly", "[transfer][gather]") {
  // The Cornell box's lamp (the gather sites' next-event light, kept), a sky (the rays that leave
  // through the open front, kept) and a point light that moves, goes and comes back between frames
  // (tested at the kept hits each frame). A renderer that keeps the paths must give, frame after
  // frame, the image of one that traces them anew, and take the kept paths for every frame of the
  // view; a camera moved by 2 mm (its sites as many) must not take the old view's paths.
  const Solved s = solve(load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj"), 300, TransferKind::kGather);
  auto settings = [](size_t cache_bytes) { return relit_settings(cache_bytes, 64); };
  const int size = 24;
  const auto [a, b] = two_views_2mm_apart();
  // Paths kept without points (no light) serve a frame without lights; a light then needs them.
  const std::vector<RelitStep> steps = {{a, point_light_at(-0.5f), 0}, {a, {}, 1}, {a, point_light_at(0.0f), 2}, {b, {}, 0},
                                   {b, {}, 1}, {b, point_light_at(0.2f), 0}, {b, point_light_at(-0.2f), 1}, {b, {}, 2}};
  FrameRenderer kept(s.scene, s.d, nullptr, *s.rays, settings(size_t(1) << 30));
  for (size_t k = 0; k < steps.size(); ++k) {
    const RelitStep& step = steps[k];
    CAPTURE(k);
    const auto [relit, traced] = relit_and_afresh(kept, s, settings(0), step, size);
    CHECK(relit == traced);
    CHECK(kept.view_cache().bytes() > 0);
    CHECK(kept.view_cache().own.size() > 0);  // some sites take their own rays: those are kept too
    CHECK(kept.view_cache().reused == step.reused);
    CHECK(kept.view_cache().surface_bytes() > 0);
  }
  // Over its byte limit nothing is kept, frame after frame, and the image is the same.
  FrameRenderer small(s.scene, s.d, nullptr, *s.rays, settings(1000)), fresh(s.scene, s.d, nullptr, *s.rays, settings(0));
  const std::vector<float> traced = fresh.render(point_light_at(0.0f), a, size, size, fresh.compressed_cpu()).image.rgb;
  for (int frame = 0; frame < 2; ++frame) {
    CHECK(small.render(point_light_at(0.0f), a, size, size, small.compressed_cpu()).image.rgb == traced);
    CHECK(small.view_cache().bytes() == 0);
  }
}

TEST_CASE("a relit frame from the kept surface samples is the image shaded afresh under its own lights, exactly", "[transfer]") {
  // The receivers' lookup alone (no per-pixel gather): a point light that moves, goes and comes
  // back, shadows whose edges the refinement shades anew each frame. A renderer that keeps the
  // view's surface must give the image of one that shades it anew, and take the kept surface for
  // every frame of the view after its first; a camera moved by 2 mm must not.
  const Solved s = solve(load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj"), 300, TransferKind::kGather);
  auto settings = [](size_t cache_bytes) { return relit_settings(cache_bytes, 0); };
  const int size = 32;
  const auto [a, b] = two_views_2mm_apart();
  const std::vector<RelitStep> steps = {{a, point_light_at(-0.5f), 0}, {a, {}, 1}, {a, point_light_at(0.3f), 2}, {b, point_light_at(0.3f), 0}, {b, point_light_at(-0.2f), 1}};
  FrameRenderer kept(s.scene, s.d, nullptr, *s.rays, settings(size_t(1) << 30));
  std::vector<float> first;
  for (size_t k = 0; k < steps.size(); ++k) {
    const RelitStep& step = steps[k];
    CAPTURE(k);
    const auto [relit, shaded] = relit_and_afresh(kept, s, settings(0), step, size);
    CHECK(relit == shaded);
    CHECK(kept.view_cache().surface_bytes() > 0);
    CHECK(kept.view_cache().bytes() == kept.view_cache().surface_bytes());  // no gather: no paths
    CHECK(kept.view_cache().surface_reused == step.reused);
    if (k == 0) first = relit;
    if (k == 2) CHECK(relit != first);  // the light moved: another image from the same surface
  }
  // Another image size from the same camera is another view.
  const auto [resized, resized_afresh] = relit_and_afresh(kept, s, settings(0), {b, point_light_at(-0.2f), 0}, size + 8);
  CHECK(resized == resized_afresh);
  CHECK(kept.view_cache().surface_reused == 0);
  // A surface of exactly the byte limit is kept; one byte over it nothing is, frame after frame,
  // and the image is the same.
  FrameRenderer big(s.scene, s.d, nullptr, *s.rays, settings(size_t(1) << 30)), fresh(s.scene, s.d, nullptr, *s.rays, settings(0));
  const std::vector<float> shaded = fresh.render(point_light_at(0.0f), a, size, size, fresh.compressed_cpu()).image.rgb;
  CHECK(big.render(point_light_at(0.0f), a, size, size, big.compressed_cpu()).image.rgb == shaded);
  const size_t need = big.view_cache().surface_bytes();
  FrameRenderer exact(s.scene, s.d, nullptr, *s.rays, settings(need)), small(s.scene, s.d, nullptr, *s.rays, settings(need - 1));
  for (int frame = 0; frame < 2; ++frame) {
    CHECK(exact.render(point_light_at(0.0f), a, size, size, exact.compressed_cpu()).image.rgb == shaded);
    CHECK(exact.view_cache().surface_bytes() == need);
    CHECK(small.render(point_light_at(0.0f), a, size, size, small.compressed_cpu()).image.rgb == shaded);
    CHECK(small.view_cache().bytes() == 0);
  }
}

TEST_CASE("the automatic ray counts follow what each carries: 256 gather rays for one bounce, 1,024 for rows reused, 1,024 form-factor rays behind a gather", "[transfer]") {
  // The receivers' rows: one bounce takes a row's noise once; several take it squared (the bias
  // RESULTS.md "The receivers' gather rays" measured), so they get the reused rows' count.
  TransferOptions to;
  CHECK(to.bounces == 1);
  CHECK(gather_rays(to) == kGatherRays);
  to.bounces = 3;
  CHECK(gather_rays(to) == kGatherRaysReused);
  to.rays = 100;
  CHECK(gather_rays(to) == 100);  // asked for: kept
  // S behind a gather carries only the bounces after the receivers': a fixed count; the patch
  // transfer's S carries all of the indirect light: max(1024, 4 n) (form_factor_strata).
  PrecomputeSettings ps;
  CHECK(form_factor_options(ps).rays_per_patch == kGatherFormFactorRays);
  ps.tr.kind = TransferKind::kPatches;
  CHECK(form_factor_options(ps).rays_per_patch == 0);
  CHECK(form_factor_strata(5000, form_factor_options(ps)) == 142);  // ceil(sqrt(20000))
  ps.tr.kind = TransferKind::kGather;
  ps.fo.patch_transfer_too = true;  // a caller building the patch transfer from the same S
  CHECK(form_factor_options(ps).rays_per_patch == 0);
  ps.fo.rays_per_patch = 77;
  CHECK(form_factor_options(ps).rays_per_patch == 77);
  // What make_receivers casts: the rounded-up square of the automatic count.
  Scene s;
  add_box(s, {0, 0, 0}, {1, 1, 1}, test::add_material(s, glm::vec3(0.5f)), /*inward=*/true);
  s = test::finished(s);
  const RayScene rays(s);
  SimplifyOptions so;
  so.patch_budget = 24;
  const Patches p = simplify(s, so);
  const std::vector<glm::vec3> none(p.size(), glm::vec3(0.0f));
  const std::vector<float> no_sky(p.size(), 0.0f);
  CHECK(make_receivers(s, p, rays, none, no_sky, TransferOptions{}).rays == 256);
  TransferOptions three;
  three.bounces = 3;
  CHECK(make_receivers(s, p, rays, none, no_sky, three).rays == 1024);
}
