// main.cpp - the radiosity command line: parses arguments, runs stages from radiosity.hpp, prints
// figures. Every failure ends here as one "radiosity: error: ..." line and exit status 1.
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "radiosity.hpp"
#include "visibility.hpp"

namespace {

using namespace radiosity;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

const char* kUsage =
    "usage:\n"
    "  radiosity info SCENE                              load a scene and print what it holds\n"
    "  radiosity patches SCENE OUT.obj [--patches N]     voxel-simplify, write patches as a coloured mesh\n"
    "  radiosity bench formfactors SCENE [--patches N] [--rays R] [--seed S] [--threads T]\n"
    "                                                    time the form-factor stage, print row sums\n"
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

int run(int argc, char** argv) {
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::fputs(kUsage, argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  if (cmd == "info") return cmd_info(Args(argc - 2, argv + 2, {}));
  if (cmd == "patches") return cmd_patches(Args(argc - 2, argv + 2, {"patches", "seed"}));
  if (cmd == "bench") {
    if (argc < 3) throw Error("bench needs a stage: formfactors");
    const std::string stage = argv[2];
    Args args(argc - 3, argv + 3, {"patches", "rays", "seed", "threads"});
    tbb::global_control threads(tbb::global_control::max_allowed_parallelism,
                                size_t(args.integer("threads", tbb::info::default_concurrency(), 1, 1024)));
    if (stage == "formfactors") return cmd_bench_formfactors(args);
    throw Error("unknown bench stage '" + stage + "' (expected formfactors)");
  }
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
