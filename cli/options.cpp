// options.cpp - the command line's options turned into stage settings: every value is checked here,
// so a bad option is one error line before any work. Shared by main.cpp, compare.cpp and bench.cpp,
// and fuzzed on its own (tests/fuzz/fuzz_cli.cpp).
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "cli/cli.hpp"
#include "formats/scene.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"

namespace radiosity::cli {

namespace {
glm::vec3 vec3_of(const std::vector<float>& v, size_t at = 0) { return {v[at], v[at + 1], v[at + 2]}; }
}  // namespace

SimplifyOptions simplify_options(const Parameters& args) {
  SimplifyOptions o;
  o.patch_budget = uint32_t(args.integer("patches", 0, 0, 1u << 20));
  o.seed = args.integer("seed", 1, 0, UINT64_MAX);
  return o;
}

uint32_t bounces_option(const Parameters& args) {
  if (!args.has("bounces") || args.text("bounces") == "inf") return 0;
  return uint32_t(args.integer("bounces", 0, 1, 1u << 16));
}

CompressOptions compress_options(const Parameters& args) {
  CompressOptions o;
  if (args.has("preset")) {
    if (args.options.at("preset") != "paper") throw Error("--preset must be 'paper'");
    o = CompressOptions::paper();
  }
  if (args.has("shift")) {
    const std::string& v = args.options.at("shift");
    char* end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    if (v.empty() || *end != '\0' || !(x >= 1.0 && x <= 80.0)) throw Error("--shift must be a number of nats in [1, 80], got '" + v + "'");
    o.shift = float(x);
  }
  if (args.has("outliers")) o.outliers_per_row = uint32_t(args.integer("outliers", 0, 0, 1u << 20)), o.outlier_fraction = 0.0f;
  if (args.has("order")) {
    const std::string& v = args.options.at("order");
    if (v == "none") o.order = Order::kNone;
    else if (v == "morton") o.order = Order::kMorton;
    else if (v == "similarity") o.order = Order::kSimilarity;
    else throw Error("--order must be none, morton or similarity, got '" + v + "'");
  }
  if (args.has("encoder")) {
    const std::string& v = args.options.at("encoder");
    if (v == "own") o.encoder = Encoder::kOwn;
    else if (v == "stb") o.encoder = Encoder::kStb;
    else if (v == "squish") o.encoder = Encoder::kSquish;
    else throw Error("--encoder must be own, stb or squish, got '" + v + "'");
  }
  o.seed = args.integer("seed", 1, 0, UINT64_MAX);
  return o;
}

std::vector<uint32_t> whole_counts(const Args& args, std::vector<uint32_t> fallback, uint32_t lo, uint32_t hi, const std::string& error) {
  if (!args.has("counts")) return fallback;
  const std::string& text = args.options.at("counts");
  std::vector<uint32_t> counts;
  for (float v : numbers(text, size_t(std::count(text.begin(), text.end(), ',') + 1), "--counts")) {
    if (!(v >= float(lo) && v <= float(hi)) || v != std::floor(v)) throw Error(error);
    counts.push_back(uint32_t(v));
  }
  return counts;
}

std::vector<uint32_t> patch_counts(const Args& args, std::vector<uint32_t> fallback) {
  return whole_counts(args, std::move(fallback), 4, 20000, "--counts takes whole patch counts in [4, 20000]");
}

std::vector<float> numbers(const std::string& text, size_t count, const std::string& what) {
  std::vector<float> out;
  size_t at = 0;
  while (at <= text.size()) {
    size_t comma = text.find(',', at);
    const std::string token = text.substr(at, comma == std::string::npos ? std::string::npos : comma - at);
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    if (token.empty() || *end != '\0' || !std::isfinite(v)) throw Error(what + ": '" + token + "' is not a number");
    // Every stage computes in 32-bit floats: a value beyond their range would be infinity there.
    if (!std::isfinite(float(v))) throw Error(what + ": '" + token + "' is beyond a 32-bit float's range (3.4e38)");
    out.push_back(float(v));
    if (comma == std::string::npos) break;
    at = comma + 1;
  }
  if (out.size() != count) throw Error(what + " needs " + std::to_string(count) + " comma-separated numbers, got '" + text + "'");
  return out;
}



// --light forms; colours are intensity (point, spot) or irradiance (directional), see README.
Light parse_light(const std::string& spec) {
  std::vector<std::string> parts;
  for (size_t at = 0;;) {
    size_t colon = spec.find(':', at);
    parts.push_back(spec.substr(at, colon == std::string::npos ? std::string::npos : colon - at));
    if (colon == std::string::npos) break;
    at = colon + 1;
  }
  const std::string what = "--light " + spec;
  Light l;
  l.name = spec;
  auto color = [&](const std::string& t) {
    glm::vec3 c = vec3_of(numbers(t, 3, what));
    if (glm::any(glm::lessThan(c, glm::vec3(0.0f)))) throw Error(what + ": negative intensity");
    return c;
  };
  if (parts[0] == "point" && parts.size() == 3) {
    l.type = Light::Type::kPoint;
    l.position = vec3_of(numbers(parts[1], 3, what));
    l.intensity = color(parts[2]);
  } else if (parts[0] == "spot" && parts.size() >= 4 && parts.size() <= 6) {
    l.type = Light::Type::kSpot;
    l.position = vec3_of(numbers(parts[1], 3, what));
    l.direction = vec3_of(numbers(parts[2], 3, what));
    l.intensity = color(parts[3]);
    l.outer_cone = glm::radians(parts.size() > 4 ? numbers(parts[4], 1, what)[0] : 45.0f);
    l.inner_cone = glm::radians(parts.size() > 5 ? numbers(parts[5], 1, what)[0] : 0.0f);
    if (!(l.outer_cone > 0.0f && l.outer_cone <= glm::radians(90.0f) && l.inner_cone >= 0.0f && l.inner_cone <= l.outer_cone))
      throw Error(what + ": cone angles must satisfy 0 <= inner <= outer <= 90 degrees, outer > 0");
    if (glm::length(l.direction) == 0.0f) throw Error(what + ": zero direction");
  } else if (parts[0] == "directional" && parts.size() == 3) {
    l.type = Light::Type::kDirectional;
    l.direction = vec3_of(numbers(parts[1], 3, what));
    l.intensity = color(parts[2]);
    if (glm::length(l.direction) == 0.0f) throw Error(what + ": zero direction");
  } else {
    throw Error(what + ": expected point:X,Y,Z:R,G,B, spot:X,Y,Z:DX,DY,DZ:R,G,B[:OUTER[:INNER]] or directional:DX,DY,DZ:R,G,B");
  }
  return l;
}

// How much of a view shows surfaces as they render: the share of a 32 x 24 grid of its rays that
// meet a front face (double-sided materials have a front both ways, finish_scene), and the share
// that meet a back face (black: patches are one-sided).
static glm::vec2 view_coverage(const RayScene& rays, const Camera& c) {
  const int gw = 32, gh = 24;
  const PixelRays view(c.eye, c.target, c.up, c.yfov, float(gw) / float(gh), gw, gh);
  std::vector<Ray> grid;
  for (int j = 0; j < gh; ++j)
    for (int i = 0; i < gw; ++i) grid.push_back(Ray{c.eye, view.dir(float(i) + 0.5f, float(j) + 0.5f), 0.0f, 1e30f});
  std::vector<Hit> hit(grid.size());
  rays.intersect(grid, hit, /*coherent=*/true);
  float front = 0.0f, back = 0.0f;
  for (const Hit& h : hit)
    if (h.triangle != UINT32_MAX) (h.front ? front : back) += 1.0f;
  return glm::vec2(front, back) / float(grid.size());
}

// The camera: --camera when given, else the scene's (glTF; --camera K its K-th, the first by
// default), else one framed from the bounds as viewers frame a model: the first of these views
// that shows surfaces in at least 30% of its rays and backs in at most 20% (the share
// view_warnings calls out): a three-quarter view from above (azimuth 45 degrees from +z towards
// +x, then the other three quarters; 30 degrees up, as near as sees the whole bounds), the view from +z framing the bounds (the Cornell boxes' open side; what `rays` null
// gives, as the benchmarks' figures were measured from), the other three sides, then views from
// inside along -z, +x, +z and -x (a closed room is seen only from inside). If none does, the one
// that shows most. Camera::name says which.
Camera choose_camera(const Scene& scene, const RenderSettings& r, const RayScene* rays) {
  if (r.has_camera) return r.camera;
  if (r.scene_camera > 0 && r.scene_camera >= scene.cameras.size())
    throw Error("--camera " + std::to_string(r.scene_camera) + ": the scene has " + std::to_string(scene.cameras.size()) +
                " camera(s), numbered from 0");
  if (!scene.cameras.empty()) {
    // The camera's vertical field of view, and the image's own shape: a glTF aspectRatio that is
    // not the image's would stretch it (image_size gives the image that shape when --size is not given).
    Camera c = scene.cameras[r.scene_camera];
    c.aspect = 0.0f;
    c.name = "the scene's camera";
    return c;
  }
  const Bounds& b = scene.bounds;
  const glm::vec3 center = 0.5f * (b.lo + b.hi), e = b.extent();
  // A side view: from the direction `axis` (+-x or +-z), the bounds' facing side filling the
  // vertical field of view with a 10% margin.
  auto side = [&](glm::vec3 axis, const char* name) {
    Camera c = r.camera;
    const float across = std::abs(axis.x) > 0.0f ? e.z : e.x, depth = std::abs(axis.x) > 0.0f ? e.x : e.z;
    const float half = 0.5f * std::max(across, e.y) * 1.1f;
    c.target = center;
    c.eye = center + axis * (0.5f * depth + half / std::tan(0.5f * c.yfov));
    c.up = {0, 1, 0};
    c.name = name;
    return c;
  };
  const Camera plus_z = side({0, 0, 1}, "framing the bounds from +z");
  if (!rays) return plus_z;
  std::vector<Camera> views;
  const float elevation = glm::radians(30.0f), aspect = float(r.width) / float(r.height);
  const float ty = std::tan(0.5f * r.camera.yfov) / 1.05f, tx = ty * aspect;  // a 5% margin
  for (int q = 0; q < 4; ++q) {
    const float azimuth = glm::radians(45.0f + 90.0f * float(q));
    const glm::vec3 dir(std::sin(azimuth) * std::cos(elevation), std::sin(elevation), std::cos(azimuth) * std::cos(elevation));
    // The nearest eye on that line that sees all eight corners of the bounds: a corner at offset o
    // from the centre, (x, y) across the view and z towards the eye, is in view at distance d when
    // |x| <= tx (d - z) and |y| <= ty (d - z).
    const glm::vec3 right = glm::normalize(glm::cross(-dir, glm::vec3(0, 1, 0))), up = glm::cross(right, -dir);
    float d = 0.0f;
    for (int k = 0; k < 8; ++k) {
      const glm::vec3 o = glm::vec3(k & 1 ? b.hi.x : b.lo.x, k & 2 ? b.hi.y : b.lo.y, k & 4 ? b.hi.z : b.lo.z) - center;
      d = std::max({d, glm::dot(o, dir) + std::abs(glm::dot(o, right)) / tx, glm::dot(o, dir) + std::abs(glm::dot(o, up)) / ty});
    }
    Camera c = r.camera;
    c.target = center;
    c.eye = center + dir * d;
    c.up = {0, 1, 0};
    c.name = "a three-quarter view of the bounds";
    views.push_back(c);
  }
  views.push_back(plus_z);
  views.push_back(side({1, 0, 0}, "framing the bounds from +x"));
  views.push_back(side({0, 0, -1}, "framing the bounds from -z"));
  views.push_back(side({-1, 0, 0}, "framing the bounds from -x"));
  // Inside, as a photographer frames a room: from a point of the bounds' 3 x 3 x 3 grid (a
  // quarter, a half and three quarters of each side; the centre first, then the nearest to it: two
  // rooms side by side have their centres there), looking across the room through the point: the
  // eye moved back 80% of the way to what is behind it along the horizontal axis with the most
  // room ahead, and as far to the side with more room behind it.
  std::vector<glm::vec3> grid;
  for (float x : {0.25f, 0.5f, 0.75f})
    for (float y : {0.25f, 0.5f, 0.75f})
      for (float z : {0.25f, 0.5f, 0.75f}) grid.push_back(glm::vec3(x, y, z));
  std::stable_sort(grid.begin(), grid.end(), [](glm::vec3 a, glm::vec3 c) { return glm::length(a - 0.5f) < glm::length(c - 0.5f); });
  const glm::vec3 axes[4] = {{0, 0, -1}, {1, 0, 0}, {0, 0, 1}, {-1, 0, 0}};
  for (const glm::vec3& g : grid) {
    const glm::vec3 p = b.lo + g * e;
    std::vector<Ray> out;
    for (const glm::vec3& a : axes) out.push_back(Ray{p, a, 0.0f, 1e30f});
    std::vector<Hit> hit(out.size());
    rays->intersect(out, hit);
    auto room = [&](int k) { return hit[k].triangle == UINT32_MAX ? 2.0f * b.diagonal() : hit[k].t; };
    int ahead = 0;
    for (int k = 1; k < 4; ++k)
      if (room(k) > room(ahead)) ahead = k;
    const int side = room((ahead + 1) % 4) >= room((ahead + 3) % 4) ? (ahead + 1) % 4 : (ahead + 3) % 4;
    Camera c = r.camera;
    c.eye = p - axes[ahead] * (0.8f * std::min(room((ahead + 2) % 4), b.diagonal())) -
            axes[side] * (0.8f * std::min(room((side + 2) % 4), b.diagonal()));
    c.target = p;
    if (!r.has_fov) c.yfov = glm::radians(60.0f);  // a room's view: wider than a model's, as interiors are shot
    c.up = {0, 1, 0};
    c.name = "inside the bounds";
    views.push_back(c);
  }
  size_t best = 0;
  float best_score = -2.0f;
  for (size_t k = 0; k < views.size(); ++k) {
    const glm::vec2 seen = view_coverage(*rays, views[k]);
    if (seen.x >= 0.3f && seen.y <= 0.2f) return views[k];
    if (seen.x - seen.y > best_score) best = k, best_score = seen.x - seen.y;
  }
  return views[best];
}

glm::ivec2 image_size(const Scene& scene, const RenderSettings& r) {
  if (r.has_size || r.has_camera || r.scene_camera >= scene.cameras.size()) return {r.width, r.height};
  const float aspect = scene.cameras[r.scene_camera].aspect;
  if (!(aspect > 0.0f)) return {r.width, r.height};
  return {int(std::clamp(std::lround(double(r.height) * aspect), 1l, 16384l)), r.height};
}

Exposure chosen_exposure(const RenderSettings& r, const AutoExposure& automatic, std::span<const float> image, bool eight_bit) {
  Exposure e{r.exposure, 0.0f};
  if (!r.has_exposure && eight_bit) e = automatic.exposure;
  if (r.tone == RenderSettings::Tone::kLinear) e.white = 0.0f;
  else if (r.tone == RenderSettings::Tone::kReinhard && r.has_exposure) e.white = auto_white(image, e.ev);
  return e;
}

std::vector<std::string> bake_outputs(const std::string& bake) {
  if (bake.empty()) return {};
  const std::string stem = bake.substr(0, bake.size() - 4);
  return {bake, stem + "-lightmap.exr", stem + "-unlit.glb"};
}

void check_bake_names(const std::string& bake, const std::vector<std::string>& others) {
  for (const std::string& b : bake_outputs(bake))
    for (const std::string& o : others)
      if (!o.empty() && std::filesystem::path(b).lexically_normal() == std::filesystem::path(o).lexically_normal())
        throw Error("--bake " + bake + " writes " + b + ", which is also an output of this command: choose another name");
}

RenderSettings render_settings(const Args& args, const std::vector<std::string>& lights) {
  RenderSettings r;
  for (const std::string& l : lights) r.extra_lights.push_back(parse_light(l));
  if (args.has("camera") && args.options.at("camera").find(',') == std::string::npos) {
    // --camera K: the scene's own camera K (0 is the first, the default).
    r.scene_camera = uint32_t(args.integer("camera", 0, 0, 1u << 20));
  } else if (args.has("camera")) {
    const std::vector<float> c = numbers(args.options.at("camera"), 6, "--camera");
    r.has_camera = true;
    r.camera.eye = vec3_of(c, 0);
    r.camera.target = vec3_of(c, 3);
    if (glm::length(r.camera.target - r.camera.eye) == 0.0f) throw Error("--camera: eye and target coincide");
    const glm::vec3 dir = glm::normalize(r.camera.target - r.camera.eye);
    r.camera.up = std::abs(dir.y) > 0.99f ? glm::vec3(0, 0, -1) : glm::vec3(0, 1, 0);
  }
  if (args.has("fov")) {
    const float fov = numbers(args.options.at("fov"), 1, "--fov")[0];
    if (!(fov > 0.5f && fov < 179.0f)) throw Error("--fov must be in (0.5, 179) degrees");
    r.camera.yfov = glm::radians(fov);
    r.has_fov = true;
  } else {
    r.camera.yfov = glm::radians(39.6f);
  }
  if (args.has("size")) {
    const std::string& v = args.options.at("size");
    int w = 0, h = 0;
    char x = 0, extra = 0;
    if (std::sscanf(v.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || x != 'x' || w < 1 || h < 1 || w > 16384 || h > 16384)
      throw Error("--size must be WxH with 1 <= W, H <= 16384, got '" + v + "'");
    r.width = w, r.height = h, r.has_size = true;
  }
  if (args.has("exposure")) {
    r.exposure = numbers(args.options.at("exposure"), 1, "--exposure")[0];
    if (!(std::abs(r.exposure) <= 100.0f)) throw Error("--exposure must be within -100 and 100 EV, got '" + args.options.at("exposure") + "'");
    r.has_exposure = true;
  }
  if (args.has("tone")) {
    const std::string& v = args.options.at("tone");
    if (v == "linear") r.tone = RenderSettings::Tone::kLinear;
    else if (v == "reinhard") r.tone = RenderSettings::Tone::kReinhard;
    else throw Error("--tone must be linear or reinhard, got '" + v + "'");
  }
  if (args.has("sky")) {
    const std::vector<float> c = numbers(args.options.at("sky"), 3, "--sky");
    if (c[0] < 0.0f || c[1] < 0.0f || c[2] < 0.0f) throw Error("--sky radiance must not be negative, got '" + args.options.at("sky") + "'");
    r.sky = glm::vec3(c[0], c[1], c[2]);
  }
  if (args.has("gl")) {
    const std::string& v = args.options.at("gl");
    if (v == "osmesa") r.backend = gl::Backend::kOsmesa;
    else if (v == "egl") r.backend = gl::Backend::kEgl;
    else throw Error("--gl must be osmesa or egl, got '" + v + "'");
  }
  if (args.has("method")) {
    r.method = args.options.at("method");
    method_named(r.method);  // throws, naming every method of the table
  }
  r.frames = uint32_t(args.integer("frames", 1, 1, 100000));
  r.seed = args.integer("seed", 1, 0, UINT64_MAX);
  auto where = [&](const char* key) {
    if (!args.has(key)) return FrameSettings::Where::kAuto;
    const std::string& v = args.options.at(key);
    if (v == "cpu") return FrameSettings::Where::kCpu;
    if (v == "gl") return FrameSettings::Where::kGl;
    if (v == "auto") return FrameSettings::Where::kAuto;
    throw Error(std::string("--") + key + " must be cpu, gl or auto, got '" + v + "'");
  };
  r.frame.image = where("image");
  r.frame.direct = where("direct");
  r.frame.sky = r.sky;
  // The CPU image's first bounce gathered per pixel (FrameSettings::pixel_gather), the lights'
  // light at the rays' hits and the emitters' at the pixels: 256 rays from every second pixel
  // meet issue 37's targets on random views of Sponza (RESULTS.md, "Random views, third run");
  // 0: the receivers' light through the lookup alone, the paper's transfer, the fast relight.
  r.frame.pixel_gather = uint32_t(args.integer("pixel-gather", 256, 0, 4096));
  r.frame.pixel_gather_spacing = uint32_t(args.integer("gather-spacing", 2, 1, 64));
  r.frame.pixel_gather_lights = true;
  // The gather's hits beyond this many receiver cells take their receiver's sample points' shadows
  // where those agree (GatherOptions::lights_near): a relit Sponza frame's rays cut 2.5 times.
  r.frame.pixel_gather_lights_near = kGatherLightsNear;
  if (args.has("gather-near")) {
    const float near = numbers(args.options.at("gather-near"), 1, "--gather-near")[0];
    if (!(near >= 0.0f))  // (numbers() has refused what is not finite)
      throw Error("--gather-near needs a distance in receiver cells >= 0 (1e30: a shadow ray at every hit)");
    r.frame.pixel_gather_lights_near = near;
  }
  // Frames of one camera (--frames N) keep its surface samples and the gather's paths, up to 1 GiB:
  // each relit frame after the first casts only the lights' shadow rays, at the pixels and at the
  // gather's hits (ViewCache). One frame keeps none.
  r.frame.view_cache_bytes = r.frames > 1 ? size_t(1) << 30 : 0;
  if (args.has("bake")) {
    r.bake = args.options.at("bake");
    // The bake is binary glTF (one file, the buffer inside): a .gltf name would hold GLB bytes.
    if (lower_extension(r.bake) != ".glb") throw Error("--bake writes binary glTF: the name must end in .glb, got '" + r.bake + "'");
  }
  if (args.has("lightmap-density")) {
    const float d = numbers(args.options.at("lightmap-density"), 1, "--lightmap-density")[0];
    if (!(d > 0.0f && d < 1e30f)) throw Error("--lightmap-density must be a positive number of texels per scene unit, got '" + args.options.at("lightmap-density") + "'");
    r.lightmap.texels_per_unit = d;
  }
  r.lightmap.budget = args.integer("lightmap-texels", r.lightmap.budget, 1024, uint64_t(kMaxLightmapSide) * kMaxLightmapSide);
  if ((args.has("lightmap-density") || args.has("lightmap-texels")) && r.bake.empty())
    throw Error("--lightmap-density and --lightmap-texels set the bake's lightmap: they need --bake OUT.glb");
  if (args.has("lightmap-density") && args.has("lightmap-texels"))
    throw Error("--lightmap-density sets the density, --lightmap-texels the budget it is chosen from: give one");
  if (args.has("stats")) r.stats = args.options.at("stats");
  r.quiet = args.has("quiet");
  return r;
}

PrecomputeSettings precompute_settings(const Parameters& args) {
  PrecomputeSettings p;
  p.co = compress_options(args);
  p.to.bounces = bounces_option(args);
  p.so = simplify_options(args);
  p.fo.rays_per_patch = uint32_t(args.integer("rays", 0, 0, 1u << 24));
  p.fo.seed = p.so.seed;
  if (args.has("transfer")) {
    const std::string& v = args.options.at("transfer");
    if (v == "gather") p.tr.kind = TransferKind::kGather;
    else if (v == "patches") p.tr.kind = TransferKind::kPatches;
    else throw Error("--transfer must be gather or patches, got '" + v + "'");
  }
  p.tr.rays = uint32_t(args.integer("gather-rays", p.tr.rays, 1, 65025));
  p.tr.subdivision = uint32_t(args.integer("gather-subdivision", p.tr.subdivision, 1, 8));
  p.tr.bounces = uint32_t(args.integer("gather-bounces", p.tr.bounces, 1, 16));
  p.tr.cells_per_diagonal = float(args.integer("gather-cells", uint64_t(p.tr.cells_per_diagonal), 1, 1000));
  if (p.tr.kind == TransferKind::kPatches &&
      (args.has("gather-rays") || args.has("gather-subdivision") || args.has("gather-bounces") || args.has("gather-cells")))
    throw Error("--gather-rays, --gather-subdivision, --gather-bounces and --gather-cells need --transfer gather");
  p.tr.seed = p.so.seed;
  p.tr.max_normal_angle_deg = p.so.max_normal_angle_deg;
  p.fo.progress = p.so.progress = p.to.progress = p.co.progress = p.tr.progress = isatty(2);
  return p;
}

std::vector<std::string> take_lights(int& argc, char** argv) {
  std::vector<std::string> lights;
  int w = 0;
  for (int i = 0; i < argc; ++i) {
    if (std::string(argv[i]) == "--light" && i + 1 < argc) {
      lights.push_back(argv[++i]);
      continue;
    }
    argv[w++] = argv[i];
  }
  argc = w;
  return lights;
}

// The options every method takes: the scene's view, lights and sky, the seed, what is written.
const std::vector<std::string> kCommonOptions = {"light", "camera", "fov", "size", "exposure", "tone", "sky", "seed", "stats", "quiet", "method"};
// What the command line reads for the methods whose rows accept them (main.cpp, render_settings).
const std::vector<std::string> kCliOptions = {"gl", "bake", "lightmap-density", "lightmap-texels", "frames", "image", "direct", "pixel-gather", "gather-spacing", "gather-near"};

void check_method_options(const Args& args, const std::string& method) { radiosity::check_method_options(args, method, kCommonOptions); }

MethodSettings method_settings(const RenderSettings& r, const PrecomputeSettings& ps) {
  MethodSettings m;
  m.pre = ps;
  m.frame = r.frame;
  m.seed = r.seed;
  m.progress = isatty(2) && !r.quiet;
  m.one_frame = r.one_frame;
  return m;
}

CreateRun configure_method(const Args& args, const Method& method, const MethodSettings& ms) {
  CreateRun create = method.configure(args, ms);
  report_unused(args);
  return create;
}

std::vector<std::string> render_options() {
  std::vector<std::string> o = kCommonOptions;
  o.insert(o.end(), kCliOptions.begin(), kCliOptions.end());
  for (const Method& m : methods())
    for (const OptionDoc& d : m.options)
      if (std::find(o.begin(), o.end(), d.name) == o.end() &&
          std::find(kPrecomputeOptions.begin(), kPrecomputeOptions.end(), d.name) == kPrecomputeOptions.end())
        o.push_back(d.name);
  return o;
}

const std::vector<std::string> kPrecomputeOptions = [] {
  std::vector<std::string> o = {"patches", "bounces", "seed", "rays"};
  o.insert(o.end(), kCompressionOptions.begin(), kCompressionOptions.end());  // methods/table.hpp
  o.insert(o.end(), {"transfer", "gather-rays", "gather-subdivision", "gather-bounces", "gather-cells"});
  return o;
}();

std::string usage() {
  return "usage:\n"
         "  radiosity SCENE OUT.(png|exr) [render options] [precompute options] [--radz FILE]\n"
         "                                                    precompute (or reuse --radz) and render\n"
         "  radiosity render SCENE FILE.radz OUT.(png|exr) [render options]\n"
         "  radiosity --version                               the version; whether mpirun runs the distributed precompute\n"
         "render options: --light point:X,Y,Z:R,G,B | spot:X,Y,Z:DX,DY,DZ:R,G,B[:OUTER[:INNER]] |\n"
         "                directional:DX,DY,DZ:R,G,B (repeatable; degrees; see README for units)\n"
         "                --camera EX,EY,EZ,TX,TY,TZ | --camera K (the scene's K-th camera) --fov DEGREES --size WxH\n"
         "                --exposure EV (8-bit output: 2^EV, linear; default automatic, printed, with a tone curve)\n"
         "                --tone linear|reinhard (default: reinhard with the automatic exposure, linear with --exposure)\n"
         "                --sky R,G,B (uniform sky radiance beyond the scene, default 0)\n"
         "                --frames N (the lights orbit the vertical axis over N frames; OUT with %d: every frame; the\n"
         "                view's surface samples and the per-pixel gather's paths are kept between them, up to 1 GiB)\n"
         "                --pixel-gather N (the CPU image's first bounce per pixel, N rays; default 256, 0: the receivers' lookup)\n"
         "                --gather-spacing K (those rays from every K-th pixel along each axis; default 2)\n"
         "                --gather-near C (a gather hit within C receiver cells casts its own shadow ray, a farther one\n"
         "                only where its receiver's sample points differ; default 2, 1e30: every hit)\n"
         "                --gl osmesa|egl --stats FILE.json --quiet\n"
         "                --bake OUT.glb (the scene with its materials and a lightmap on TEXCOORD_1; beside it OUT-lightmap.exr\n"
         "                and OUT-unlit.glb) --lightmap-density TEXELS_PER_UNIT | --lightmap-texels N (default 4194304)\n" +
         methods_help("                ") +
         "  radiosity diff IMAGE REFERENCE [--cap C]           relative RMSE, full resolution and 8x8 blocks\n"
         "  radiosity compare SCENE --out DIR [--reference FILE.exr] [--max-spp N] [--counts A,B,C] [--baselines 0|1]\n"
         "                  [render options]\n"
         "                                                    every method vs the reference: CSV, chart, contact sheet\n"
         "  radiosity info SCENE                              load a scene and print what it holds\n"
         "  radiosity patches SCENE OUT.obj [--patches N]     voxel-simplify, write patches as a coloured mesh\n"
         "  radiosity bench simplify SCENE [--patches N] [--subdivide K]  the scene against its k x k subdivision\n"
         "  radiosity bench precompute SCENE [--counts 4000,8000,16000] [--solvers sweep,lu]\n"
         "                                                    seconds and peak memory of each stage; exact solvers side by side\n"
         "  radiosity bench formfactors SCENE [--patches N] [--rays R] [--seed S] [--threads T]\n"
         "                                                    time the form-factor stage, print row sums\n"
         "  radiosity bench compression SCENE [--patches N] [--bounces K|inf] [--preset paper] [--shift NATS]\n"
         "                  [--outliers K] [--order none|morton|similarity] [--encoder own|stb|squish]\n"
         "                                                    sizes and errors of the compressed transport\n"
         "  radiosity precompute SCENE OUT.radz [--patches N] [--bounces K|inf] [--seed S] [--preset paper]\n"
         "                  [--shift NATS] [--outliers K] [--order ...] [--encoder ...] [--rays R]\n"
         "                  [--transfer gather|patches] [--gather-cells C] [--gather-rays R] [--gather-bounces K]\n"
         "                  [--method prt [--sh-order 1..4] [--prt-bounces K]]\n"
         "                                                    the whole precompute, written as a .radz file\n"
         "                                                    (--method prt: PRT's transfer vectors too, for render --method prt)\n"
         "  radiosity inspect FILE.radz                       header, fingerprint and section sizes\n"
         "  radiosity export-dds FILE.radz OUT.dds            the BC1 blocks as a standard DXT1 DDS texture\n"
         "  radiosity multiply FILE.radz X.f32 Y.f32          y = S x, x and y n x 3 little-endian floats (RADZ.md)\n"
         "  radiosity lookup FILE.radz Q.bin W.bin            the transfer lookup at (triangle, point, normal) queries (RADZ.md)\n"
         "  radiosity points SCENE COUNT Q.bin [--seed S]     random points on the scene's triangles as lookup queries\n"
         "  radiosity bench matvec SCENE [--patches N] [--gl osmesa|egl]\n"
         "                                                    per-frame S x: compressed CPU/GL, dense, classic\n"
         "  radiosity bench frame SCENE [--counts 1000,4000,8000] [--spp RUNS] [--size WxH]  one relight and the whole frame, part by part\n"
         "  radiosity bench views SCENE [--views N] [--view-seed S] [--spp N] [--light ...] [--sky R,G,B] [--pitch LO,HI] [--height H] [--cameras EX,EY,EZ,TX,TY,TZ;...] [--noise] [--pixel-gather N] [--gather-spacing K] [--gather-radius A] [--gather-window W] [--gather-emitters N] [--gather-near C] [--radz FILE] [--refs DIR] [--out DIR]\n"
         "                                                    random cameras on the scene's floors: each view's error against the path tracer\n"
         "  radiosity bench transfer SCENE [--counts ...] [--light ...] [--sky R,G,B] [--spp N] [--image-spp N]\n"
         "                                                    the energy audit: where light goes missing, against the path tracer\n"
         "  radiosity bench stability [--spp N]               where methods fail: albedo, thin wall, patch counts\n"
         "SCENE is .obj (+.mtl), .gltf or .glb. --patches 0 (default) picks the count from the scene.\n";
}

}  // namespace radiosity::cli
