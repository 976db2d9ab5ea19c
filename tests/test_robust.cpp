// test_robust.cpp - robust at every scale and in every ray (issue 32): lengths are relative to the
// scene (the same scene in micrometres or in thousands of kilometres gives the same patches and the
// same image), and rays are watertight (a closed furnace box is 1.0 at every pixel, from anywhere).
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <memory>
#include <fstream>
#include <sstream>

#include "formats/scene.hpp"
#include "methods/metrics.hpp"
#include "methods/table.hpp"
#include "methods/pathtrace.hpp"
#include "radiosity.hpp"
#include "stages/final_image.hpp"
#include "stages/frame.hpp"
#include "stages/simplify.hpp"
#include "stages/visibility.hpp"
#include "scenes.hpp"

using namespace radiosity;

namespace {

// CornellBox-Original with every vertex multiplied by `scale` (Ke is radiance, so the image must
// not change), and a camera inside the box scaled with it. (Not REFERENCE.md's view from outside:
// there the box's open front edge crosses the image's corner against the black beyond it, and a
// sample on that silhouette falls in or out with the coordinates' rounding, 0.45-0.53% in 8 x 8
// blocks at 1e6 on 32 x 32 pixels: a sample-level effect, not a length constant.)
Scene scaled_cornell(float scale, Camera& cam) {
  Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original.obj");
  for (glm::vec3& p : s.positions) p *= scale;
  s.warnings.clear();
  finish_scene(s, "scaled Cornell box");
  cam.eye = glm::vec3(0.0f, 1.0f, 0.95f) * scale;
  cam.target = glm::vec3(0.0f, 0.9f, -1.0f) * scale;
  cam.yfov = glm::radians(60.0f);
  return s;
}

}  // namespace

TEST_CASE("a shadow ray leaves its point by a distance, whatever the distance to its target", "[scale]") {
  // tnear is in units of |q - p|: the offset in distance, tnear |q - p|, is eps at every length
  // (a tnear of eps itself scaled with the square of the scene's size).
  for (float d : {1e-6f, 1.0f, 1e6f}) {
    const Ray r = shadow_ray(glm::vec3(d), glm::vec3(d) + glm::vec3(0.0f, 0.0f, d), 1e-5f * d);
    CAPTURE(d);
    CHECK(r.tnear * glm::length(r.dir) == Approx(1e-5f * d).epsilon(1e-5));
    CHECK(r.tfar == kShadowStop);
  }
}

TEST_CASE("the Cornell box from 1e-6 to 1e6 gives the same patches and the same image as at scale 1, within 0.5% in 8x8 blocks", "[scale][pathtrace]") {
  // Every length-dependent constant is a share of the scene's size (RayScene::epsilon) or of a
  // distance (shadow_ray), so the scaled scenes differ from the unscaled one only by rounding:
  // 0.5% (the bound) is far above it and far below the 4-21% the absolute offsets gave.
  const int size = 32;
  PrecomputeSettings ps;
  ps.so.patch_budget = 300;
  FrameSettings fs;
  fs.image = fs.direct = FrameSettings::Where::kCpu;
  PathTraceOptions po;
  po.spp = 4;
  std::vector<float> image1, traced1;
  size_t patches1 = 0;
  for (float scale : {1.0f, 1e-6f, 1e-3f, 1e3f, 1e6f}) {
    CAPTURE(scale);
    Camera cam;
    const Scene s = scaled_cornell(scale, cam);
    const RayScene rays(s);
    const Precomputed d = precompute(s, rays, ps, PrecomputeHooks{});
    FrameRenderer fr(s, d, nullptr, rays, fs);
    const std::vector<float> image = fr.render({}, cam, size, size, fr.compressed_cpu()).image.rgb;
    const std::vector<float> traced = path_trace(s, rays, {}, cam, size, size, po);
    if (scale == 1.0f) {
      image1 = image, traced1 = traced, patches1 = d.patches.size();
      continue;
    }
    CHECK(d.patches.size() == patches1);
    CHECK(image_error(image, image1, size, size).blocks < 0.005);
    CHECK(image_error(traced, traced1, size, size).blocks < 0.005);
  }
}

TEST_CASE("a micrometre scene's patches sample unit normals on every piece, slivers included", "[scale]") {
  // At 1e-6 and 1e-5 some clipped pieces are slivers whose |cross|^2 is below float's range: their
  // sample normal must still be the unit normal of their plane (a NaN ray direction aborted Embree).
  size_t bad = 0, samples = 0;
  for (float scale : {1e-6f, 1e-5f}) {
    Camera cam;
    const Patches p = simplify(scaled_cornell(scale, cam), SimplifyOptions{});  // the automatic patch count
    // Each fan triangle of each patch, at the middle of its share of the patch's area (sample's u).
    for (uint32_t i = 0; i < p.size(); ++i)
      for (uint32_t f = p.fan_begin[i]; f < p.fan_begin[i + 1]; ++f) {
        const float lo = f > p.fan_begin[i] ? p.fan_cdf[f - 1] : 0.0f;
        if (!(p.fan_cdf[f] > lo)) continue;  // no area: never sampled
        glm::vec3 x, n;
        p.sample(i, 0.5f * (lo + p.fan_cdf[f]), 0.5f, x, n);
        ++samples;
        if (!(std::abs(glm::length(n) - 1.0f) < 1e-5f)) ++bad;
      }
  }
  CAPTURE(samples);
  CHECK(bad == 0);
}

TEST_CASE("a closed furnace box is 1.0 at every pixel, within 1%, seen from corners, edges and grazing views inside", "[watertight]") {
  // Albedo 0.9 and emitted radiance 0.1 on every face of a closed box: B = Ke / (1 - rho) = 1 at
  // every point (REFERENCE.md's furnace), whatever a patch sees. A pixel below it is a sample that
  // went between two triangles (a crack along an edge they share) or took a wrong receiver's light.
  Scene s;
  s.materials.push_back(Material{"furnace", glm::vec3(0.9f), glm::vec3(0.1f), false});
  add_box(s, glm::vec3(0.0f), glm::vec3(1.0f), 0, /*inward=*/true);
  finish_scene(s, "furnace");
  const RayScene rays(s);
  PrecomputeSettings ps;
  ps.so.patch_budget = 150;
  const Precomputed d = precompute(s, rays, ps, PrecomputeHooks{});
  FrameSettings fs;
  fs.image = fs.direct = FrameSettings::Where::kCpu;
  FrameRenderer fr(s, d, nullptr, rays, fs);
  const glm::vec3 views[][2] = {{{0.5f, 0.5f, 0.95f}, {0.5f, 0.5f, 0.0f}},     {{0.02f, 0.02f, 0.02f}, {1.0f, 1.0f, 1.0f}},
                                {{0.98f, 0.98f, 0.02f}, {0.0f, 0.0f, 1.0f}},   {{0.5f, 0.01f, 0.5f}, {0.5f, 0.01f, 0.0f}},
                                {{0.01f, 0.5f, 0.5f}, {1.0f, 0.5f, 0.5f}},     {{0.5f, 0.5f, 0.5f}, {1.0f, 0.0f, 1.0f}},
                                {{0.99f, 0.5f, 0.99f}, {0.0f, 0.5f, 0.0f}},    {{0.5f, 0.999f, 0.5f}, {0.5f, 0.999f, 0.0f}},
                                {{0.001f, 0.001f, 0.5f}, {1.0f, 1.0f, 0.5f}}};
  size_t pixels = 0;
  for (const auto& v : views)
    for (float fov : {20.0f, 90.0f, 150.0f}) {
      Camera cam;
      cam.eye = v[0], cam.target = v[1], cam.yfov = glm::radians(fov);
      const std::vector<float> img = fr.render({}, cam, 96, 96, fr.compressed_cpu()).image.rgb;
      float lo = 1.0f, hi = 1.0f;
      for (float x : img) lo = std::min(lo, x), hi = std::max(hi, x);
      pixels += img.size() / 3;
      CAPTURE(v[0].x, v[0].y, v[0].z, v[1].x, v[1].y, v[1].z, fov);
      CHECK(lo > 0.99f);
      CHECK(hi < 1.01f);
    }
  CHECK(pixels == 27u * 96 * 96);
}

namespace {

// This process's resident memory in bytes (/proc/self/statm: size, resident, ... in pages).
double resident_bytes() {
  std::ifstream in("/proc/self/statm");
  double size = 0.0, resident = 0.0;
  in >> size >> resident;
  return resident * double(sysconf(_SC_PAGESIZE));
}

}  // namespace

namespace {
// The VmFlags of the mapping that holds `p` (/proc/self/smaps), or "" if none does.
std::string vm_flags_at(const void* p) {
  std::ifstream smaps("/proc/self/smaps");
  std::string line;
  bool inside = false;
  const auto at = reinterpret_cast<uintptr_t>(p);
  while (std::getline(smaps, line)) {
    unsigned long lo = 0, hi = 0;
    char dash = 0;
    std::istringstream head(line);
    if (head >> std::hex >> lo >> dash >> hi && dash == '-' && line.find(':') > line.find(' ')) inside = lo <= at && at < hi;
    else if (inside && line.rfind("VmFlags:", 0) == 0) return line;
  }
  return "";
}
}  // namespace

TEST_CASE("a large allocation asks the kernel for huge pages (cli/huge_pages.cpp)", "[robust][memory]") {
  // Linux marks a range advised MADV_HUGEPAGE with "hg" in its VmFlags. Where transparent huge
  // pages are off (or there is no such file) nothing asks for them, and nothing is checked. (A small
  // block is not checked: it holds no whole 2 MiB page to advise, and it may land in heap memory a
  // large block left advised when it was freed.)
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  WARN("a sanitizer build keeps the runtime's operator new: nothing to check");
  return;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(memory_sanitizer) || __has_feature(thread_sanitizer)
  WARN("a sanitizer build keeps the runtime's operator new: nothing to check");
  return;
#endif
#endif
  std::ifstream thp("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string modes;
  std::getline(thp, modes);
  if (modes.empty() || modes.find("[never]") != std::string::npos) {
    WARN("transparent huge pages are off here: nothing to check");
    return;
  }
  std::vector<float> large(size_t(4) << 20, 1.0f);  // 16 MiB; 12 MiB in lies inside its advised pages
  const std::string large_flags = vm_flags_at(large.data() + (size_t(3) << 20));
  CAPTURE(modes, large_flags);
  REQUIRE(!large_flags.empty());
  CHECK(large_flags.find(" hg") != std::string::npos);
}

TEST_CASE("2,000 relit frames of one precompute keep resident memory flat", "[robust][frames]") {
  // What `render --frames 2000` does (cli/main.cpp): the method's run made once, a point light
  // orbiting, one frame each. Every buffer a frame needs is made by frame 100; from there to frame
  // 2,000 the resident memory may grow by allocator noise only: 1 MiB, which a leak of 600 bytes a
  // frame passes.
  const Scene s = load_scene(RADIOSITY_SAMPLES "/CornellBox-Original-fixed.obj");
  const RayScene rays(s);
  MethodSettings ms;
  ms.pre.so.patch_budget = 100;
  ms.pre.tr.kind = TransferKind::kPatches;  // the patches as receivers: a frame of a few milliseconds
  ms.frame.image = ms.frame.direct = FrameSettings::Where::kCpu;
  const std::unique_ptr<MethodRun> run = method_named("radiosity").create(MethodInputs(s, rays), ms, Parameters());
  Camera cam;
  cam.eye = {0.0f, 1.0f, 6.8f}, cam.target = {0.0f, 1.0f, 0.0f}, cam.yfov = glm::radians(19.5f);
  Light lamp;
  lamp.position = {0.5f, 1.5f, 0.0f};
  lamp.intensity = glm::vec3(1.0f);
  double after100 = 0.0;
  float sum = 0.0f;
  for (int frame = 0; frame < 2000; ++frame) {
    const float a = 6.2831853f * float(frame) / 2000.0f;
    lamp.position = {0.5f * std::cos(a), 1.5f, 0.5f * std::sin(a)};
    const Frame f = run->render(std::span<const Light>(&lamp, 1), cam, 8, 8);
    sum += f.image.rgb[0];
    if (frame == 99) after100 = resident_bytes();
  }
  const double after2000 = resident_bytes();
  CAPTURE(after100, after2000);
  CHECK(std::isfinite(sum));
  CHECK(after2000 - after100 < 1048576.0);
}

namespace {

double mean_of(const std::vector<float>& v) {
  double sum = 0.0;
  for (float x : v) sum += x;
  return v.empty() ? 0.0 : sum / double(v.size());
}

// The [enclosed] tests' scene: a closed 4 x 3 x 4 room (inward, albedo 0.7), a closed block in it
// (outward, 0.6) and what `boards` adds in the block's material, precomputed at 300 patches and
// lit on the CPU. Held by pointer: the renderer refers to the scene, rays and precompute.
struct BlockRoom {
  Scene s;
  std::unique_ptr<RayScene> rays;
  Precomputed d;
  std::unique_ptr<FrameRenderer> fr;
};
template <class Boards>
std::unique_ptr<BlockRoom> block_room(const char* name, Boards&& boards) {
  auto b = std::make_unique<BlockRoom>();
  const uint32_t wall = test::add_material(b->s, glm::vec3(0.7f)), stone = test::add_material(b->s, glm::vec3(0.6f));
  add_box(b->s, glm::vec3(0.0f), glm::vec3(4.0f, 3.0f, 4.0f), wall, /*inward=*/true);
  add_box(b->s, glm::vec3(1.5f, 0.3f, 1.5f), glm::vec3(2.5f, 1.0f, 2.5f), stone, /*inward=*/false);
  boards(b->s, stone);
  finish_scene(b->s, name);
  b->rays = std::make_unique<RayScene>(b->s);
  PrecomputeSettings ps;
  ps.so.patch_budget = 300;
  b->d = precompute(b->s, *b->rays, ps, PrecomputeHooks{});
  FrameSettings fs;
  fs.image = fs.direct = FrameSettings::Where::kCpu;
  b->fr = std::make_unique<FrameRenderer>(b->s, b->d, nullptr, *b->rays, fs);
  return b;
}

}  // namespace

TEST_CASE("a light inside a closed block lights nothing outside it, within 1e-3 of a lit frame's mean", "[enclosed]") {
  // A closed block (six faces, outward) floating in a closed room, and a board that enters the block
  // through a side and leaves it through the top at a shallow angle (a beam running into masonry):
  // the board's part inside the block and its part in the room share patches (the top is no wall
  // to it). A point and a spot light inside the block, over the board's buried part, reach no
  // surface the camera sees: the path tracer's image is black. The radiosity image may hold only
  // what sampling noise leaves, a thousandth of the same light's frame in the room (issue 32's
  // target; before leave_out_buried the straddling patches averaged in their buried part's light and
  // took 3.8% of it into the room).
  const auto room = block_room("a room with a block", [](Scene& s, uint32_t stone) {
    add_quad(s, glm::vec3(1.0f, 0.4f, 3.0f), glm::vec3(3.0f, 1.3f, 3.0f), glm::vec3(3.0f, 1.3f, 1.0f), glm::vec3(1.0f, 0.4f, 1.0f), stone);
  });
  const Scene& s = room->s;
  const RayScene& rays = *room->rays;
  FrameRenderer& fr = *room->fr;
  Camera cam;
  cam.eye = {0.3f, 2.5f, 0.3f}, cam.target = {2.0f, 0.7f, 2.0f}, cam.yfov = glm::radians(70.0f);
  const int w = 48, h = 36;
  PathTraceOptions po;
  po.spp = 16;
  Light point;
  point.position = {2.0f, 0.95f, 2.0f};  // 0.1 above the board, 0.05 under the block's top
  Light spot = point;
  spot.type = Light::Type::kSpot, spot.direction = {0.0f, -1.0f, 0.0f}, spot.outer_cone = glm::radians(60.0f);
  for (const Light& inside : {point, spot}) {
    Light outside = inside;
    outside.position.y = 2.0f;  // the same light in the room, above the block
    const double lit = mean_of(path_trace(s, rays, std::span<const Light>(&outside, 1), cam, w, h, po));
    const double traced = mean_of(path_trace(s, rays, std::span<const Light>(&inside, 1), cam, w, h, po));
    const double ours = mean_of(fr.render(std::span<const Light>(&inside, 1), cam, w, h, fr.compressed_cpu()).image.rgb);
    const double ours_lit = mean_of(fr.render(std::span<const Light>(&outside, 1), cam, w, h, fr.compressed_cpu()).image.rgb);
    CAPTURE(int(inside.type), lit, traced, ours, ours_lit);
    CHECK_FALSE(inside_solid(inside, rays));  // the board faces it: half its directions meet front faces
    CHECK(lit > 0.01);
    CHECK(ours_lit == Approx(lit).epsilon(0.05));  // the room itself renders
    CHECK(std::abs(ours - traced) < 1e-3 * lit);
  }
}

TEST_CASE("a light inside solid geometry lights nothing, where surfaces run on into the solid past its walls", "[enclosed]") {
  // The same block with a slot: two boards facing each other run from the room into the block
  // through its face (the sides of an arch running on into the masonry, as on Sponza), and a
  // frame 2 cm in front of that face, which the simplification takes into the face's plane (one
  // surface within a quarter cell): the boards are cut at the mean plane, not at the face, and their
  // elements straddle it. A light in the block beyond the boards' ends meets back faces in at
  // least 3/4 of its directions (inside_solid) and lights nothing: the image is black, as the path
  // tracer's is (before the rule the slot's elements took its light into the room: 1.6e-4 of a lit
  // frame's mean here, 0.3 of it at a light in Sponza's masonry, RESULTS.md).
  const auto room = block_room("a room with a slotted block", [](Scene& s, uint32_t stone) {
    add_quad(s, glm::vec3(1.2f, 0.4f, 1.95f), glm::vec3(1.9f, 0.4f, 1.95f), glm::vec3(1.9f, 0.8f, 1.95f), glm::vec3(1.2f, 0.8f, 1.95f), stone);
    add_quad(s, glm::vec3(1.2f, 0.4f, 2.05f), glm::vec3(1.2f, 0.8f, 2.05f), glm::vec3(1.9f, 0.8f, 2.05f), glm::vec3(1.9f, 0.4f, 2.05f), stone);
    add_quad(s, glm::vec3(1.48f, 0.35f, 1.6f), glm::vec3(1.48f, 0.35f, 2.4f), glm::vec3(1.48f, 0.95f, 2.4f), glm::vec3(1.48f, 0.95f, 1.6f), stone);
  });
  const Scene& s = room->s;
  const RayScene& rays = *room->rays;
  FrameRenderer& fr = *room->fr;
  Camera cam;
  cam.eye = {0.3f, 1.0f, 2.0f}, cam.target = {1.5f, 0.6f, 2.0f}, cam.yfov = glm::radians(70.0f);
  const int w = 48, h = 36;
  Light inside;
  inside.position = {2.2f, 0.6f, 2.0f};
  Light outside = inside;
  outside.position = {0.8f, 2.0f, 2.0f};
  CHECK(inside_solid(inside, rays));
  CHECK_FALSE(inside_solid(outside, rays));
  PathTraceOptions po;
  po.spp = 16;
  const double lit = mean_of(path_trace(s, rays, std::span<const Light>(&outside, 1), cam, w, h, po));
  const double traced = mean_of(path_trace(s, rays, std::span<const Light>(&inside, 1), cam, w, h, po));
  const double ours = mean_of(fr.render(std::span<const Light>(&inside, 1), cam, w, h, fr.compressed_cpu()).image.rgb);
  CAPTURE(lit, traced, ours);
  CHECK(lit > 0.01);
  CHECK(traced == 0.0);
  CHECK(ours == 0.0);
}
