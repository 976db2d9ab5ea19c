// cli.hpp - what the command-line front end's files share (main.cpp: the commands that load, render
// and store; compare.cpp: `radiosity compare`; bench.cpp: `radiosity bench ...`).
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <map>
#include <span>
#include <string>
#include <vector>

#include "stages/frame.hpp"
#include "stages/lightmap.hpp"
#include "gl/passes.hpp"
#include "methods/table.hpp"
#include "radiosity.hpp"
#include "formats/files.hpp"

namespace radiosity::cli {

using Clock = std::chrono::steady_clock;
inline double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Positional arguments and --key value options (a Parameters: what was read is remembered, and a
// method's row reads its own); flags listed in `flags` take no value.
struct Args : Parameters {
  std::vector<std::string> positional;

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
};

struct Stats {
  std::vector<std::pair<std::string, double>> seconds;
  std::vector<std::pair<std::string, double>> bytes;
  // A key set again (a part of every frame of --frames) keeps its place and takes the last value.
  void time(const std::string& k, double v) {
    for (auto& [key, value] : seconds)
      if (key == k) {
        value = v;
        return;
      }
    seconds.push_back({k, v});
  }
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

// The options every method takes (the method's own are read by its row, methods/table.hpp).
struct RenderSettings {
  std::vector<Light> extra_lights;
  bool has_camera = false;
  uint32_t scene_camera = 0;  // --camera K: the scene's K-th camera (glTF), when it has cameras
  bool has_fov = false;       // --fov given (else 39.6 degrees; 60 for a default view from inside)
  bool has_size = false;      // --size given (else a scene camera's aspect ratio picks the width)
  Camera camera;
  int width = 512, height = 512;
  float exposure = 0.0f;
  bool has_exposure = false;  // --exposure given: exact; else automatic for 8-bit output (formats/files.hpp)
  enum class Tone { kAuto, kLinear, kReinhard } tone = Tone::kAuto;  // --tone; auto: Reinhard with the automatic exposure, else linear
  gl::Backend backend = gl::Backend::kOsmesa;
  std::string bake, stats;
  LightmapOptions lightmap;  // --lightmap-density, --lightmap-texels: the bake's lightmap
  bool quiet = false;
  std::string method = "radiosity";  // a row of the table of methods (methods/table.hpp)
  uint64_t seed = 1;
  glm::vec3 sky{0.0f};  // --sky: uniform radiance of the directions that leave the scene
  bool default_sky = false;  // the scene has no light, emitter or --sky: lit by a sky of 1 (said in a warning)
  uint32_t frames = 1;  // --frames: the lights orbit once over this many frames
  bool one_frame = false;  // the one-shot's one frame with no --radz to write (MethodSettings::one_frame)
  FrameSettings frame;  // --image, --direct (CPU or GL), the sky
};

// Median seconds of `fn` over enough repetitions to fill about half a second (at least 5).
template <class Fn>
inline double median_seconds(Fn&& fn) {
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

// main.cpp
void print_warnings(const Scene& scene);
// The camera a run draws from (cli/options.cpp says how it is chosen; Camera::name says which).
// `rays` null: the view from +z framing the bounds when neither --camera nor the scene gives one.
Camera choose_camera(const Scene& scene, const RenderSettings& r, const RayScene* rays);
// The exposure a run's images take (formats/files.hpp): --exposure exact (linear unless --tone
// reinhard), else for 8-bit output `automatic` (auto_exposure of `image`: the first frame, or
// compare's reference) with its tone curve unless --tone linear; EXR output without --exposure: EV 0.
Exposure chosen_exposure(const RenderSettings& r, const AutoExposure& automatic, std::span<const float> image, bool eight_bit);
// The files --bake OUT.glb writes: OUT.glb, OUT-lightmap.exr, OUT-unlit.glb (RADZ.md, "The bake").
std::vector<std::string> bake_outputs(const std::string& bake);
// Throws Error when one of them is another output of the command (`others`), before any work.
void check_bake_names(const std::string& bake, const std::vector<std::string>& others);
// The image's width and height: --size, or 512 high and as wide as the scene's camera's aspect
// ratio when it has one and --size is not given (a camera's frame keeps its shape).
glm::ivec2 image_size(const Scene& scene, const RenderSettings& r);
// memory_line: print the dense stages' memory estimate once the patch count is known (precompute).
Precomputed run_precompute(const Scene& scene, const PrecomputeSettings& ps, Stats& stats, bool quiet, bool memory_line = false);

// options.cpp: each option checked and turned into settings; a bad value throws Error naming it.
// What `render` and the one-shot form take: the options every method takes and every row's.
std::vector<std::string> render_options();
extern const std::vector<std::string> kPrecomputeOptions;  // what changes the precompute
// --help: the commands, the methods' lines from their rows.
std::string usage();
SimplifyOptions simplify_options(const Parameters& args);
uint32_t bounces_option(const Parameters& args);
CompressOptions compress_options(const Parameters& args);
// `count` comma-separated numbers; throws Error naming `what`.
std::vector<float> numbers(const std::string& text, size_t count, const std::string& what);
// --counts A,B,C: whole numbers in [lo, hi] (else Error(`error`)), or `fallback` without the option.
std::vector<uint32_t> whole_counts(const Args& args, std::vector<uint32_t> fallback, uint32_t lo, uint32_t hi, const std::string& error);
// --counts A,B,C: whole patch counts in [4, 20000], or `fallback` without the option.
std::vector<uint32_t> patch_counts(const Args& args, std::vector<uint32_t> fallback);
RenderSettings render_settings(const Args& args, const std::vector<std::string>& lights);
// Throws Error for an option `method` does not take (naming the methods that do, from the table of
// methods, methods/table.hpp).
void check_method_options(const Args& args, const std::string& method);
// The settings every row reads, from the command line's.
MethodSettings method_settings(const RenderSettings& r, const PrecomputeSettings& ps);
// The chosen method's row reads its options (a bad one throws here, before any work), then an
// option nobody read is an error naming it (report_unused).
CreateRun configure_method(const Args& args, const Method& method, const MethodSettings& ms);
PrecomputeSettings precompute_settings(const Parameters& args);
// One --light value: point:..., spot:... or directional:... (README).
Light parse_light(const std::string& spec);
// --light values taken out of argv (repeatable); argc becomes the count of what is left.
std::vector<std::string> take_lights(int& argc, char** argv);

// compare.cpp
int cmd_compare(int argc, char** argv);

// bench.cpp
// Peak resident memory since the last reset, in bytes (Linux: VmHWM, reset by writing 5 to
// /proc/self/clear_refs); 0 where the system does not say.
void reset_peak_memory();
double peak_memory_bytes();
int cmd_bench_simplify(const Args& args);
int cmd_bench_precompute(const Args& args);
int cmd_bench_formfactors(const Args& args);
int cmd_bench_compression(const Args& args);
int cmd_bench_matvec(const Args& args);
int cmd_bench_frame(const Args& args);
int cmd_bench_frames(const Args& args);  // long runs: 2,000 frames' time, first and last hundred
int cmd_bench_stability(const Args& args);
int cmd_bench_transfer(int argc, char** argv);
// experiments.cpp: random views of a scene against the path tracer.
int cmd_bench_views(int argc, char** argv);
// experiments.cpp: the precompute's stages, the frame and the path tracer at several counts on one
// view, each image's error against a reference, the path tracer's time to the frame's error and
// the break-even frame count (issue 36).
int cmd_bench_oneshot(int argc, char** argv);
// Whether p lies inside a closed object: most of 26 rays from it first reach the back of a surface.
bool inside_closed_geometry(const RayScene& rays, glm::vec3 p);

// main_mpi.cpp (RADIOSITY_MPI builds): the commands under mpirun, `precompute` and `bench
// precompute`, every rank through here; returns the process's exit status.
int run_mpi(int argc, char** argv);

}  // namespace radiosity::cli
