// main.cpp - the radiosity command line: parses arguments, runs stages from radiosity.hpp, prints
// figures. Every failure ends here as one "radiosity: error: ..." line and exit status 1.
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "radiosity.hpp"
#include "gl/passes.hpp"
#include "linalg.hpp"
#include "progress.hpp"
#include "visibility.hpp"

namespace {

using namespace radiosity;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

const char* kUsage =
    "usage:\n"
    "  radiosity SCENE OUT.(png|exr) [render options] [precompute options] [--radz FILE]\n"
    "                                                    precompute (or reuse --radz) and render\n"
    "  radiosity render SCENE FILE.radz OUT.(png|exr) [render options]\n"
    "render options: --light point:X,Y,Z:R,G,B | spot:X,Y,Z:DX,DY,DZ:R,G,B[:OUTER[:INNER]] |\n"
    "                directional:DX,DY,DZ:R,G,B (repeatable; degrees; see README for units)\n"
    "                --camera EX,EY,EZ,TX,TY,TZ --fov DEGREES --size WxH --exposure EV\n"
    "                --gl osmesa|egl --matvec cpu|gl --bake OUT.glb --stats FILE.json --quiet\n"
    "                --method radiosity|dense|classic|pathtrace|lpv|vpl [--bounces K] [--spp N] [--seed S]\n"
    "                (--matvec gl also runs classic's bounces in the GL pass)\n"
    "                lpv: [--lpv-grid G] [--lpv-iterations N] [--lpv-rsm R] [--lpv-occlusion 0|1] [--emitter-samples K]\n"
    "                vpl: [--vpls PATHS] [--vpl-clamp D] [--spp N]\n"
    "  radiosity diff IMAGE REFERENCE [--cap C]           relative RMSE, full resolution and 8x8 blocks\n"
    "  radiosity compare SCENE --out DIR [--reference FILE.exr] [--max-spp N] [--counts A,B,C] [--baselines 0|1]\n"
    "                  [render options]\n"
    "                                                    every method vs the reference: CSV, chart, contact sheet\n"
    "  radiosity info SCENE                              load a scene and print what it holds\n"
    "  radiosity patches SCENE OUT.obj [--patches N]     voxel-simplify, write patches as a coloured mesh\n"
    "  radiosity bench formfactors SCENE [--patches N] [--rays R] [--seed S] [--threads T]\n"
    "                                                    time the form-factor stage, print row sums\n"
    "  radiosity bench compression SCENE [--patches N] [--bounces K|inf] [--preset paper] [--shift NATS]\n"
    "                  [--outliers K] [--order none|morton|similarity] [--encoder own|stb|squish]\n"
    "                                                    sizes and errors of the compressed transport\n"
    "  radiosity precompute SCENE OUT.radz [--patches N] [--bounces K|inf] [--seed S] [--preset paper]\n"
    "                  [--shift NATS] [--outliers K] [--order ...] [--encoder ...] [--rays R]\n"
    "                                                    the whole precompute, written as a .radz file\n"
    "  radiosity inspect FILE.radz                       header, fingerprint and section sizes\n"
    "  radiosity export-dds FILE.radz OUT.dds            the BC1 blocks as a standard DXT1 DDS texture\n"
    "  radiosity bench matvec SCENE [--patches N] [--gl osmesa|egl]\n"
    "  radiosity bench stability [--spp N]                 where methods fail: albedo, thin wall, patch counts\n"
    "                                                    per-frame S x: compressed CPU/GL, dense, classic\n"
    "SCENE is .obj (+.mtl), .gltf or .glb. --patches 0 (default) picks the count from the scene.\n";

// Positional arguments and --key value options; flags listed in `flags` take no value.
struct Args {
  std::vector<std::string> positional;
  std::map<std::string, std::string> options;

  Args(int argc, char** argv, const std::vector<std::string>& allowed, const std::vector<std::string>& flags = {}) {
    for (int i = 0; i < argc; ++i) {
      std::string a = argv[i];
      if (a.rfind("--", 0) != 0) {
        positional.push_back(a);
        continue;
      }
      std::string key = a.substr(2);
      if (std::find(allowed.begin(), allowed.end(), key) == allowed.end())
        throw Error("unknown option '" + a + "'");
      if (std::find(flags.begin(), flags.end(), key) != flags.end()) {
        options[key] = "1";
        continue;
      }
      if (i + 1 >= argc) throw Error("option '" + a + "' needs a value");
      options[key] = argv[++i];
    }
  }
  bool has(const std::string& key) const { return options.count(key) != 0; }
  // A whole number within [lo, hi]; anything else is an error naming the option.
  uint64_t integer(const std::string& key, uint64_t fallback, uint64_t lo, uint64_t hi) const {
    auto it = options.find(key);
    if (it == options.end()) return fallback;
    const std::string& s = it->second;
    char* end = nullptr;
    unsigned long long v = std::strtoull(s.c_str(), &end, 10);
    if (s.empty() || s[0] == '-' || *end != '\0' || v < lo || v > hi)
      throw Error("--" + key + " must be a whole number in [" + std::to_string(lo) + ", " + std::to_string(hi) +
                  "], got '" + s + "'");
    return v;
  }
};

void print_warnings(const Scene& scene) {
  for (const std::string& w : scene.warnings) std::fprintf(stderr, "radiosity: warning: %s\n", w.c_str());
}

SimplifyOptions simplify_options(const Args& args) {
  SimplifyOptions o;
  o.patch_budget = uint32_t(args.integer("patches", 0, 0, 1u << 20));
  o.seed = args.integer("seed", 1, 0, UINT64_MAX);
  return o;
}

int cmd_info(const Args& args) {
  if (args.positional.size() != 1) throw Error("info needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  size_t emitters = 0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t)
    emitters += glm::any(glm::greaterThan(scene.materials[scene.triangle_material[t]].emission, glm::vec3(0.0f)));
  const Bounds& b = scene.bounds;
  std::printf("scene      %s\n", scene.source.c_str());
  std::printf("vertices   %zu\ntriangles  %zu (%zu emissive)\nmaterials  %zu\ngroups     %zu\n", scene.positions.size(),
              scene.triangle_count(), emitters, scene.materials.size(), scene.groups.size());
  std::printf("lights     %zu\ncameras    %zu\narea       %.6g\n", scene.lights.size(), scene.cameras.size(),
              scene.total_area());
  std::printf("bounds     (%g, %g, %g) - (%g, %g, %g)\n", b.lo.x, b.lo.y, b.lo.z, b.hi.x, b.hi.y, b.hi.z);
  return 0;
}

int cmd_patches(const Args& args) {
  if (args.positional.size() != 2) throw Error("patches needs SCENE OUT.obj");
  auto t0 = Clock::now();
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  double t_load = seconds_since(t0);
  auto t1 = Clock::now();
  Patches patches = simplify(scene, simplify_options(args));
  double t_simplify = seconds_since(t1);
  write_patches_obj(patches, args.positional[1]);
  std::printf("patches %zu (cell %.4g, grid %dx%dx%d) from %zu triangles\n", patches.size(), patches.grid.cell,
              patches.grid.dims.x, patches.grid.dims.y, patches.grid.dims.z, scene.triangle_count());
  std::printf("load %.3f s, simplify %.3f s\nwrote %s\n", t_load, t_simplify, args.positional[1].c_str());
  return 0;
}

int cmd_bench_formfactors(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench formfactors needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  auto t0 = Clock::now();
  Patches patches = simplify(scene, simplify_options(args));
  double t_simplify = seconds_since(t0);
  auto t1 = Clock::now();
  RayScene rays(scene);
  double t_bvh = seconds_since(t1);
  FormFactorOptions o;
  o.rays_per_patch = uint32_t(args.integer("rays", 0, 0, 1u << 24));
  o.seed = args.integer("seed", 1, 0, UINT64_MAX);
  o.progress = isatty(2);
  auto t2 = Clock::now();
  FormFactors f = form_factors(patches, rays, o);
  double t_ff = seconds_since(t2);
  double lo = INFINITY, hi = 0.0, mean = 0.0;
  for (uint32_t i = 0; i < f.n; ++i) {
    double s = 0.0;
    for (uint32_t j = 0; j < f.n; ++j) s += f(i, j);
    lo = std::min(lo, s), hi = std::max(hi, s), mean += s / f.n;
  }
  std::printf("scene        %s (%zu triangles)\n", scene.source.c_str(), scene.triangle_count());
  std::printf("threads      %d\n", tbb::this_task_arena::max_concurrency());
  std::printf("patches      %u\n", f.n);
  std::printf("rays         %llu (%llu per patch, %.2f%% hit back faces)\n", (unsigned long long)f.rays,
              (unsigned long long)(f.rays / std::max(1u, f.n)), 100.0 * double(f.rays_back) / double(f.rays));
  std::printf("seconds      simplify %.3f, bvh %.3f, form factors %.3f\n", t_simplify, t_bvh, t_ff);
  std::printf("rays/s       %.3g\n", double(f.rays) / t_ff);
  std::printf("row sums     min %.4f mean %.4f max %.4f\n", lo, mean, hi);
  return 0;
}

uint32_t bounces_option(const Args& args) {
  auto it = args.options.find("bounces");
  if (it == args.options.end() || it->second == "inf") return 0;
  return uint32_t(args.integer("bounces", 0, 1, 1u << 16));
}

CompressOptions compress_options(const Args& args) {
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

// Whether p lies inside a closed object: most of 26 rays from it first reach the back of a surface.
bool inside_closed_geometry(const RayScene& rays, glm::vec3 p) {
  std::vector<Ray> r;
  for (int x = -1; x <= 1; ++x)
    for (int y = -1; y <= 1; ++y)
      for (int z = -1; z <= 1; ++z)
        if (x || y || z) r.push_back(Ray{p, glm::vec3(x, y, z), 0.0f, 1e30f});
  std::vector<Hit> h(r.size());
  rays.intersect(r, h);
  int back = 0;
  for (const Hit& hit : h) back += hit.triangle != UINT32_MAX && !hit.front;
  return back * 2 > int(h.size());
}

int cmd_bench_compression(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench compression needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const CompressOptions chosen = compress_options(args);
  auto t0 = Clock::now();
  Patches patches = simplify(scene, simplify_options(args));
  const double t_simplify = seconds_since(t0);
  RayScene rays(scene);
  FormFactorOptions fo;
  fo.seed = args.integer("seed", 1, 0, UINT64_MAX);
  fo.progress = isatty(2);
  auto t1 = Clock::now();
  FormFactors f = form_factors(patches, rays, fo);
  const double t_ff = seconds_since(t1);
  TransportOptions to;
  to.bounces = bounces_option(args);
  Transport t = transport(f, patches, to);
  const uint32_t n = t.n;

  // Incident light: the scene's own emitters, and point lights at four places inside the bounds.
  std::vector<std::pair<std::string, std::vector<glm::vec3>>> inputs;
  inputs.push_back({"emitters", direct_from_emitters(f, patches)});
  const Bounds& b = scene.bounds;
  // Candidate places (fractions of the bounds), keeping the first four that lie in open space: a
  // light inside a closed object (the Cornell tall box spans (0.25, 0.5, 0.3)) lights nothing visible.
  const glm::vec3 spots[] = {{0.5f, 0.85f, 0.5f}, {0.15f, 0.7f, 0.8f}, {0.85f, 0.4f, 0.2f}, {0.5f, 0.5f, 0.9f},
                             {0.25f, 0.5f, 0.3f}, {0.75f, 0.3f, 0.7f}, {0.3f, 0.3f, 0.9f}, {0.7f, 0.8f, 0.3f}};
  int placed = 0;
  for (const glm::vec3& s : spots) {
    if (placed == 4) break;
    Light l;
    l.position = b.lo + s * b.extent();
    if (inside_closed_geometry(rays, l.position)) continue;
    ++placed;
    l.intensity = glm::vec3(1.0f);
    char name[64];
    std::snprintf(name, sizeof name, "point (%.2f,%.2f,%.2f)", l.position.x, l.position.y, l.position.z);
    inputs.push_back({name, direct_from_lights(patches, rays, std::span<const Light>(&l, 1))});
  }
  std::vector<std::vector<glm::vec3>> exact;
  for (auto& [name, x] : inputs) {
    exact.emplace_back(n);
    multiply_dense(t, x, exact.back());
  }
  auto errors = [&](const CompressedTransport& c, double* emit, double* lights_mean, double* lights_max) {
    std::vector<glm::vec3> y(n);
    *lights_mean = 0.0, *lights_max = 0.0;
    for (size_t k = 0; k < inputs.size(); ++k) {
      multiply(c, inputs[k].second, y);
      const double e = patch_error(patches, exact[k], y);
      if (k == 0) *emit = e;
      else *lights_mean += e / double(inputs.size() - 1), *lights_max = std::max(*lights_max, e);
    }
  };

  std::printf("scene         %s (%zu triangles)\n", scene.source.c_str(), scene.triangle_count());
  std::printf("patches       %u, bounces %s\n", n, t.bounces ? std::to_string(t.bounces).c_str() : "inf");
  std::printf("spectral radius of F diag(albedo)  R %.4f  G %.4f  B %.4f\n", t.spectral_radius[0], t.spectral_radius[1], t.spectral_radius[2]);
  std::printf("seconds       simplify %.3f, form factors %.3f, transport %.3f (%.1f GFLOP, %.1f GFLOP/s, %d BLAS threads)\n",
              t_simplify, t_ff, t.seconds, t.gflop, t.gflop / t.seconds, radiosity::linalg::threads());
  const double elems = double(n) * n;
  std::printf("bytes         F (float) %.0f, S (float, 3 channels) %.0f\n", elems * 4, elems * 12);

  auto report = [&](const char* label, const CompressOptions& o) {
    CompressedTransport c = compress(t, patches, o);
    double emit = 0.0, lmean = 0.0, lmax = 0.0;
    errors(c, &emit, &lmean, &lmax);
    std::printf("%-22s order %-10s encoder %-6s shift %4.1f outliers/row %4u | blocks %8zu B, outliers %8zu B, perm %6zu B, scales %6zu B = %.3f bits/element"
                " | BC1 RMSE %.3f codes | indirect error: emitters %.4f, point lights mean %.4f max %.4f"
                " | s: log %.2f order %.2f encode %.2f\n",
                label, order_name(o.order), encoder_name(o.encoder), o.shift, c.outliers_per_row, c.block_bytes(), c.outlier_bytes(),
                c.permutation_bytes(), c.row_scale_bytes(), c.bits_per_element(), c.bc1_rmse, emit, lmean, lmax, c.seconds_log, c.seconds_order, c.seconds_encode);
    for (size_t k = 1; k < inputs.size() && std::string(label) == "chosen"; ++k) {
      std::vector<glm::vec3> y(n);
      multiply(c, inputs[k].second, y);
      std::printf("    %-34s error %.4f\n", inputs[k].first.c_str(), patch_error(patches, exact[k], y));
    }
    return c;
  };
  CompressedTransport chosen_c = report("chosen", chosen);
  // The same settings with each reordering, and with each encoder (texel rate over the encode step).
  for (Order ord : {Order::kNone, Order::kMorton, Order::kSimilarity}) {
    if (ord == chosen.order) continue;
    CompressOptions o = chosen;
    o.order = ord;
    report("  other order", o);
  }
  for (Encoder enc : {Encoder::kOwn, Encoder::kStb, Encoder::kSquish}) {
    CompressOptions o = chosen;
    o.encoder = enc;
    CompressedTransport c = enc == chosen.encoder ? chosen_c : compress(t, patches, o);
    size_t three = 0;
    for (uint64_t blk : c.blocks) three += (blk & 0xFFFF) <= (blk >> 16 & 0xFFFF);
    std::printf("encoder %-6s BC1 RMSE %.3f codes, %.1f Mtexel/s, %zu of %zu blocks in 3-colour mode\n", encoder_name(enc), c.bc1_rmse,
                double(c.padded) * c.padded / c.seconds_encode * 1e-6, three, c.blocks.size());
  }
  if (!args.has("preset")) report("preset paper", CompressOptions::paper());
  return 0;
}

int cmd_inspect(const Args& args) {
  if (args.positional.size() != 1) throw Error("inspect needs FILE.radz");
  const std::string& path = args.positional[0];
  const Precomputed d = read_radz(path);  // validates everything first
  const CompressedTransport& t = d.transport;
  const Fingerprint& f = d.fingerprint;
  std::printf("file          %s (.radz version 1)\n", path.c_str());
  std::printf("patches       %u (texture %u x %u), bounces %s, samples per patch %u\n", t.n, t.padded, t.padded,
              t.bounces ? std::to_string(t.bounces).c_str() : "inf", d.patches.sample_begin[1]);
  std::printf("log scale     max %.6g %.6g %.6g, shift %g %g %g nats\n", t.max[0], t.max[1], t.max[2], t.shift[0], t.shift[1], t.shift[2]);
  std::printf("outliers      %zu (rule: largest %u of each row), order %s, encoder %s\n", t.outlier_col.size(), t.outliers_per_row,
              order_name(t.order), encoder_name(t.encoder));
  std::printf("fingerprint   scene %016llx settings %016llx\n", (unsigned long long)f.scene, (unsigned long long)f.settings);
  std::printf("size          %.3f bits per matrix element\n", t.bits_per_element());
  std::printf("sections\n");
  for (const RadzSection& s : radz_sections(path))
    std::printf("  %s  offset %10llu  size %10llu  crc32 %08x\n", s.tag.c_str(), (unsigned long long)s.offset,
                (unsigned long long)s.size, s.crc);
  return 0;
}

int cmd_export_dds(const Args& args) {
  if (args.positional.size() != 2) throw Error("export-dds needs FILE.radz OUT.dds");
  const Precomputed d = read_radz(args.positional[0]);
  write_dds(args.positional[1], d.transport);
  std::printf("wrote %s (%u x %u DXT1)\n", args.positional[1].c_str(), d.transport.padded, d.transport.padded);
  return 0;
}

// ---- rendering ----

std::vector<float> numbers(const std::string& text, size_t count, const std::string& what) {
  std::vector<float> out;
  size_t at = 0;
  while (at <= text.size()) {
    size_t comma = text.find(',', at);
    const std::string token = text.substr(at, comma == std::string::npos ? std::string::npos : comma - at);
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    if (token.empty() || *end != '\0' || !std::isfinite(v)) throw Error(what + ": '" + token + "' is not a number");
    out.push_back(float(v));
    if (comma == std::string::npos) break;
    at = comma + 1;
  }
  if (out.size() != count) throw Error(what + " needs " + std::to_string(count) + " comma-separated numbers, got '" + text + "'");
  return out;
}

glm::vec3 vec3_of(const std::vector<float>& v, size_t at = 0) { return {v[at], v[at + 1], v[at + 2]}; }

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

struct Stats {
  std::vector<std::pair<std::string, double>> seconds;
  std::vector<std::pair<std::string, double>> bytes;
  void time(const std::string& k, double v) { seconds.push_back({k, v}); }
  void size(const std::string& k, double v) { bytes.push_back({k, v}); }
  void write(const std::string& path) const {
    std::string j = "{\n  \"seconds\": {";
    for (size_t i = 0; i < seconds.size(); ++i)
      j += (i ? ", " : "") + std::string("\"") + seconds[i].first + "\": " + std::to_string(seconds[i].second);
    j += "},\n  \"bytes\": {";
    for (size_t i = 0; i < bytes.size(); ++i)
      j += (i ? ", " : "") + std::string("\"") + bytes[i].first + "\": " + std::to_string(uint64_t(bytes[i].second));
    j += "}\n}\n";
    write_file_atomic(path, std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(j.data()), j.size()));
  }
};

struct RenderSettings {
  std::vector<Light> extra_lights;
  bool has_camera = false;
  Camera camera;
  int width = 512, height = 512;
  float exposure = 0.0f;
  gl::Backend backend = gl::Backend::kOsmesa;
  bool matvec_gl = false;
  std::string bake, stats;
  bool quiet = false;
  std::string method = "radiosity";  // radiosity | dense | classic | pathtrace | lpv | vpl
  uint32_t spp = 64;
  uint64_t seed = 1;
  // The per-frame baselines.
  gl::LpvOptions lpv;
  uint32_t emitter_samples = 16;  // LPV: the emitters as this many cosine lights (shadow maps, RSMs)
  VplOptions vpl;
};

RenderSettings render_settings(const Args& args, const std::vector<std::string>& lights) {
  RenderSettings r;
  for (const std::string& l : lights) r.extra_lights.push_back(parse_light(l));
  if (args.has("camera")) {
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
  } else {
    r.camera.yfov = glm::radians(39.6f);
  }
  if (args.has("size")) {
    const std::string& v = args.options.at("size");
    int w = 0, h = 0;
    char x = 0, extra = 0;
    if (std::sscanf(v.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || x != 'x' || w < 1 || h < 1 || w > 16384 || h > 16384)
      throw Error("--size must be WxH with 1 <= W, H <= 16384, got '" + v + "'");
    r.width = w, r.height = h;
  }
  if (args.has("exposure")) r.exposure = numbers(args.options.at("exposure"), 1, "--exposure")[0];
  if (args.has("gl")) {
    const std::string& v = args.options.at("gl");
    if (v == "osmesa") r.backend = gl::Backend::kOsmesa;
    else if (v == "egl") r.backend = gl::Backend::kEgl;
    else throw Error("--gl must be osmesa or egl, got '" + v + "'");
  }
  if (args.has("matvec")) {
    const std::string& v = args.options.at("matvec");
    if (v != "cpu" && v != "gl") throw Error("--matvec must be cpu or gl, got '" + v + "'");
    r.matvec_gl = v == "gl";
  }
  if (args.has("method")) {
    r.method = args.options.at("method");
    if (r.method != "radiosity" && r.method != "dense" && r.method != "classic" && r.method != "pathtrace" && r.method != "lpv" &&
        r.method != "vpl")
      throw Error("--method must be radiosity, dense, classic, pathtrace, lpv or vpl, got '" + r.method + "'");
  }
  r.spp = uint32_t(args.integer("spp", r.method == "vpl" ? 1 : 64, 1, 65536));
  r.seed = args.integer("seed", 1, 0, UINT64_MAX);
  r.lpv.grid = int(args.integer("lpv-grid", uint64_t(r.lpv.grid), 2, 128));
  r.lpv.iterations = int(args.integer("lpv-iterations", uint64_t(r.lpv.iterations), 0, 1024));
  r.lpv.rsm_size = int(args.integer("lpv-rsm", uint64_t(r.lpv.rsm_size), 4, 512));
  r.lpv.occlusion = args.integer("lpv-occlusion", 1, 0, 1) == 1;
  r.emitter_samples = uint32_t(args.integer("emitter-samples", r.emitter_samples, 1, gl::Runtime::kMaxLights));
  r.vpl.paths = uint32_t(args.integer("vpls", r.vpl.paths, 1, 1u << 20));
  if (args.has("vpl-clamp")) {
    r.vpl.clamp = numbers(args.options.at("vpl-clamp"), 1, "--vpl-clamp")[0];
    if (!(r.vpl.clamp >= 0.0f)) throw Error("--vpl-clamp must be a distance >= 0 (0: no clamping)");
  }
  r.vpl.spp = r.spp;
  r.vpl.seed = r.seed;
  if (args.has("bake")) r.bake = args.options.at("bake");
  if (args.has("stats")) r.stats = args.options.at("stats");
  r.quiet = args.has("quiet");
  return r;
}

// The camera: the scene's first, else --camera, else the bounds seen from +z (the Cornell boxes'
// open side) so that they fill the vertical field of view.
Camera choose_camera(const Scene& scene, const RenderSettings& r) {
  if (r.has_camera) return r.camera;
  if (!scene.cameras.empty()) return scene.cameras[0];
  Camera c = r.camera;
  const Bounds& b = scene.bounds;
  const glm::vec3 center = 0.5f * (b.lo + b.hi), e = b.extent();
  const float half = 0.5f * std::max(e.x, e.y) * 1.1f;
  c.target = center;
  c.eye = center + glm::vec3(0, 0, 0.5f * e.z + half / std::tan(0.5f * c.yfov));
  c.up = {0, 1, 0};
  return c;
}

// Precompute options shared by the one-shot command and `precompute`.
struct PrecomputeSettings {
  SimplifyOptions so;
  FormFactorOptions fo;
  TransportOptions to;
  CompressOptions co;
};

PrecomputeSettings precompute_settings(const Args& args) {
  PrecomputeSettings p;
  p.co = compress_options(args);
  p.to.bounces = bounces_option(args);
  p.so = simplify_options(args);
  p.fo.rays_per_patch = uint32_t(args.integer("rays", 0, 0, 1u << 24));
  p.fo.seed = p.so.seed;
  p.fo.progress = isatty(2);
  return p;
}

Precomputed run_precompute(const Scene& scene, const PrecomputeSettings& ps, Stats& stats, bool quiet) {
  Precomputed d;
  auto t0 = Clock::now();
  d.patches = simplify(scene, ps.so);
  stats.time("simplify", seconds_since(t0));
  auto t1 = Clock::now();
  RayScene rays(scene);
  const FormFactors f = form_factors(d.patches, rays, ps.fo);
  stats.time("form_factors", seconds_since(t1));
  auto t2 = Clock::now();
  const Transport t = transport(f, d.patches, ps.to);
  stats.time("transport", seconds_since(t2));
  auto t3 = Clock::now();
  d.transport = compress(t, d.patches, ps.co);
  stats.time("compress", seconds_since(t3));
  d.emitter_irradiance = direct_from_emitters(f, d.patches);
  d.fingerprint = make_fingerprint(scene, ps.so, ps.fo, ps.to, ps.co, d.transport.outliers_per_row);
  const double nn = double(d.patches.size()) * d.patches.size();
  stats.size("form_factors_float", nn * 4);
  stats.size("transport_float_3ch", nn * 12);
  stats.size("transport_compressed", double(d.transport.block_bytes() + d.transport.outlier_bytes() +
                                            d.transport.permutation_bytes() + d.transport.row_scale_bytes()));
  if (!quiet)
    std::printf("precompute: %zu patches, %.3f bits per matrix element, %.2f s\n", d.patches.size(),
                d.transport.bits_per_element(), seconds_since(t0));
  return d;
}

int cmd_precompute(const Args& args) {
  if (args.positional.size() != 2) throw Error("precompute needs SCENE OUT.radz");
  const std::string out = args.positional[1];
  if (out.size() < 5 || out.compare(out.size() - 5, 5, ".radz") != 0) throw Error("the output must end in .radz: '" + out + "'");
  const PrecomputeSettings ps = precompute_settings(args);
  Stats stats;
  const Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const Precomputed d = run_precompute(scene, ps, stats, /*quiet=*/true);
  write_radz(out, d);
  std::printf("patches %zu, bounces %s, %.3f bits per matrix element, BC1 RMSE %.3f codes\n", d.patches.size(),
              d.transport.bounces ? std::to_string(d.transport.bounces).c_str() : "inf", d.transport.bits_per_element(),
              d.transport.bc1_rmse);
  std::printf("seconds:");
  for (const auto& [k, v] : stats.seconds) std::printf(" %s %.3f", k.c_str(), v);
  std::printf("\nwrote %s\n", out.c_str());
  return 0;
}

// Indirect irradiance on the patches for the frame's direct irradiance x.
using IndirectFn = std::function<std::vector<glm::vec3>(const std::vector<glm::vec3>& x, gl::Runtime& rt)>;

int render_frame(const Scene& scene, const Precomputed& d, const RenderSettings& r, const std::string& out, Stats& stats,
                 const IndirectFn& indirect_of = nullptr) {
  {  // Fail on a bad output name before any work.
    std::string ext = std::filesystem::path(out).extension().string();
    for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    if (ext != ".png" && ext != ".exr") throw Error("the output must end in .png or .exr: '" + out + "'");
  }
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  auto t0 = Clock::now();
  auto ctx = gl::create_context(r.backend);
  gl::Runtime rt(*ctx, scene, d);
  stats.time("gl_setup", seconds_since(t0));
  // Per frame: shadow maps -> direct light on patches -> S x -> transfer and final image.
  auto t1 = Clock::now();
  rt.set_lights(lights);
  std::vector<glm::vec3> x = lights.empty() ? std::vector<glm::vec3>(d.patches.size(), glm::vec3(0.0f)) : rt.direct_light();
  stats.time("direct_light", seconds_since(t1));
  for (size_t i = 0; i < x.size(); ++i) x[i] += d.emitter_irradiance[i];
  auto t2 = Clock::now();
  std::vector<glm::vec3> indirect(x.size());
  if (indirect_of) indirect = indirect_of(x, rt);
  else if (r.matvec_gl) indirect = rt.multiply(x);
  else multiply(d.transport, x, indirect);
  stats.time(indirect_of ? "indirect" : r.matvec_gl ? "matvec_gl" : "matvec_cpu", seconds_since(t2));
  // What the transfer carries to each pixel: the emitters' direct light and all indirect light (the
  // lights' direct light is evaluated per pixel with the shadow maps instead).
  std::vector<glm::vec3> patch_light(x.size());
  for (size_t i = 0; i < x.size(); ++i) patch_light[i] = d.emitter_irradiance[i] + indirect[i];
  auto t3 = Clock::now();
  const Camera cam = choose_camera(scene, r);
  const gl::Image img = rt.render(cam, r.width, r.height, patch_light);
  stats.time("final_image", seconds_since(t3));
  write_image(out, img.width, img.height, img.rgb, r.exposure);
  if (!r.bake.empty()) {
    // Per corner: emission + albedo / pi (all patch irradiance, lights' direct light included).
    std::vector<glm::vec3> total(x.size());
    for (size_t i = 0; i < x.size(); ++i) total[i] = x[i] + indirect[i];
    std::vector<glm::vec3> corners(scene.triangle_count() * 3);
    for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
      const Material& m = scene.materials[scene.triangle_material[t]];
      const glm::vec3 n = glm::normalize(scene.cross(t));
      for (int k = 0; k < 3; ++k) {
        const Transfer w = transfer_weights(d.patches, scene.vertex(t, k), n);
        glm::vec3 e(0.0f);
        for (uint32_t q = 0; q < w.count; ++q) e += w.weight[q] * total[w.patch[q]];
        corners[3 * t + k] = m.emission + m.albedo * float(M_1_PI) * e;
      }
    }
    write_baked_glb(r.bake, scene, corners, r.exposure);
  }
  stats.size("image_rgb_float", double(img.rgb.size()) * 4);
  if (!r.stats.empty()) stats.write(r.stats);
  if (!r.quiet) {
    std::printf("rendered %s (%dx%d) with %zu light(s), %s, on %s\n", out.c_str(), img.width, img.height, lights.size(),
                r.method.c_str(), ctx->renderer().c_str());
    for (const auto& [k, v] : stats.seconds) std::printf("  %-14s %.3f s\n", k.c_str(), v);
  }
  return 0;
}

// Median seconds of `fn` over enough repetitions to fill about half a second (at least 5).
template <class Fn>
double median_seconds(Fn&& fn) {
  std::vector<double> t;
  auto start = Clock::now();
  while (t.size() < 5 || (seconds_since(start) < 0.5 && t.size() < 200)) {
    auto t0 = Clock::now();
    fn();
    t.push_back(seconds_since(t0));
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

int cmd_bench_matvec(const Args& args) {
  if (args.positional.size() != 1) throw Error("bench matvec needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  const PrecomputeSettings ps = precompute_settings(args);
  Patches patches = simplify(scene, ps.so);
  RayScene rays(scene);
  const FormFactors f = form_factors(patches, rays, ps.fo);
  const Transport t = transport(f, patches, ps.to);
  Precomputed d;
  d.patches = patches;
  d.transport = compress(t, patches, ps.co);
  d.emitter_irradiance = direct_from_emitters(f, patches);
  const uint32_t n = t.n;
  // A real frame's input: the scene's emitters plus a point light in the upper middle of the box.
  Light l;
  l.position = scene.bounds.lo + glm::vec3(0.5f, 0.8f, 0.5f) * scene.bounds.extent();
  l.intensity = glm::vec3(1.0f);
  std::vector<glm::vec3> x = direct_from_lights(patches, rays, std::span<const Light>(&l, 1)), y(n), exact(n);
  for (uint32_t i = 0; i < n; ++i) x[i] += d.emitter_irradiance[i];
  multiply_dense(t, x, exact);

  std::printf("scene        %s, %u patches, %d threads\n", scene.source.c_str(), n, tbb::this_task_arena::max_concurrency());
  const double t_cpu = median_seconds([&] { multiply(d.transport, x, y); });
  const double e_cpu = patch_error(patches, exact, y);
  const double t_dense = median_seconds([&] { multiply_dense(t, x, y); });
  auto ctx = gl::create_context(args.has("gl") && args.options.at("gl") == "egl" ? gl::Backend::kEgl : gl::Backend::kOsmesa);
  gl::Runtime rt(*ctx, scene, d);
  std::vector<glm::vec3> yg;
  const double t_gl = median_seconds([&] { yg = rt.multiply(x); });
  const double e_gl = patch_error(patches, exact, yg);
  double t_classic[3];
  const uint32_t ks[3] = {1, 4, 8};
  for (int k = 0; k < 3; ++k) t_classic[k] = median_seconds([&] { classic_bounces(f, patches, x, ks[k]); });
  const double t_classic_gl = median_seconds([&] { rt.classic_bounces(f, x, 8); });
  // Accuracy of 8 classical bounces against the exact solution (indirect part H - H1).
  std::vector<glm::vec3> h8 = classic_bounces(f, patches, x, 8);
  for (uint32_t i = 0; i < n; ++i) h8[i] -= x[i];
  const double e_classic8 = patch_error(patches, exact, h8);
  const double bytes_f = double(n) * n * 4, bytes_c = double(d.transport.block_bytes() + d.transport.outlier_bytes() +
                                                                  d.transport.permutation_bytes() + d.transport.row_scale_bytes());
  std::printf("per frame (median)               ms     error vs exact S   lighting data\n");
  std::printf("  compressed S x, CPU       %9.3f     %.4f           %.1f MB\n", 1e3 * t_cpu, e_cpu, bytes_c * 1e-6);
  std::printf("  compressed S x, GL        %9.3f     %.4f           (%s)\n", 1e3 * t_gl, e_gl, ctx->renderer().c_str());
  std::printf("  dense float S x           %9.3f     0                %.1f MB\n", 1e3 * t_dense, 3 * bytes_f * 1e-6);
  for (int k = 0; k < 3; ++k)
    std::printf("  classic, %u bounce(s), F   %9.3f     %s           %.1f MB\n", ks[k], 1e3 * t_classic[k],
                k == 2 ? (std::to_string(e_classic8).substr(0, 6)).c_str() : "  -   ", bytes_f * 1e-6);
  std::printf("  classic, 8 bounces, F, GL %9.3f\n", 1e3 * t_classic_gl);
  std::printf("ratios (same run): classic 8 bounces / compressed CPU = %.2f, classic 1 bounce / compressed CPU = %.2f,\n"
              "                   compressed GL / compressed CPU = %.2f, lighting memory classic F / compressed S = %.2f\n",
              t_classic[2] / t_cpu, t_classic[0] / t_cpu, t_gl / t_cpu, bytes_f / bytes_c);
  return 0;
}

int render_pathtrace(const Scene& scene, const RenderSettings& r, const std::string& out, Stats& stats) {
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  auto t0 = Clock::now();
  RayScene rays(scene);
  PathTraceOptions o;
  o.spp = r.spp;
  o.seed = r.seed;
  o.progress = isatty(2) && !r.quiet;
  const std::vector<float> img = path_trace(scene, rays, lights, choose_camera(scene, r), r.width, r.height, o);
  stats.time("path_trace", seconds_since(t0));
  write_image(out, r.width, r.height, img, r.exposure);
  if (!r.stats.empty()) stats.write(r.stats);
  if (!r.quiet) std::printf("path traced %s (%dx%d, %u spp) in %.2f s\n", out.c_str(), r.width, r.height, r.spp, seconds_since(t0));
  return 0;
}

// Instant radiosity: trace the light paths, then gather from every VPL per pixel (all on the CPU).
int render_vpl_method(const Scene& scene, const RenderSettings& r, const std::string& out, Stats& stats) {
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  RayScene rays(scene);
  auto t0 = Clock::now();
  const Vpls v = trace_vpls(scene, rays, lights, r.vpl);
  stats.time("trace_vpls", seconds_since(t0));
  auto t1 = Clock::now();
  const std::vector<float> img = render_vpl(scene, rays, v, choose_camera(scene, r), r.width, r.height, r.vpl);
  stats.time("gather", seconds_since(t1));
  write_image(out, r.width, r.height, img, r.exposure);
  if (!r.stats.empty()) stats.write(r.stats);
  if (!r.quiet)
    std::printf("rendered %s (%dx%d), instant radiosity: %zu direct lights, %zu VPLs (clamp %.3g), %u spp, %.2f s\n", out.c_str(), r.width,
                r.height, v.direct.size(), v.size(), v.clamp, r.vpl.spp, seconds_since(t0));
  return 0;
}

// The scene's lights for the LPV method: its punctual lights and the emitters as cosine lights.
std::vector<Light> lpv_lights(const Scene& scene, const RenderSettings& r) {
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  const std::vector<Light> samples = emitter_lights(scene, r.emitter_samples, r.seed);
  lights.insert(lights.end(), samples.begin(), samples.end());
  if (lights.size() > size_t(gl::Runtime::kMaxLights))
    throw Error("--method lpv: " + std::to_string(lights.size()) + " lights with the emitter samples, at most " +
                std::to_string(gl::Runtime::kMaxLights) + " (lower --emitter-samples)");
  return lights;
}

// Light propagation volumes: per frame, shadow maps and RSMs from the lights, injection,
// propagation; the final image's lookup in the GL pass.
int render_lpv_method(const Scene& scene, const RenderSettings& r, const std::string& out, Stats& stats) {
  const std::vector<Light> lights = lpv_lights(scene, r);
  auto t0 = Clock::now();
  auto ctx = gl::create_context(r.backend);
  const Precomputed none;
  gl::Runtime rt(*ctx, scene, none);
  rt.lpv_configure(r.lpv);
  stats.time("gl_setup", seconds_since(t0));
  auto t1 = Clock::now();
  rt.set_lights(lights);
  stats.time("shadow_maps", seconds_since(t1));
  auto t2 = Clock::now();
  rt.lpv_update();
  ctx->api().Finish();
  stats.time("lpv", seconds_since(t2));
  auto t3 = Clock::now();
  const gl::Image img = rt.render(choose_camera(scene, r), r.width, r.height, {});
  stats.time("final_image", seconds_since(t3));
  write_image(out, img.width, img.height, img.rgb, r.exposure);
  if (!r.stats.empty()) stats.write(r.stats);
  if (!r.quiet) {
    const glm::ivec3 d = rt.lpv_dims();
    std::printf("rendered %s (%dx%d), LPV %dx%dx%d cells, %d iterations, %zu lights, on %s\n", out.c_str(), img.width, img.height, d.x, d.y,
                d.z, r.lpv.iterations, lights.size(), ctx->renderer().c_str());
    for (const auto& [k, v] : stats.seconds) std::printf("  %-14s %.3f s\n", k.c_str(), v);
  }
  return 0;
}

int cmd_diff(const Args& args) {
  if (args.positional.size() != 2) throw Error("diff needs IMAGE REFERENCE");
  int w = 0, h = 0, rw = 0, rh = 0;
  const std::vector<float> a = read_image(args.positional[0], w, h), b = read_image(args.positional[1], rw, rh);
  if (w != rw || h != rh)
    throw Error("images differ in size: " + std::to_string(w) + "x" + std::to_string(h) + " vs " + std::to_string(rw) + "x" + std::to_string(rh));
  const float cap = args.has("cap") ? numbers(args.options.at("cap"), 1, "--cap")[0] : 1.0f;
  if (!(cap > 0.0f)) throw Error("--cap must be positive");
  const ImageError e = image_error(a, b, w, h, cap);
  std::printf("relative RMSE: full resolution %.4f, 8x8 blocks (capped at %g) %.4f\n", e.full, cap, e.blocks);
  return 0;
}

// --light may repeat: collect its values and hide them from Args.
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

// ---- radiosity compare: every method on one scene, error against the reference versus time ----

struct CompareRow {
  std::string method, series, param;
  uint32_t patches = 0;
  double frame_seconds = 0.0, precompute_seconds = 0.0, bytes = 0.0;
  ImageError error;
  std::string image;
};

std::string xml_escape(const std::string& s) {
  std::string o;
  for (char c : s) o += c == '<' ? "&lt;" : c == '>' ? "&gt;" : c == '&' ? "&amp;" : std::string(1, c);
  return o;
}

// RFC 4648 base64, to embed the contact sheet's images in its SVG.
std::string base64(const std::vector<uint8_t>& data) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (size_t i = 0; i < data.size(); i += 3) {
    const uint32_t v = uint32_t(data[i]) << 16 | (i + 1 < data.size() ? uint32_t(data[i + 1]) << 8 : 0) | (i + 2 < data.size() ? data[i + 2] : 0);
    out += t[v >> 18 & 63];
    out += t[v >> 12 & 63];
    out += i + 1 < data.size() ? t[v >> 6 & 63] : '=';
    out += i + 2 < data.size() ? t[v & 63] : '=';
  }
  return out;
}

void write_text(const std::string& path, const std::string& text) {
  write_file_atomic(path, std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(text.data()), text.size()));
}

// A PNG beside an SVG through rsvg-convert (librsvg), when it is installed.
bool svg_to_png(const std::string& svg, const std::string& png) {
  if (std::system("command -v rsvg-convert >/dev/null 2>&1") != 0) return false;
  const std::string cmd = "rsvg-convert -b white -o '" + png + "' '" + svg + "'";
  return std::system(cmd.c_str()) == 0;
}

// Error (8x8 blocks) against per-frame time, log-log, one polyline per series.
std::string error_chart(const std::vector<CompareRow>& rows, const std::string& title) {
  double tmin = INFINITY, tmax = 0.0, emin = INFINITY, emax = 0.0;
  for (const CompareRow& r : rows) {
    if (!(r.frame_seconds > 0.0) || !(r.error.blocks > 0.0)) continue;
    tmin = std::min(tmin, r.frame_seconds), tmax = std::max(tmax, r.frame_seconds);
    emin = std::min(emin, r.error.blocks), emax = std::max(emax, r.error.blocks);
  }
  const double lt0 = std::floor(std::log10(tmin)), lt1 = std::ceil(std::log10(tmax));
  const double le0 = std::floor(std::log10(emin)), le1 = std::ceil(std::log10(emax));
  const double W = 760, H = 520, L = 80, R = 220, T = 40, B = 60;
  auto X = [&](double t) { return L + (std::log10(t) - lt0) / std::max(lt1 - lt0, 1.0) * (W - L - R); };
  auto Y = [&](double e) { return H - B - (std::log10(e) - le0) / std::max(le1 - le0, 1.0) * (H - T - B); };
  std::string svg = "<svg xmlns='http://www.w3.org/2000/svg' width='" + std::to_string(int(W)) + "' height='" + std::to_string(int(H)) +
                    "' font-family='sans-serif' font-size='12'>\n";
  svg += "<text x='" + std::to_string(int(L)) + "' y='24' font-size='15'>" + xml_escape(title) + "</text>\n";
  char buf[256];
  for (double d = lt0; d <= lt1; d += 1.0) {
    std::snprintf(buf, sizeof buf, "<line x1='%.1f' y1='%.1f' x2='%.1f' y2='%.1f' stroke='#ddd'/><text x='%.1f' y='%.1f' text-anchor='middle'>1e%d s</text>\n",
                  X(std::pow(10, d)), T, X(std::pow(10, d)), H - B, X(std::pow(10, d)), H - B + 18, int(d));
    svg += buf;
  }
  for (double d = le0; d <= le1; d += 1.0) {
    std::snprintf(buf, sizeof buf, "<line x1='%.1f' y1='%.1f' x2='%.1f' y2='%.1f' stroke='#ddd'/><text x='%.1f' y='%.1f' text-anchor='end'>%g</text>\n",
                  L, Y(std::pow(10, d)), W - R, Y(std::pow(10, d)), L - 6, Y(std::pow(10, d)) + 4, std::pow(10, d));
    svg += buf;
  }
  std::snprintf(buf, sizeof buf, "<text x='%.1f' y='%.1f' text-anchor='middle'>per-frame lighting time (s)</text>\n", (L + W - R) / 2, H - 14);
  svg += buf;
  std::snprintf(buf, sizeof buf, "<text transform='translate(18,%.1f) rotate(-90)' text-anchor='middle'>relative RMSE, 8x8 blocks (capped at 1)</text>\n", (T + H - B) / 2);
  svg += buf;
  std::vector<std::string> series;
  for (const CompareRow& r : rows)
    if (std::find(series.begin(), series.end(), r.series) == series.end()) series.push_back(r.series);
  const char* colours[] = {"#000000", "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f"};
  for (size_t k = 0; k < series.size(); ++k) {
    std::vector<const CompareRow*> pts;
    for (const CompareRow& r : rows)
      if (r.series == series[k] && r.frame_seconds > 0.0 && r.error.blocks > 0.0) pts.push_back(&r);
    std::sort(pts.begin(), pts.end(), [](auto a, auto b) { return a->frame_seconds < b->frame_seconds; });
    const char* c = colours[k % 10];
    std::string line;
    for (const CompareRow* r : pts) {
      std::snprintf(buf, sizeof buf, "%.1f,%.1f ", X(r->frame_seconds), Y(r->error.blocks));
      line += buf;
    }
    svg += "<polyline fill='none' stroke='" + std::string(c) + "' stroke-width='1.5' points='" + line + "'/>\n";
    for (const CompareRow* r : pts) {
      std::snprintf(buf, sizeof buf, "<circle cx='%.1f' cy='%.1f' r='3' fill='%s'><title>%s %s: %.4f</title></circle>\n", X(r->frame_seconds),
                    Y(r->error.blocks), c, xml_escape(r->series).c_str(), xml_escape(r->param).c_str(), r->error.blocks);
      svg += buf;
    }
    std::snprintf(buf, sizeof buf, "<rect x='%.1f' y='%.1f' width='12' height='3' fill='%s'/><text x='%.1f' y='%.1f'>%s</text>\n", W - R + 16,
                  T + 18.0 * k + 6, c, W - R + 34, T + 18.0 * k + 11, xml_escape(series[k]).c_str());
    svg += buf;
  }
  return svg + "</svg>\n";
}

// The images in a grid, each with its method and errors; images embedded as PNG data.
std::string contact_sheet(const std::vector<CompareRow>& rows, const std::string& dir, int w, int h) {
  const int cols = 6, cw = std::max(w, 150) + 10, ch = h + 44;
  const int n = int(rows.size()) + 1;
  const int H = ((n + cols - 1) / cols) * ch + 10;
  std::string svg = "<svg xmlns='http://www.w3.org/2000/svg' xmlns:xlink='http://www.w3.org/1999/xlink' width='" + std::to_string(cols * cw + 10) +
                    "' height='" + std::to_string(H) + "' font-family='sans-serif' font-size='11'>\n";
  auto cell = [&](int k, const std::string& image, const std::string& l1, const std::string& l2) {
    const int x = 10 + (k % cols) * cw, y = 10 + (k / cols) * ch;
    std::ifstream in(dir + "/" + image, std::ios::binary);
    const std::vector<uint8_t> png((std::istreambuf_iterator<char>(in)), {});
    svg += "<image x='" + std::to_string(x) + "' y='" + std::to_string(y) + "' width='" + std::to_string(w) + "' height='" + std::to_string(h) +
           "' xlink:href='data:image/png;base64," + base64(png) + "'/>\n";
    svg += "<text x='" + std::to_string(x) + "' y='" + std::to_string(y + h + 14) + "'>" + xml_escape(l1) + "</text>\n";
    svg += "<text x='" + std::to_string(x) + "' y='" + std::to_string(y + h + 28) + "'>" + xml_escape(l2) + "</text>\n";
  };
  cell(0, "reference.png", "reference", "path tracer");
  char buf[128];
  for (size_t k = 0; k < rows.size(); ++k) {
    std::snprintf(buf, sizeof buf, "err %.3f / %.3f, %.3g s", rows[k].error.blocks, rows[k].error.full, rows[k].frame_seconds);
    cell(int(k) + 1, rows[k].image, rows[k].series + " " + rows[k].param, buf);
  }
  return svg + "</svg>\n";
}

int cmd_compare(int argc, char** argv) {
  std::vector<std::string> lights_args = take_lights(argc, argv);
  std::vector<std::string> allowed = {"out", "reference", "max-spp", "counts", "light", "camera", "fov", "size", "exposure", "gl", "quiet", "seed",
                                      "baselines"};
  const Args args(argc, argv, allowed, {"quiet"});
  // --baselines 0 leaves out LPV and VPL (their series take a minute).
  const bool skip_baselines = args.integer("baselines", 1, 0, 1) == 0;
  const std::vector<std::pair<int, int>> lpv_configs = {{16, 8}, {16, 16}, {16, 32}, {32, 16}, {32, 32}, {32, 64}};
  const std::vector<uint32_t> vpl_paths = {16, 64, 256, 1024};
  if (args.positional.size() != 1 || !args.has("out")) throw Error("compare needs SCENE --out DIR");
  RenderSettings r = render_settings(args, lights_args);
  if (!args.has("size")) r.width = r.height = 128;
  const uint32_t max_spp = uint32_t(args.integer("max-spp", 4096, 2, 65536));
  std::vector<uint32_t> counts = {500, 1500, 3000};
  if (args.has("counts")) {
    counts.clear();
    for (float v : numbers(args.options.at("counts"), size_t(std::count(args.options.at("counts").begin(), args.options.at("counts").end(), ',') + 1), "--counts")) {
      if (!(v >= 4 && v <= 20000) || v != std::floor(v)) throw Error("--counts takes whole patch counts in [4, 20000]");
      counts.push_back(uint32_t(v));
    }
  }
  const std::string dir = args.options.at("out");
  std::filesystem::create_directories(dir);
  const Scene scene = load_scene(args.positional[0]);
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  const Camera cam = choose_camera(scene, r);
  const RayScene rays(scene);
  const int w = r.width, h = r.height;
  const int pt_runs = int(std::log2(double(max_spp))) + (args.has("reference") ? 1 : 0);
  Progress progress("compare", uint64_t(pt_runs + 1 + counts.size() * 11 + (skip_baselines ? 0 : lpv_configs.size() + vpl_paths.size())),
                    isatty(2) && !r.quiet);
  auto save = [&](const std::string& name, const std::vector<float>& img) {
    write_image(dir + "/" + name + ".png", w, h, img, r.exposure);
    return name + ".png";
  };

  // The reference: the path tracer at the most samples, or a given image.
  std::vector<float> reference;
  PathTraceOptions po;
  po.seed = r.seed;
  if (args.has("reference")) {
    int rw = 0, rh = 0;
    reference = read_image(args.options.at("reference"), rw, rh);
    if (rw != w || rh != h) throw Error("--reference is " + std::to_string(rw) + "x" + std::to_string(rh) + ", the images are " +
                                        std::to_string(w) + "x" + std::to_string(h) + " (use --size)");
  } else {
    po.spp = max_spp;
    po.seed = r.seed + 1000;  // independent of the series below
    reference = path_trace(scene, rays, lights, cam, w, h, po);
    po.seed = r.seed;
  }
  progress.advance();
  write_image(dir + "/reference.exr", w, h, reference, 0.0f);
  save("reference", reference);

  std::vector<CompareRow> rows;
  const uint32_t last_spp = args.has("reference") ? max_spp : max_spp / 2;
  for (uint32_t spp = 1; spp <= last_spp; spp *= 2) {
    po.spp = spp;
    auto t0 = Clock::now();
    const std::vector<float> img = path_trace(scene, rays, lights, cam, w, h, po);
    CompareRow row;
    row.method = "pathtrace", row.series = "path tracer", row.param = "spp " + std::to_string(spp);
    row.frame_seconds = seconds_since(t0);
    row.error = image_error(img, reference, w, h);
    row.image = save("pathtrace-spp" + std::to_string(spp), img);
    rows.push_back(row);
    progress.advance();
  }

  auto ctx = gl::create_context(r.backend);
  for (uint32_t budget : counts) {
    SimplifyOptions so;
    so.patch_budget = budget;
    so.seed = r.seed;
    auto t0 = Clock::now();
    Precomputed d;
    d.patches = simplify(scene, so);
    FormFactorOptions fo;
    fo.seed = r.seed;
    const FormFactors f = form_factors(d.patches, rays, fo);
    const double t_ff = seconds_since(t0);
    auto t1 = Clock::now();
    const Transport t = transport(f, d.patches, {});
    const double t_transport = seconds_since(t1);
    d.emitter_irradiance = direct_from_emitters(f, d.patches);
    const uint32_t n = uint32_t(d.patches.size());
    gl::Runtime rt(*ctx, scene, d);
    std::vector<glm::vec3> x;
    // Per frame: the lights' shadow maps and their direct light on the patches.
    const double t_direct = median_seconds([&] {
      rt.set_lights(lights);
      x = lights.empty() ? std::vector<glm::vec3>(n, glm::vec3(0.0f)) : rt.direct_light();
    });
    for (uint32_t i = 0; i < n; ++i) x[i] += d.emitter_irradiance[i];
    const double nn = double(n) * n;
    auto add = [&](const std::string& method, const std::string& series, const std::string& param, double precompute, double bytes,
                   const std::function<std::vector<glm::vec3>()>& indirect) {
      std::vector<glm::vec3> y;
      const double t_indirect = median_seconds([&] { y = indirect(); });
      std::vector<glm::vec3> patch_light(n);
      for (uint32_t i = 0; i < n; ++i) patch_light[i] = d.emitter_irradiance[i] + y[i];
      const gl::Image img = rt.render(cam, w, h, patch_light);
      CompareRow row;
      row.method = method, row.series = series, row.param = param;
      row.patches = n;
      row.frame_seconds = t_direct + t_indirect;
      row.precompute_seconds = precompute;
      row.bytes = bytes;
      row.error = image_error(img.rgb, reference, w, h);
      std::string name;
      for (char c : series + " " + param) name += std::isalnum(static_cast<unsigned char>(c)) ? c : '-';
      row.image = save(name, img.rgb);
      rows.push_back(row);
      progress.advance();
    };
    for (uint32_t k = 1; k <= 8; ++k)
      add("classic", "classic n=" + std::to_string(n), "K=" + std::to_string(k), t_ff, nn * 4, [&] {
        std::vector<glm::vec3> hk = classic_bounces(f, d.patches, x, k);
        for (uint32_t i = 0; i < n; ++i) hk[i] -= x[i];
        return hk;
      });
    add("dense", "dense float S", "n=" + std::to_string(n), t_ff + t_transport, nn * 12, [&] {
      std::vector<glm::vec3> y(n);
      multiply_dense(t, x, y);
      return y;
    });
    for (Order order : {Order::kSimilarity, Order::kNone}) {
      CompressOptions co;
      co.order = order;
      auto t2 = Clock::now();
      const CompressedTransport c = compress(t, d.patches, co);
      const double t_compress = seconds_since(t2);
      const double bytes = double(c.block_bytes() + c.outlier_bytes() + c.permutation_bytes() + c.row_scale_bytes());
      add("radiosity", order == Order::kNone ? "compressed (no reordering)" : "compressed (default)", "n=" + std::to_string(n),
          t_ff + t_transport + t_compress, bytes, [&] {
            std::vector<glm::vec3> y(n);
            multiply(c, x, y);
            return y;
          });
    }
  }

  // The per-frame baselines (nothing precomputed; all the lighting is per frame). LPV: a Runtime
  // without patches, the emitters as 16 cosine lights; frame = shadow maps + RSMs, injection and
  // propagation. VPL: frame = tracing the light paths + gathering at every pixel.
  if (!skip_baselines) {
    const Precomputed none;
    gl::Runtime lrt(*ctx, scene, none);
    const std::vector<Light> llights = lpv_lights(scene, r);
    for (const auto& [grid, iterations] : lpv_configs) {
      gl::LpvOptions lo;
      lo.grid = grid, lo.iterations = iterations;
      lrt.lpv_configure(lo);
      const double t = median_seconds([&] {
        lrt.set_lights(llights);
        lrt.lpv_update();
        ctx->api().Finish();
      });
      const gl::Image img = lrt.render(cam, w, h, {});
      const glm::ivec3 d = lrt.lpv_dims();
      CompareRow row;
      row.method = "lpv", row.series = "LPV " + std::to_string(grid) + "^3", row.param = "iterations " + std::to_string(iterations);
      row.frame_seconds = t;
      // Three grids (two for the steps, the accumulated one) of 3 x 4 floats per cell, and the
      // geometry volume's 4 floats per corner.
      row.bytes = double(d.x) * d.y * d.z * 3 * 48 + double(d.x + 1) * (d.y + 1) * (d.z + 1) * 16;
      row.error = image_error(img.rgb, reference, w, h);
      row.image = save("lpv-" + std::to_string(grid) + "-it" + std::to_string(iterations), img.rgb);
      rows.push_back(row);
      progress.advance();
    }
    for (uint32_t paths : vpl_paths) {
      VplOptions vo;
      vo.paths = paths;
      vo.seed = r.seed;
      std::vector<float> img;
      size_t count = 0;
      const double t = median_seconds([&] {
        const Vpls v = trace_vpls(scene, rays, lights, vo);
        count = v.size() + v.direct.size();
        img = render_vpl(scene, rays, v, cam, w, h, vo);
      });
      CompareRow row;
      row.method = "vpl", row.series = "instant radiosity (VPL)", row.param = "paths " + std::to_string(paths);
      row.frame_seconds = t;
      row.bytes = double(count) * 36;  // position, normal, flux
      row.error = image_error(img, reference, w, h);
      row.image = save("vpl-" + std::to_string(paths), img);
      rows.push_back(row);
      progress.advance();
    }
  }

  std::string csv = "method,series,param,patches,frame_seconds,precompute_seconds,lighting_bytes,error_full,error_blocks,image\n";
  for (const CompareRow& row : rows) {
    char line[512];
    std::snprintf(line, sizeof line, "%s,%s,%s,%u,%.6g,%.6g,%.0f,%.6f,%.6f,%s\n", row.method.c_str(), row.series.c_str(), row.param.c_str(),
                  row.patches, row.frame_seconds, row.precompute_seconds, row.bytes, row.error.full, row.error.blocks, row.image.c_str());
    csv += line;
  }
  write_text(dir + "/results.csv", csv);
  const std::string title = std::filesystem::path(scene.source).filename().string() + ", " + std::to_string(w) + "x" + std::to_string(h) +
                            ", reference: " + (args.has("reference") ? args.options.at("reference") : "path tracer " + std::to_string(max_spp) + " spp");
  write_text(dir + "/chart.svg", error_chart(rows, title));
  write_text(dir + "/sheet.svg", contact_sheet(rows, dir, w, h));
  bool png = svg_to_png(dir + "/chart.svg", dir + "/chart.png") && svg_to_png(dir + "/sheet.svg", dir + "/sheet.png");
  // The paper's Fig. 7 side by side: the compressed method at the most patches, the fastest and the
  // most accurate LPV, and the VPL run closest in time to that LPV.
  std::vector<CompareRow> fig;
  auto pick = [&](const std::string& method, auto better) {
    const CompareRow* best = nullptr;
    for (const CompareRow& row : rows)
      if (row.method == method && (!best || better(row, *best))) best = &row;
    if (best) fig.push_back(*best);
    return best;
  };
  pick("radiosity", [](const CompareRow& a, const CompareRow& b) {
    return a.series == "compressed (default)" && (b.series != "compressed (default)" || a.patches > b.patches);
  });
  pick("lpv", [](const CompareRow& a, const CompareRow& b) { return a.frame_seconds < b.frame_seconds; });
  const CompareRow* lpv_best = pick("lpv", [](const CompareRow& a, const CompareRow& b) { return a.error.blocks < b.error.blocks; });
  if (lpv_best) {
    const double t = lpv_best->frame_seconds;
    pick("vpl", [t](const CompareRow& a, const CompareRow& b) { return std::abs(std::log(a.frame_seconds / t)) < std::abs(std::log(b.frame_seconds / t)); });
  }
  if (fig.size() > 1) {
    write_text(dir + "/fig7.svg", contact_sheet(fig, dir, w, h));
    png = svg_to_png(dir + "/fig7.svg", dir + "/fig7.png") && png;
  }
  if (!r.quiet)
    std::printf("compare: %zu runs; wrote %s/results.csv, chart.svg%s, sheet.svg%s\n", rows.size(), dir.c_str(), png ? ", chart.png" : "",
                png ? ", sheet.png" : " (install librsvg2-bin for PNG copies)");
  return 0;
}

// ---- radiosity bench stability: where methods fail ----

// Mean over patches (area-weighted) of one channel of B = E pi + rho H.
double mean_radiosity(const Patches& p, const std::vector<glm::vec3>& h, const std::function<bool(uint32_t)>& keep = nullptr) {
  double num = 0.0, den = 0.0;
  for (uint32_t i = 0; i < p.size(); ++i) {
    if (keep && !keep(i)) continue;
    num += p.area[i] * (M_PI * p.emission[i].g + p.albedo[i].g * h[i].g);
    den += p.area[i];
  }
  return den > 0.0 ? num / den : 0.0;
}

int cmd_bench_stability(const Args& args) {
  const uint64_t seed = args.integer("seed", 1, 0, UINT64_MAX);
  const uint32_t spp = uint32_t(args.integer("spp", 1024, 1, 65536));
  auto ctx = gl::create_context(gl::Backend::kOsmesa);

  // A. High albedo in a closed box (furnace): K-bounce deficit against the exact solve, and the
  // exact and compressed solutions against B = E / (1 - rho).
  std::printf("A. closed unit box, uniform albedo rho, emitted radiance 1 (B = pi / (1 - rho)), 150 patches\n");
  for (float rho : {0.95f, 0.99f}) {
    Scene s;
    s.materials.push_back(Material{"m", glm::vec3(rho), glm::vec3(1.0f), false});
    add_box(s, glm::vec3(0.0f), glm::vec3(1.0f), 0, /*inward=*/true);
    finish_scene(s, "closed box");
    SimplifyOptions so;
    so.patch_budget = 150;
    const Patches p = simplify(s, so);
    const RayScene rays(s);
    FormFactorOptions fo;
    fo.seed = seed;
    fo.rays_per_patch = 16384;
    const FormFactors f = form_factors(p, rays, fo);
    const std::vector<glm::vec3> h1 = direct_from_emitters(f, p);
    const uint32_t n = f.n;
    const Transport t = transport(f, p, {});
    std::vector<glm::vec3> y(n), h(n);
    multiply_dense(t, h1, y);
    for (uint32_t i = 0; i < n; ++i) h[i] = h1[i] + y[i];
    const double exact = mean_radiosity(p, h), analytic = M_PI / (1.0 - rho);
    const CompressedTransport cm = compress(t, p, {});
    multiply(cm, h1, y);
    for (uint32_t i = 0; i < n; ++i) h[i] = h1[i] + y[i];
    const double compressed = mean_radiosity(p, h);
    std::printf("  rho %.2f: spectral radius %.5f; exact solve B/analytic %.5f, compressed %.5f\n", rho, t.spectral_radius[1],
                exact / analytic, compressed / analytic);
    for (uint32_t k : {1u, 4u, 16u, 64u, 256u}) {
      const std::vector<glm::vec3> hk = classic_bounces(f, p, h1, k);
      // K passes after the direct light hold emission and K + 1 reflections: B_K = B (1 - rho^(K+2)).
      std::printf("    classic %3u bounces: B/exact %.4f (deficit %.1f%%; analytic rho^(K+2) %.1f%%)\n", k, mean_radiosity(p, hk) / exact,
                  100.0 * (1.0 - mean_radiosity(p, hk) / exact), 100.0 * std::pow(rho, k + 2));
    }
  }

  // B. A wall much thinner than a voxel between a lit and a dark room: light leaking through.
  {
    Scene s;
    s.materials = {Material{"white", glm::vec3(0.75f), glm::vec3(0.0f), false}, Material{"lamp", glm::vec3(0.0f), glm::vec3(10.0f), false}};
    const float wall = 0.002f;
    add_box(s, {0, 0, 0}, {2, 1, 1}, 0, true);                              // the two rooms' shell
    add_box(s, {1.0f - wall / 2, 0, 0}, {1.0f + wall / 2, 1, 1}, 0, false);  // the 2 mm wall between them
    add_quad(s, {0.3f, 0.999f, 0.3f}, {0.3f, 0.999f, 0.7f}, {0.7f, 0.999f, 0.7f}, {0.7f, 0.999f, 0.3f}, 1);  // lamp in room A, facing down
    finish_scene(s, "thin wall");
    SimplifyOptions so;
    so.patch_budget = 1500;
    const Patches p = simplify(s, so);
    const RayScene rays(s);
    FormFactorOptions fo;
    fo.seed = seed;
    const FormFactors f = form_factors(p, rays, fo);
    const std::vector<glm::vec3> h1 = direct_from_emitters(f, p);
    const Transport t = transport(f, p, {});
    const uint32_t n = f.n;
    std::vector<glm::vec3> y(n), hd(n), hc(n);
    multiply_dense(t, h1, y);
    for (uint32_t i = 0; i < n; ++i) hd[i] = h1[i] + y[i];
    const CompressedTransport cm = compress(t, p, {});
    multiply(cm, h1, y);
    for (uint32_t i = 0; i < n; ++i) hc[i] = h1[i] + y[i];
    auto room_a = [&](uint32_t i) { return p.center[i].x < 1.0f - wall && p.emission[i].g == 0.0f; };
    auto room_b = [&](uint32_t i) { return p.center[i].x > 1.0f + wall; };
    std::printf("B. two rooms 2 x 1 x 1 split by a %.0f mm wall, lamp in room A, %u patches (cell %.0f mm)\n", wall * 1e3, n, p.grid.cell * 1e3);
    std::printf("  radiosity in room B / room A: dense S %.2e, compressed %.2e (light leak)\n", mean_radiosity(p, hd, room_b) / mean_radiosity(p, hd, room_a),
                mean_radiosity(p, hc, room_b) / mean_radiosity(p, hc, room_a));
    // The per-frame baselines on the same patches (their irradiance at the patch centres): the LPV's
    // cells are 60-120 times thicker than the wall; the VPLs' shadow rays see it exactly.
    Precomputed d;
    d.patches = p;
    gl::Runtime rt(*ctx, s, d);
    const std::vector<Light> lamp = emitter_lights(s, 16, seed);
    rt.set_lights(lamp);
    const std::vector<glm::vec3> direct = rt.direct_light();
    std::printf("  LPV (16 emitter samples, shadow maps): direct light B / A %.2e\n", mean_radiosity(p, direct, room_b) / mean_radiosity(p, direct, room_a));
    for (int grid : {16, 32}) {
      gl::LpvOptions lo;
      lo.grid = grid;
      lo.iterations = 2 * grid;
      rt.lpv_configure(lo);
      rt.lpv_update();
      std::vector<glm::vec3> h = rt.lpv_irradiance(p.center, p.normal);
      for (uint32_t i = 0; i < n; ++i) h[i] += direct[i];
      std::printf("    grid %d (cell %.0f mm), %d iterations: radiosity B / A %.2e\n", grid, rt.lpv_cell() * 1e3, lo.iterations,
                  mean_radiosity(p, h, room_b) / mean_radiosity(p, h, room_a));
    }
    VplOptions vo;
    vo.paths = 1024;
    vo.seed = seed;
    const Vpls v = trace_vpls(s, rays, {}, vo);
    std::vector<glm::vec3> at(n);
    for (uint32_t i = 0; i < n; ++i) at[i] = p.center[i] + 1e-4f * p.normal[i];
    const std::vector<glm::vec3> hv = vpl_irradiance(v, rays, at, p.normal);
    std::printf("  VPL (1024 paths, %zu VPLs, ray-traced visibility): radiosity B / A %.2e\n", v.size(), mean_radiosity(p, hv, room_b) / mean_radiosity(p, hv, room_a));
  }

  // C and D: images against the path tracer at very few and very many patches, and with an
  // emitter touching a wall.
  const int w = 96, hgt = 96;
  Camera cam;
  cam.eye = {0, 1, 6.8f};
  cam.target = {0, 1, 0};
  cam.yfov = glm::radians(19.5f);
  auto image_study = [&](const Scene& scene, const std::vector<uint32_t>& budgets, const char* label) {
    const RayScene rays(scene);
    PathTraceOptions po;
    po.spp = spp;
    po.seed = seed;
    const std::vector<float> ref = path_trace(scene, rays, {}, cam, w, hgt, po);
    std::printf("%s (96 x 96, reference: path tracer %u spp)\n", label, spp);
    for (uint32_t budget : budgets) {
      SimplifyOptions so;
      so.patch_budget = budget;
      auto t0 = Clock::now();
      Precomputed d;
      d.patches = simplify(scene, so);
      FormFactorOptions fo;
      fo.seed = seed;
      const FormFactors f = form_factors(d.patches, rays, fo);
      const Transport t = transport(f, d.patches, {});
      d.transport = compress(t, d.patches, {});
      const double pre = seconds_since(t0);
      d.emitter_irradiance = direct_from_emitters(f, d.patches);
      const uint32_t n = uint32_t(d.patches.size());
      std::vector<glm::vec3> y(n), light(n), dense(n);
      multiply(d.transport, d.emitter_irradiance, y);
      multiply_dense(t, d.emitter_irradiance, dense);
      float hmax = 0.0f;
      bool finite = true;
      for (uint32_t i = 0; i < n; ++i) {
        light[i] = d.emitter_irradiance[i] + y[i];
        hmax = std::max(hmax, light[i].g);
        finite = finite && std::isfinite(light[i].r + light[i].g + light[i].b);
      }
      gl::Runtime rt(*ctx, scene, d);
      const ImageError e = image_error(rt.render(cam, w, hgt, light).rgb, ref, w, hgt);
      for (uint32_t i = 0; i < n; ++i) light[i] = d.emitter_irradiance[i] + dense[i];
      const ImageError ed = image_error(rt.render(cam, w, hgt, light).rgb, ref, w, hgt);
      std::printf("  %5u patches: block error compressed %.4f, dense %.4f (full resolution %.4f); precompute %.2f s; max patch irradiance %.3g%s\n",
                  n, e.blocks, ed.blocks, e.full, pre, hmax, finite ? "" : " NON-FINITE");
    }
    return ref;
  };
  // The same images by the per-frame baselines: errors and the brightest pixels (VPL spikes show
  // there; the 99.9th percentile of the pixel values against the reference's).
  auto percentile = [](std::vector<float> img, double q) {
    std::vector<float> lum(img.size() / 3);
    for (size_t k = 0; k < lum.size(); ++k) lum[k] = img[3 * k + 1];
    std::sort(lum.begin(), lum.end());
    return lum[std::min(lum.size() - 1, size_t(q * double(lum.size())))];
  };
  // The worst 8 x 8 block: largest ratio of block means, image / reference (blocks the reference
  // lights at all), where a VPL's spike or an LPV's leak shows.
  auto worst_block = [&](const std::vector<float>& img, const std::vector<float>& ref) {
    double worst = 0.0;
    for (int by = 0; by + 8 <= hgt; by += 8)
      for (int bx = 0; bx + 8 <= w; bx += 8) {
        double a = 0.0, b = 0.0;
        for (int y = by; y < by + 8; ++y)
          for (int x = bx; x < bx + 8; ++x) a += img[(size_t(y) * w + x) * 3 + 1], b += ref[(size_t(y) * w + x) * 3 + 1];
        if (b > 64 * 1e-3) worst = std::max(worst, a / b);
      }
    return worst;
  };
  auto baseline_study = [&](const Scene& scene, const std::vector<float>& ref) {
    const RayScene rays(scene);
    const double ref_hi = percentile(ref, 0.999);
    const Precomputed none;
    gl::Runtime rt(*ctx, scene, none);
    rt.set_lights(emitter_lights(scene, 16, seed));
    for (int grid : {16, 32}) {
      gl::LpvOptions lo;
      lo.grid = grid;
      lo.iterations = 2 * grid;
      rt.lpv_configure(lo);
      rt.lpv_update();
      const std::vector<float> img = rt.render(cam, w, hgt, {}).rgb;
      const ImageError e = image_error(img, ref, w, hgt);
      std::printf("  LPV %d^3, %d iterations, 16 emitter samples: block error %.4f (full %.4f); worst block %.2fx the reference\n", grid,
                  lo.iterations, e.blocks, e.full, worst_block(img, ref));
    }
    for (uint32_t paths : {256u, 1024u})
      for (float clamp : {-1.0f, 0.0f}) {
        VplOptions vo;
        vo.paths = paths;
        vo.clamp = clamp;
        vo.spp = 4;
        vo.seed = seed;
        const Vpls v = trace_vpls(scene, rays, {}, vo);
        const std::vector<float> img = render_vpl(scene, rays, v, cam, w, hgt, vo);
        const ImageError e = image_error(img, ref, w, hgt);
        std::printf("  VPL %4u paths, 4 spp, clamp %.3g: block error %.4f (full %.4f); worst block %.2fx the reference; 99.9th percentile %.2fx\n",
                    paths, v.clamp, e.blocks, e.full, worst_block(img, ref), percentile(img, 0.999) / ref_hi);
      }
  };
  const Scene cornell = load_scene(RADIOSITY_SAMPLES_DIR "/CornellBox-Original.obj");
  const std::vector<float> cornell_ref = image_study(cornell, {30, 100, 300, 1000, 3000, 6000}, "C. CornellBox-Original at very few and very many patches");
  baseline_study(cornell, cornell_ref);
  {
    // The Cornell box with a second emitter flush on the back wall, touching the floor: the floor
    // patches next to its lower edge see it at grazing distance (the form factor's singularity).
    Scene s = cornell;
    const uint32_t lamp = uint32_t(s.materials.size());
    s.materials.push_back(Material{"wall lamp", glm::vec3(0.0f), glm::vec3(4.0f, 4.0f, 4.0f), false});
    const float z = -1.039f;  // 1 mm in front of the back wall
    add_quad(s, {0.3f, 0.0f, z}, {0.8f, 0.0f, z}, {0.8f, 0.4f, z}, {0.3f, 0.4f, z}, lamp);
    s.warnings.clear();
    finish_scene(s, "wall lamp");
    const std::vector<float> ref = image_study(s, {300, 1500, 4000}, "D. CornellBox-Original with an emitter touching the back wall and the floor");
    baseline_study(s, ref);
  }
  {
    // E. The LPV against a closed form: an 8 x 8 floor of albedo 0.5 under a directional light of
    // irradiance 1 (radiosity B = 0.5); irradiance at height h on the axis facing down, from the
    // square: E = B F, F = (2 / pi) (2 A / sqrt(1 + A^2)) atan(A / sqrt(1 + A^2)), A = 4 / h.
    Scene s;
    s.materials.push_back(Material{"floor", glm::vec3(0.5f), glm::vec3(0.0f), false});
    add_quad(s, {-4, 0, -4}, {-4, 0, 4}, {4, 0, 4}, {4, 0, -4}, 0);
    const float e = 1e-3f;  // a speck 8 above: the bounds, and so the grid, a cube
    add_quad(s, {-4, 8, -4}, {-4 + e, 8, -4}, {-4 + e, 8, -4 + e}, {-4, 8, -4 + e}, 0);
    finish_scene(s, "lit floor");
    const Precomputed none;
    gl::Runtime rt(*ctx, s, none);
    Light sun;
    sun.type = Light::Type::kDirectional;
    sun.direction = {0, -1, 0};
    std::vector<glm::vec3> pts, nrm;
    const float heights[4] = {0.5f, 1.0f, 2.0f, 4.0f};
    for (float h : heights) pts.push_back({0, h, 0}), nrm.push_back({0, -1, 0});
    rt.set_lights(std::span<const Light>(&sun, 1));
    std::printf("E. LPV on an 8 x 8 floor of radiosity 0.5 (directional light): irradiance above its centre / the closed form\n");
    for (int grid : {16, 32})
      for (int iterations : {grid, 2 * grid, 4 * grid}) {
        gl::LpvOptions lo;
        lo.grid = grid, lo.iterations = iterations, lo.rsm_size = 128;
        rt.lpv_configure(lo);
        rt.lpv_update();
        const std::vector<glm::vec3> got = rt.lpv_irradiance(pts, nrm);
        std::printf("  grid %d (cell %.2f), %3d iterations:", grid, rt.lpv_cell(), iterations);
        for (size_t k = 0; k < pts.size(); ++k) {
          const double a = 4.0 / heights[k], q = a / std::sqrt(1.0 + a * a);
          const double exact = 0.5 * (2.0 / M_PI) * 2.0 * q * std::atan(q);
          std::printf("  h %.1f: %.2f", heights[k], got[k].g / exact);
        }
        std::printf("\n");
      }
  }
  return 0;
}

const std::vector<std::string> kRenderOptions = {"light", "camera", "fov", "size", "exposure", "gl", "matvec", "bake", "stats", "quiet",
                                                 "method", "spp", "lpv-grid", "lpv-iterations", "lpv-rsm", "lpv-occlusion",
                                                 "emitter-samples", "vpls", "vpl-clamp"};
const std::vector<std::string> kPrecomputeOptions = {"patches", "bounces", "seed", "rays", "preset", "shift", "outliers", "order", "encoder"};

int cmd_oneshot(int argc, char** argv) {
  std::vector<std::string> lights = take_lights(argc, argv);
  std::vector<std::string> allowed = kRenderOptions;
  allowed.insert(allowed.end(), kPrecomputeOptions.begin(), kPrecomputeOptions.end());
  allowed.push_back("radz");
  const Args args(argc, argv, allowed, {"quiet"});
  if (args.positional.size() != 2) throw Error("usage: radiosity SCENE OUT.(png|exr) [options] (see --help)");
  const RenderSettings r = render_settings(args, lights);
  const PrecomputeSettings ps = precompute_settings(args);
  Stats stats;
  auto t0 = Clock::now();
  const Scene scene = load_scene(args.positional[0]);
  stats.time("load", seconds_since(t0));
  if (!r.quiet) print_warnings(scene);
  if (r.method == "pathtrace") return render_pathtrace(scene, r, args.positional[1], stats);
  if (r.method == "lpv" || r.method == "vpl") {
    // Per-frame methods: nothing precomputed, no patches to bake or store.
    for (const char* o : {"radz", "bake", "matvec"})
      if (args.has(o)) throw Error(std::string("--") + o + " does not apply to --method " + r.method);
    return r.method == "lpv" ? render_lpv_method(scene, r, args.positional[1], stats) : render_vpl_method(scene, r, args.positional[1], stats);
  }
  if (r.method == "dense" || r.method == "classic") {
    if (args.has("radz")) throw Error("--radz holds the compressed matrix; --method " + r.method + " computes its own");
    if (r.method == "classic" && !args.has("bounces")) throw Error("--method classic needs --bounces K");
    // The uncompressed baselines: the same patches, form factors and direct light, the indirect
    // light from the float S (dense) or from K Jacobi bounces with the float F (classic).
    Precomputed d;
    auto t1 = Clock::now();
    d.patches = simplify(scene, ps.so);
    RayScene rays(scene);
    auto f = std::make_shared<FormFactors>(form_factors(d.patches, rays, ps.fo));
    stats.time("form_factors", seconds_since(t1));
    d.emitter_irradiance = direct_from_emitters(*f, d.patches);
    if (r.method == "classic") {
      const uint32_t k = ps.to.bounces;
      const bool on_gl = r.matvec_gl;
      return render_frame(scene, d, r, args.positional[1], stats, [f, k, &d, on_gl](const std::vector<glm::vec3>& x, gl::Runtime& rt) {
        std::vector<glm::vec3> h = on_gl ? rt.classic_bounces(*f, x, k) : classic_bounces(*f, d.patches, x, k);
        for (size_t i = 0; i < h.size(); ++i) h[i] -= x[i];  // the indirect part
        return h;
      });
    }
    auto t2 = Clock::now();
    auto t = std::make_shared<Transport>(transport(*f, d.patches, ps.to));
    stats.time("transport", seconds_since(t2));
    return render_frame(scene, d, r, args.positional[1], stats, [t](const std::vector<glm::vec3>& x, gl::Runtime&) {
      std::vector<glm::vec3> y(x.size());
      multiply_dense(*t, x, y);
      return y;
    });
  }
  Precomputed d;
  const std::string radz = args.has("radz") ? args.options.at("radz") : "";
  if (!radz.empty() && std::filesystem::exists(radz)) {
    d = read_radz(radz);
    // Reuse only what this scene and these settings would have produced; never a silent wrong image.
    const Fingerprint want = make_fingerprint(scene, ps.so, ps.fo, ps.to, ps.co, d.transport.outliers_per_row);
    if (d.fingerprint.scene != want.scene)
      throw Error(radz, 0, "was precomputed for another scene (fingerprint mismatch); delete it or choose another --radz");
    if (d.fingerprint.settings != want.settings)
      throw Error(radz, 0, "was precomputed with other settings (fingerprint mismatch); delete it or pass the same options");
    if (!r.quiet) std::printf("reusing %s\n", radz.c_str());
  } else {
    d = run_precompute(scene, ps, stats, r.quiet);
    if (!radz.empty()) write_radz(radz, d);
  }
  return render_frame(scene, d, r, args.positional[1], stats);
}

int cmd_render(int argc, char** argv) {
  std::vector<std::string> lights = take_lights(argc, argv);
  const Args args(argc, argv, kRenderOptions, {"quiet"});
  if (args.positional.size() != 3) throw Error("render needs SCENE FILE.radz OUT.(png|exr)");
  const RenderSettings r = render_settings(args, lights);
  Stats stats;
  const Scene scene = load_scene(args.positional[0]);
  if (!r.quiet) print_warnings(scene);
  if (r.method == "pathtrace") return render_pathtrace(scene, r, args.positional[2], stats);
  if (r.method != "radiosity") throw Error("render lights the scene from FILE.radz; --method " + r.method + " needs the one-shot form");
  const Precomputed d = read_radz(args.positional[1]);
  if (d.fingerprint.scene != scene_hash(scene))
    throw Error(args.positional[1], 0, "was precomputed for another scene (fingerprint mismatch)");
  return render_frame(scene, d, r, args.positional[2], stats);
}

int run(int argc, char** argv) {
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::fputs(kUsage, argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  if (cmd == "info") return cmd_info(Args(argc - 2, argv + 2, {}));
  if (cmd == "patches") return cmd_patches(Args(argc - 2, argv + 2, {"patches", "seed"}));
  if (cmd == "precompute")
    return cmd_precompute(Args(argc - 2, argv + 2, {"patches", "bounces", "seed", "rays", "preset", "shift", "outliers", "order", "encoder"}));
  if (cmd == "inspect") return cmd_inspect(Args(argc - 2, argv + 2, {}));
  if (cmd == "export-dds") return cmd_export_dds(Args(argc - 2, argv + 2, {}));
  if (cmd == "bench") {
    if (argc < 3) throw Error("bench needs a stage: formfactors");
    const std::string stage = argv[2];
    Args args(argc - 3, argv + 3, {"patches", "rays", "seed", "threads", "bounces", "preset", "shift", "outliers", "order", "encoder", "gl", "spp"});
    tbb::global_control threads(tbb::global_control::max_allowed_parallelism,
                                size_t(args.integer("threads", tbb::info::default_concurrency(), 1, 1024)));
    if (stage == "formfactors") return cmd_bench_formfactors(args);
    if (stage == "compression") return cmd_bench_compression(args);
    if (stage == "matvec") return cmd_bench_matvec(args);
    if (stage == "stability") return cmd_bench_stability(args);
    throw Error("unknown bench stage '" + stage + "' (expected formfactors, compression, matvec or stability)");
  }
  if (cmd == "render") return cmd_render(argc - 2, argv + 2);
  if (cmd == "diff") return cmd_diff(Args(argc - 2, argv + 2, {"cap"}));
  if (cmd == "compare") return cmd_compare(argc - 2, argv + 2);
  // Anything else that names a scene file is the one-shot form: radiosity SCENE OUT.
  if (cmd.find('.') != std::string::npos && cmd.rfind("--", 0) != 0) return cmd_oneshot(argc - 1, argv + 1);
  throw Error("unknown command '" + cmd + "' (see radiosity --help)");
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "radiosity: error: %s\n", e.what());
    return 1;
  }
}
