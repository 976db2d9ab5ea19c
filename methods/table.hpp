// table.hpp - the table of rendering methods (as pbrt-v4's Integrator::Create maps a name to a
// constructor and its parameters): each row names a method, says what it precomputes, lists the
// options it reads and makes the object that lights its frames. `radiosity render`, the one-shot
// form, `compare` and `bench` draw every frame through a row's MethodRun, so a new method is one
// file and one row (table.cpp).
#pragma once

#include <functional>
#include <memory>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "stages/frame.hpp"
#include "gl/passes.hpp"
#include "radiosity.hpp"
#include "stages/visibility.hpp"
#include "methods/prt.hpp"
#include "methods/vct.hpp"
#include "methods/vpl.hpp"

namespace radiosity {

// Everything a method reads beyond the scene: each row takes its own fields, the table's option
// list says which command-line options set them (options.cpp).
struct MethodSettings {
  PrecomputeSettings pre;
  bool bounces_given = false;  // classic: --bounces K is required (its K Jacobi bounces)
  FrameSettings frame;         // where the patch methods' parts run; the sky
  bool matvec_gl = false;      // radiosity, classic: S x / the bounces in the GL pass
  uint32_t spp = 64;           // pathtrace: samples per pixel
  uint32_t pt_bounces = 0;     // pathtrace: indirect bounces at most, 0 none (a K-bounce reference: VCT's one)
  uint64_t seed = 1;
  gl::LpvOptions lpv;
  uint32_t emitter_samples = 16;  // lpv, vct: the emitters as this many cosine lights
  VplOptions vpl;
  PrtOptions prt;
  bool prt_direct_sh = false;  // prt: the directional lights' direct light through SH too (pure PRT)
  VctOptions vct;
  bool progress = false;  // a progress line on stderr (the path tracer)
};

// What a method draws from: the scene, its Embree scene, a GL context (null when no part runs in
// GL) and, for the patch methods, a precompute made elsewhere (a .radz file, or one that compare's
// rows at one patch count share; form factors and the dense S when the method needs them). A row
// computes what it needs and is not given.
struct MethodInputs {
  const Scene& scene;
  const RayScene& rays;
  gl::Context* gl = nullptr;
  std::shared_ptr<const Precomputed> precomputed;
  std::shared_ptr<const FormFactors> form_factors;
  std::shared_ptr<const Transport> transport;
  // PRT: transfer vectors read from a .radz (formats/radz_prt.hpp), made for `precomputed`'s
  // receivers; the row then makes neither.
  std::shared_ptr<const PrtTransfer> prt;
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

  Figures setup_seconds;  // what create() spent, part by part (precompute stages, GL setup)
  Figures bytes;          // what the method holds to light a frame (compare's lighting_bytes: the sum)
  Figures precompute_bytes;  // what its precompute held on the way (the dense stages' matrices)
};

struct Method {
  std::string name;
  std::string precomputes;           // one line: what it makes before the first frame
  std::vector<std::string> options;  // the method-specific options it reads (check_method_options)
  bool gl = false;                   // needs a GL context
  bool render_command = false;       // `radiosity render SCENE FILE.radz` takes it
  bool radz = false;                 // its precompute is what a .radz file stores
  // Throws Error for settings the method refuses (before any work where it can).
  std::function<std::unique_ptr<MethodRun>(const MethodInputs&, const MethodSettings&)> create;
  // Throws Error for lights the method cannot draw (null: it draws every kind); the CLI asks
  // before the precompute, render() asks again.
  std::function<void(std::span<const Light> lights)> check_lights = nullptr;
  // `render SCENE FILE.radz` reads the file's receivers and its PRTT section (formats/radz_prt.hpp).
  bool radz_prt = false;
};

// The table, in the order --help, the README and the option errors list the methods.
const std::vector<Method>& methods();
// The row of `name`; throws Error naming every method otherwise.
const Method& method_named(const std::string& name);

// PRT's scene: distant light only, so a scene with emissive triangles (local light) is refused with
// an Error naming their count (the row and `precompute --method prt` both ask).
void check_prt_scene(const Scene& scene);

// The scene's punctual lights for the per-frame methods (LPV): the emitters as `count` cosine lights
// (emitter_lights) after `lights`; throws Error beyond the GL runtime's kMaxLights.
std::vector<Light> with_emitter_lights(const Scene& scene, std::span<const Light> lights, uint32_t count, uint64_t seed);

}  // namespace radiosity
