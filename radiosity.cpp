// radiosity.cpp - the spine: the method as the paper's steps in order (GraphiCon 2017, sec. 3),
// each a call to its stage (radiosity.hpp; stages/ holds them). The precompute depends on the
// geometry and the materials only (sec. 3.1); a frame depends on the lights (sec. 3.2).
#include "radiosity.hpp"

#include <algorithm>
#include <cassert>
#include <chrono>
#include <cstdio>
#include <new>

#include "stages/frame.hpp"
#include "stages/visibility.hpp"
#include "formats/radz.hpp"
#include "stages/form_factors.hpp"
#include "stages/lights.hpp"
#include "stages/final_image.hpp"
#include "stages/transport.hpp"
#include "stages/product.hpp"

namespace radiosity {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// A stage whose allocation failed (under ulimit -v, say, where /proc/meminfo's figure does not
// bind) ends with the stage, what it needs and what to do, not "std::bad_alloc".
template <class Fn>
auto memory_guarded(const std::string& stage, uint64_t bytes, Fn&& fn) {
  try {
    return fn();
  } catch (const std::bad_alloc&) {
    throw Error("out of memory in " + stage + (bytes ? " (it needs about " + std::to_string((bytes >> 20) + 1) + " MiB)" : std::string()) +
                "; use fewer --patches, or run the precompute under mpirun on more ranks");
  }
}

// Runs one stage between the hooks' calls.
template <class Fn>
auto stage(const PrecomputeHooks& hooks, const char* name, Fn&& fn) {
  if (hooks.before) hooks.before(name);
  auto t0 = Clock::now();
  auto result = fn();
  if (hooks.after) hooks.after(name, since(t0));
  return result;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// The precompute (paper 3.1)
// ---------------------------------------------------------------------------------------------

Precomputed precompute(const Scene& scene, const RayScene& rays, const PrecomputeSettings& ps, const PrecomputeHooks& hooks) {
  assert(hooks.transport || !hooks.compress);
  Precomputed d;
  // Step 1: the scene voxelized into n patches, their buried parts left out.
  d.patches = stage(hooks, "simplify", [&] {
    return memory_guarded("simplify", 0, [&] {
      Patches p = simplify(scene, ps.so);
      leave_out_buried(p, rays, ps.so.seed);
      return p;
    });
  });

  // The dense stages' peaks, refused before the form factors' minutes rather than after them: F;
  // F beside the transport's matrices (transport_bytes); S (3 n^2 floats) beside the compression's
  // codes (n^2 bytes per channel), its blocks (n^2 / 2 bytes) and outliers.
  const uint64_t n = d.patches.size(), nn4 = n * n * 4;
  const uint64_t transport_peak = hooks.transport ? nn4 + transport_bytes(uint32_t(n), ps.to) : nn4,
                 compress_peak = hooks.compress ? 3 * nn4 + 3 * n * n + n * n / 2 + 32 * n * ps.co.outliers_for(uint32_t(n)) : 0;
  if (hooks.memory_line) {
    std::printf("memory: %llu patches: form factors %llu MiB, transport %llu MiB, compression %llu MiB; %llu MiB available\n",
                (unsigned long long)n, (unsigned long long)(nn4 >> 20), (unsigned long long)(transport_peak >> 20),
                (unsigned long long)(compress_peak >> 20), (unsigned long long)(std::min<size_t>(available_memory_bytes(), SIZE_MAX >> 1) >> 20));
    std::fflush(stdout);
  }
  check_memory(std::max(transport_peak, compress_peak),
               "the dense stages (F beside the transport's matrices, then S beside the compression's, " + std::to_string(n) + " patches)");

  // Step 2: form factors between the patches, visibility by ray casting.
  FormFactors f = stage(hooks, "form_factors", [&] { return memory_guarded("the form factors", nn4, [&] { return form_factors(d.patches, rays, form_factor_options(ps)); }); });
  // What does not move lights the patches directly too: the emitters through F, the sky through
  // the rays that left the scene (3.2 adds it to the lights' direct light every frame).
  d.emitter_irradiance = direct_from_emitters(f, d.patches);
  d.sky_visibility = f.sky;

  // Step 3: the multi-bounce matrix S per channel, from A = F diag(albedo).
  if (hooks.transport) {
    Transport t = stage(hooks, "transport", [&] { return memory_guarded("the transport", transport_peak, [&] { return transport(f, d.patches, ps.to); }); });
    // Steps 4-6: S compressed (outliers, log scale, reordering, BC1).
    if (hooks.compress)
      d.transport = stage(hooks, "compress", [&] { return memory_guarded("the compression", compress_peak, [&] { return compress(t, d.patches, ps.co); }); });
    if (hooks.keep_transport) *hooks.keep_transport = std::move(t);
  }
  // F is kept or given back here: the receivers need none of it (they take the emitters' and the
  // sky's light copied above), so it does not sit beside their gather.
  if (hooks.keep_form_factors) *hooks.keep_form_factors = std::move(f);
  else f = FormFactors{};

  // 3.2 step 4's receivers: where each point of the full-resolution scene takes its light from.
  if (hooks.receivers)
    d.receivers = stage(hooks, "receivers", [&] { return make_receivers(scene, d.patches, rays, d.emitter_irradiance, d.sky_visibility, ps.tr); });
  d.fingerprint = make_fingerprint(scene, ps.so, form_factor_options(ps), ps.to, ps.co, ps.tr, d.transport.outliers_per_row);
  return d;
}

FormFactorOptions form_factor_options(const PrecomputeSettings& ps) {
  FormFactorOptions fo = ps.fo;
  if (fo.rays_per_patch == 0 && ps.tr.kind == TransferKind::kGather && !fo.patch_transfer_too) fo.rays_per_patch = kGatherFormFactorRays;
  return fo;
}

// ---------------------------------------------------------------------------------------------
// One frame (paper 3.2): FrameRenderer, declared in stages/frame.hpp
// ---------------------------------------------------------------------------------------------

bool software_renderer(const gl::Context& context) {
  const std::string r = context.renderer();
  return r.find("llvmpipe") != std::string::npos || r.find("softpipe") != std::string::npos;
}

FrameRenderer::FrameRenderer(const Scene& scene, const Precomputed& data, gl::Context* context, const RayScene& rays,
                             const FrameSettings& settings)
    : scene_(scene), data_(data), context_(context), rays_(rays), settings_(settings) {
  if (data.receivers.size() > 0 && data.receivers.pieces.begin.size() != scene.triangle_count() + 1)
    throw Error("the receivers' lookup was made for " + std::to_string(data.receivers.pieces.begin.size() - 1) + " triangles, the scene has " +
                std::to_string(scene.triangle_count()));
  const bool software = !context || software_renderer(*context);
  auto on_cpu = [&](FrameSettings::Where w) { return w == FrameSettings::Where::kCpu || (w == FrameSettings::Where::kAuto && software); };
  direct_cpu_ = on_cpu(settings.direct);
  // The per-pixel gather casts rays (Embree): with it, the automatic choice draws the image on the
  // CPU on a GPU too (the GL pass has the receivers' lookup only).
  image_cpu_ = on_cpu(settings.image) ||
               (settings.image == FrameSettings::Where::kAuto && settings.pixel_gather > 0 && data.receivers.kind == TransferKind::kGather);
  if ((!direct_cpu_ || !image_cpu_) && !context) throw Error("a GL part of the frame needs a GL context");
  fixed_ = fixed_irradiance(data, settings.sky);
  if (!data.transport.blocks.empty()) tables_ = product_tables(data.transport);
  if (image_cpu_) cpu_image_ = std::make_unique<FinalImage>(scene, rays);
  if (!direct_cpu_ || !image_cpu_) runtime();
}

FrameRenderer::~FrameRenderer() = default;

gl::Runtime& FrameRenderer::runtime() {
  if (!runtime_) {
    if (!context_) throw Error("this frame needs a GL context (--matvec gl, GL direct light or the GL final image)");
    runtime_ = std::make_unique<gl::Runtime>(*context_, scene_, data_);
  }
  return *runtime_;
}

IndirectFn FrameRenderer::compressed_cpu() const {
  return [this](std::span<const glm::vec3> x) {
    std::vector<glm::vec3> y(x.size());
    multiply(data_.transport, tables_, x, y);
    return y;
  };
}

IndirectFn FrameRenderer::compressed_gl() {
  gl::Runtime& rt = runtime();
  return [&rt](std::span<const glm::vec3> x) { return rt.multiply(x); };
}

Frame FrameRenderer::render(std::span<const Light> all_lights, const Camera& camera, int width, int height, const IndirectFn& indirect) {
  Frame f;
  const size_t n = data_.patches.size();
  // A light inside solid geometry lights nothing (inside_solid): left out of every part of the frame.
  const std::vector<Light> open_lights = lights_in_the_open(all_lights, rays_);
  const std::span<const Light> lights(open_lights);
  // Shadow maps: for the GL direct light and the GL image's per-pixel light.
  auto t0 = Clock::now();
  if (!direct_cpu_ || !image_cpu_) runtime().set_lights(lights);
  f.parts.shadow_maps = since(t0);
  auto t1 = Clock::now();
  f.direct = lights.empty() ? std::vector<glm::vec3>(n, glm::vec3(0.0f))
             : direct_cpu_  ? direct_from_lights(data_.patches, rays_, lights)
                            : runtime().direct_light();
  // The fixed direct light (emitters, sky) joins the lights' before the product: S bounces it all.
  for (size_t i = 0; i < n; ++i) f.direct[i] += fixed_[i];
  f.parts.direct = since(t1);
  auto t2 = Clock::now();
  f.indirect = indirect(f.direct);
  f.parts.indirect = since(t2);
  // The receivers: the lights' direct light on them (a final gather resolves the first bounce at
  // the receivers), then their light.
  auto t3 = Clock::now();
  const Receivers& rc = data_.receivers;
  if (rc.kind == TransferKind::kGather) {
    // Which sample points see each light: for the CPU image's gather, which tests the lights at its hits.
    std::vector<uint8_t>* seen = image_cpu_ && settings_.pixel_gather > 0 && settings_.pixel_gather_lights ? &f.receiver_seen : nullptr;
    f.receiver_direct = lights.empty()  ? std::vector<glm::vec3>(rc.size(), glm::vec3(0.0f))
                        : direct_cpu_   ? direct_at_samples(rc.sample_point, rc.sample_normal, rc.samples, rays_, lights, seen)
                                        : runtime().receiver_direct_light();
  }
  f.receiver = receiver_light(rc, f.receiver_direct, f.indirect, settings_.sky);
  f.parts.receivers = since(t3);
  auto t4 = Clock::now();
  if (image_cpu_) {
    ImageOptions io;
    io.supersample = settings_.supersample;
    io.sky = settings_.sky;
    io.adaptive = settings_.adaptive;
    // The per-pixel first bounce: the receivers' radiosity B = albedo (their light + the lights'
    // direct light on them) for the pixels' rays to find, and what the lookup still carries, the
    // emitters' next-event light (their gather, sky and bounces the pixel's rays take instead).
    std::vector<glm::vec3> radiosity;
    if (settings_.pixel_gather > 0 && rc.kind == TransferKind::kGather) {
      radiosity.resize(rc.size());
      const bool at_hits = settings_.pixel_gather_lights;  // the lights' direct light at the rays' hits instead
      for (size_t i = 0; i < rc.size(); ++i) radiosity[i] = rc.albedo[i] * (f.receiver[i] + (at_hits ? glm::vec3(0.0f) : f.receiver_direct[i]));
      if (at_hits) io.gather_light_state = f.receiver_seen, io.gather_lights_near = settings_.pixel_gather_lights_near;
      io.gather_lights = at_hits;
      io.gather = settings_.pixel_gather;
      io.gather_spacing = settings_.pixel_gather_spacing;
      io.gather_radius = settings_.pixel_gather_radius, io.gather_window = settings_.pixel_gather_window;
      io.gather_emitter_rays = settings_.pixel_gather_emitter_rays;
      io.gather_radiosity = radiosity, io.gather_base = rc.emitter_irradiance;
    }
    if (settings_.view_cache_bytes > 0) view_cache_.limit = settings_.view_cache_bytes, io.view_cache = &view_cache_;
    f.image.width = width, f.image.height = height;
    f.image.rgb = cpu_image_->render(&data_.receivers, f.receiver, lights, camera, width, height, io);
  } else {
    f.image = runtime().render(camera, width, height, f.receiver, settings_.sky, settings_.supersample);
  }
  f.parts.image = since(t4);
  return f;
}

}  // namespace radiosity
