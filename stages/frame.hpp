// frame.hpp - one relit frame of the methods that light patches (radiosity, dense, classic): the
// lights' direct light on the patches, the indirect light, the receivers' light and the final image,
// each on the CPU or in GL. `radiosity render`, the one-shot form, `compare` and `bench frame` all
// draw their frames through FrameRenderer, so each reports what a user gets.
#pragma once

#include <functional>
#include <memory>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "gl/passes.hpp"
#include "radiosity.hpp"
#include "stages/visibility.hpp"
#include "stages/final_image.hpp"
#include "stages/product.hpp"

namespace radiosity {

// Seconds or bytes by name, in the order they were taken (--stats, the CLI's summary lines).
using Figures = std::vector<std::pair<std::string, double>>;

// A method's indirect irradiance on the patches, S x, for the frame's direct irradiance x.
using IndirectFn = std::function<std::vector<glm::vec3>(std::span<const glm::vec3> x)>;

struct FrameSettings {
  // Where the patches' direct light and the final image are computed. kAuto: on the CPU (Embree)
  // when the GL device is a software rasteriser (llvmpipe, softpipe), where the GL passes are
  // several times slower (`radiosity bench frame`); in GL on a real GPU.
  enum class Where { kAuto, kCpu, kGl };
  Where direct = Where::kAuto, image = Where::kAuto;
  int supersample = 2;    // final image samples per pixel along each axis
  bool adaptive = true;   // the CPU image's one sample inside a surface (ImageOptions)
  glm::vec3 sky{0.0f};    // uniform sky radiance (--sky)
  // The CPU image's first bounce gathered per pixel from the receivers' radiosity, this many rays
  // a pixel (ImageOptions::gather; 0: none, the receivers' light through the lookup). A final
  // gather's receivers only (--transfer gather); with it kAuto draws the image on the CPU.
  uint32_t pixel_gather = 0;
  uint32_t pixel_gather_spacing = 4;  // ImageOptions::gather_spacing
  bool pixel_gather_lights = false;   // ImageOptions::gather_lights
  float pixel_gather_lights_near = INFINITY;  // ImageOptions::gather_lights_near, in receiver cells (the command line's: kGatherLightsNear)
  float pixel_gather_radius = 0.05f;  // ImageOptions::gather_radius
  uint32_t pixel_gather_window = 3;   // ImageOptions::gather_window
  uint32_t pixel_gather_emitter_rays = 64;  // ImageOptions::gather_emitter_rays
  // What the CPU image keeps between frames of one view, up to this many bytes (ViewCache: its
  // surface samples and the per-pixel gather's paths; 0: none). A relit frame of the same camera
  // then casts no primary or gather rays, only the lights' shadow rays.
  size_t view_cache_bytes = 0;
};

// The command line's gather_lights_near: a hit within 2 receiver cells of its pixel's point casts
// its own shadow ray; a farther one where its receiver's sample points differ (GatherOptions). On
// 13 Sponza views the block error's median and worst moved from 3.37% / 9.24% (every hit a ray) to
// 3.28% / 9.28%, with a relit frame's shadow rays cut 2.5 times (RESULTS.md).
constexpr float kGatherLightsNear = 2.0f;

// Seconds of each part of one frame.
struct FrameParts {
  double shadow_maps = 0.0, direct = 0.0, indirect = 0.0, receivers = 0.0, image = 0.0;
  double total() const { return shadow_maps + direct + indirect + receivers + image; }
};

struct Frame {
  std::vector<glm::vec3> direct;    // the patches' direct irradiance x (lights, emitters, sky)
  std::vector<glm::vec3> receiver_direct;  // the lights' direct irradiance on the receivers (final gather)
  std::vector<uint8_t> receiver_seen;      // which of their sample points see each light (direct_at_samples; CPU only)
  std::vector<glm::vec3> indirect;  // S x
  std::vector<glm::vec3> receiver;  // receiver_light
  gl::Image image;
  FrameParts parts;
  // Every method's parts by name, as --stats reports them (methods/table.hpp, MethodRun::render; the
  // last entry, "frame", their sum).
  Figures times;
};

class FrameRenderer {
 public:
  // `context` may be null when settings put both the direct light and the image on the CPU; the
  // renderer keeps references to all four arguments. Everything that does not depend on the lights
  // is made here once: the fixed irradiance, the product tables, the image's mip pyramids, the GL
  // runtime (when a GL part needs it).
  FrameRenderer(const Scene& scene, const Precomputed& data, gl::Context* context, const RayScene& rays, const FrameSettings& settings);
  ~FrameRenderer();

  // The compressed product on the CPU (the default) or in the GL pass (--matvec gl).
  IndirectFn compressed_cpu() const;
  IndirectFn compressed_gl();

  // Lights inside solid geometry (inside_solid, radiosity.hpp) are left out: they light nothing.
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height, const IndirectFn& indirect);

  bool direct_on_cpu() const { return direct_cpu_; }
  bool image_on_cpu() const { return image_cpu_; }
  // What the CPU image keeps of the last view (ViewCache: bytes() 0 without it, or where neither
  // its surface nor its paths fit the limit).
  const ViewCache& view_cache() const { return view_cache_; }
  // The GL runtime, made on first use (throws Error without a context).
  gl::Runtime& runtime();

 private:
  const Scene& scene_;
  const Precomputed& data_;
  gl::Context* context_;
  const RayScene& rays_;
  FrameSettings settings_;
  bool direct_cpu_ = true, image_cpu_ = true;
  std::vector<glm::vec3> fixed_;
  ProductTables tables_;
  std::unique_ptr<FinalImage> cpu_image_;
  ViewCache view_cache_;  // what the CPU image keeps of the last view (settings.view_cache_bytes)
  std::unique_ptr<gl::Runtime> runtime_;
};

// Whether a GL device is a software rasteriser (the kAuto rule above).
bool software_renderer(const gl::Context& context);

}  // namespace radiosity
