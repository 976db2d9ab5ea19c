// table.hpp - the table of rendering methods (as pbrt-v4's Integrator::Create maps a name to a
// constructor and its parameters). A method is one file and one row: its file (methods/*.cpp) holds
// the object that lights its frames and its row, which names the method, lists and documents its
// options, reads them from the command line's Parameters (as pbrt-v4's ParameterDictionary: each by
// name, with its default and bounds), and gives the runs `compare` makes of it and its Fig. 7 picks.
// `--help`, option validation, compare and the fuzz dictionary's check read the rows. The built-in
// rows are listed once, in table.cpp; a Registrar adds one from elsewhere (the test binary's).
#pragma once

#include <array>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "stages/frame.hpp"
#include "gl/passes.hpp"
#include "radiosity.hpp"
#include "stages/visibility.hpp"
#include "methods/prt.hpp"

namespace radiosity {

struct PrtVectors;  // methods/prt.hpp

// Options given by name (the command line's --key value pairs), each read with its default and
// bounds; what was read is remembered, so that an option nobody read can be named (unused(), as
// pbrt-v4's ParameterDictionary::ReportUnused). A bad value throws Error naming the option.
class Parameters {
 public:
  Parameters() = default;
  explicit Parameters(std::map<std::string, std::string> given) : options(std::move(given)) {}
  bool has(const std::string& key) const;
  // The text of `key` (which must be given).
  const std::string& text(const std::string& key) const;
  // A whole number within [lo, hi], `fallback` when not given.
  uint64_t integer(const std::string& key, uint64_t fallback, uint64_t lo, uint64_t hi) const;
  // A finite number, `fallback` when not given.
  float number(const std::string& key, float fallback) const;
  // One of `allowed` ("--key must be a, b or c, got 'x'"), `fallback` when not given.
  std::string choice(const std::string& key, const std::string& fallback, const std::vector<std::string>& allowed) const;
  // The options given that nothing has read, in name order.
  std::vector<std::string> unused() const;

  std::map<std::string, std::string> options;

 private:
  mutable std::set<std::string> read_;
};

// The compression's options (the radiosity row accepts them; the command line's precompute options
// include them; one given makes the one-shot form and compress S: MethodSettings::one_frame).
inline constexpr std::array<const char*, 5> kCompressionOptions = {"preset", "shift", "outliers", "order", "encoder"};

// What every method reads beyond its own options: the command line's common settings.
struct MethodSettings {
  PrecomputeSettings pre;  // the patch methods' (and PRT's receivers') precompute
  FrameSettings frame;     // where the patch methods' parts run; the sky
  uint64_t seed = 1;
  bool progress = false;  // a progress line on stderr (the path tracer)
  // The run lights one frame and nothing keeps its precompute (the one-shot without --radz,
  // --frames 1, no compression option): the radiosity row then sums S h1 for that frame alone
  // (indirect_by_series) and neither forms nor compresses S, unless its product runs in GL
  // (--matvec gl, which samples the compressed S) or the series would cost more than the sweep
  // (it forms the dense S then).
  bool one_frame = false;
};

// What a method draws from: the scene, its Embree scene, a GL context (null when no part runs in
// GL) and, for the patch methods, a precompute made elsewhere (a .radz file, or one that compare's
// runs at one patch count share; form factors and the dense S when the method needs them). A row
// computes what it needs and is not given.
struct MethodInputs {
  MethodInputs(const Scene& scene_, const RayScene& rays_, gl::Context* gl_ = nullptr, std::shared_ptr<const Precomputed> precomputed_ = nullptr,
               std::shared_ptr<const FormFactors> form_factors_ = nullptr, std::shared_ptr<const Transport> transport_ = nullptr,
               std::shared_ptr<const PrtVectors> prt_ = nullptr, std::string source_ = "")
      : scene(scene_), rays(rays_), gl(gl_), precomputed(std::move(precomputed_)), form_factors(std::move(form_factors_)),
        transport(std::move(transport_)), prt(std::move(prt_)), source(std::move(source_)) {}
  const Scene& scene;
  const RayScene& rays;
  gl::Context* gl = nullptr;
  std::shared_ptr<const Precomputed> precomputed;
  std::shared_ptr<const FormFactors> form_factors;
  std::shared_ptr<const Transport> transport;
  // PRT: transfer vectors read from a .radz (formats/radz_prt.hpp), made for `precomputed`'s
  // receivers; the row then makes neither.
  std::shared_ptr<const PrtVectors> prt;
  std::string source;  // the .radz file `precomputed` came from (its errors name it)
};

// A method set up on one scene: everything that does not depend on the lights is made once, then
// render() lights one frame.
class MethodRun {
 public:
  virtual ~MethodRun() = default;
  // One frame under `lights` (the scene's and the command line's): the image, and the seconds of
  // each part in frame.times (the last entry, "frame", their sum).
  virtual Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) = 0;
  // The patch methods' precompute (for --radz, --bake, the receiver count); null for the others.
  virtual const Precomputed* data() const { return nullptr; }
  // One line saying what the last frame was drawn with (the CLI's summary).
  virtual std::string summary() const = 0;
  // The irradiance the method gives at `points` facing `normals` under `lights` (and the run's
  // sky), direct light included: what the studies compare point by point (bench stability's thin
  // wall, bench transfer's audit against the reference). Empty where the method lights pixels only,
  // or cannot light points under the run's sky.
  virtual std::vector<glm::vec3> irradiance_at(std::span<const Light> lights, std::span<const glm::vec3> points,
                                               std::span<const glm::vec3> normals) {
    (void)lights, (void)points, (void)normals;
    return {};
  }

  Figures setup_seconds;  // what create() spent, part by part (precompute stages, GL setup)
  Figures bytes;          // what the method holds to light a frame (compare's lighting_bytes: the sum)
  Figures precompute_bytes;  // what its precompute held on the way (the dense stages' matrices)
};

// One option of a row: its name (without --) and the form of its value in --help.
struct OptionDoc {
  std::string name, form;
};

// What compare's runs at one patch count share (cli/compare.cpp makes it once per count): the patch
// methods draw from these stages' results instead of each making its own.
enum class Shares {
  kNothing,      // a per-frame method or one that makes its own precompute
  kFormFactors,  // the patches, F and the receivers
  kTransport,    // ... and the float S
  kCompressed,   // ... and the compressed S (the run's --order), the receivers of the run's --transfer
};

// What compare knows before it makes the runs of a row.
struct SweepContext {
  uint32_t patches = 0;       // the shared precompute's patch count (rows that share one; else 0)
  uint32_t max_spp = 4096;    // compare --max-spp: the reference's samples
  bool reference_given = false;  // compare --reference: the path tracer's last run is not the reference
  uint64_t seed = 1;
  bool distant_light = false;  // the scene has no emitters and every light is directional
};

// One run compare makes of a method: its names in the table and the chart, and the options it takes
// (as they would be given on the command line).
struct SweepRun {
  std::string method, series, param, image;  // image: the file's stem ("": from series and param)
  std::map<std::string, std::string> options;
  bool repeat = true;  // the frame time is the median of several frames (false: of one)
};

// A run's outcome, for the Fig. 7 picks.
struct Outcome {
  std::string method, series;
  uint32_t patches = 0;
  double frame_seconds = 0.0, error = 0.0;  // error: relative RMSE over 8x8 blocks
};

// Makes a run of the method on the inputs (with the options configure() read).
using CreateRun = std::function<std::unique_ptr<MethodRun>(const MethodInputs&)>;

struct Method {
  std::string name;
  std::string precomputes;            // one line: what it makes before the first frame
  std::vector<OptionDoc> options;     // its own options, read by configure(), listed in --help
  std::vector<std::string> accepts;   // options the command line reads that apply to it (--bake, --patches, ...)
  std::vector<std::string> help;      // lines of --help after its option list
  bool gl = false;                    // needs a GL context
  bool render_command = false;        // `radiosity render SCENE FILE.radz` takes it
  bool radz = false;                  // its precompute is what a .radz file stores
  bool radz_prt = false;              // `render SCENE FILE.radz` reads the file's PRTT section too
  bool baseline = false;              // compare --baselines 0 leaves it out
  bool reference = false;             // compare's reference (the path tracer): its runs at max_spp
  bool setup_is_precompute = false;   // compare counts create()'s parts as its precompute time
  Shares shares = Shares::kNothing;
  // Reads the row's options from `p` (a bad value throws Error, before any work) and returns what
  // makes its runs.
  std::function<CreateRun(const Parameters& p, const MethodSettings& s)> configure;
  // Throws Error for lights the method cannot draw (null: it draws every kind); the CLI asks
  // before the precompute, render() asks again.
  std::function<void(std::span<const Light> lights)> check_lights = nullptr;
  // compare's runs of it (rows that share a precompute: at c.patches, once per count).
  std::function<std::vector<SweepRun>(const SweepContext& c)> sweep = nullptr;
  // The runs `bench stability` makes of it, at the settings where its failures show (cells
  // against a wall thinner than one, unclamped VPLs); null: not in that study.
  std::function<std::vector<SweepRun>()> stress = nullptr;
  // The paper's Fig. 7 sheet: the indices in `all` of this method's runs that go on it, given the
  // runs picked before (rows in table order).
  std::function<std::vector<size_t>(std::span<const Outcome> all, std::span<const Outcome> picked)> fig7 = nullptr;

  // configure then create, for callers that hold the options as Parameters already.
  std::unique_ptr<MethodRun> create(const MethodInputs& in, const MethodSettings& s, const Parameters& p = Parameters()) const {
    return configure(p, s)(in);
  }
};

// The table, in the order --help, the README and the option errors list the methods.
const std::vector<Method>& methods();
// The row of `name`; throws Error naming every method otherwise.
const Method& method_named(const std::string& name);
// Adds a row from outside table.cpp (a static object: the test binary's test-only method).
struct Registrar {
  explicit Registrar(Method m);
};

// --help's lines for the methods: "--method a|b|..." and one line per row with its options.
std::string methods_help(const std::string& indent);
// Throws Error for an option given in `p` that `method` does not take (naming the methods that do),
// where `common` lists the options every method takes.
void check_method_options(const Parameters& p, const std::string& method, const std::vector<std::string>& common);
// Throws Error naming an option given in `p` that nothing read (ReportUnused).
void report_unused(const Parameters& p);
// compare's runs of every row (leaving out the baselines when asked): the rows that share a
// precompute when `c.patches` > 0, the others when it is 0.
std::vector<SweepRun> sweep_runs(const SweepContext& c, bool baselines);

// PRT's scene: distant light only, so a scene with emissive triangles (local light) is refused with
// an Error naming their count (the row and `precompute --method prt` both ask).
void check_prt_scene(const Scene& scene);

// The methods' rows, each in its method's file (table.cpp lists them in the table's order).
std::vector<Method> patch_methods();  // radiosity, dense, classic (methods/patch.cpp)

}  // namespace radiosity
