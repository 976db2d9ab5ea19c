// frame.cpp - one relit frame (frame.hpp): shadow maps where GL needs them, the patches' direct
// light, the method's indirect light, the receivers' light, the final image.
#include "frame.hpp"

#include <chrono>

namespace radiosity {

namespace {
using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
}  // namespace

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
  image_cpu_ = on_cpu(settings.image);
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

Frame FrameRenderer::render(std::span<const Light> lights, const Camera& camera, int width, int height, const IndirectFn& indirect) {
  Frame f;
  const size_t n = data_.patches.size();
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
    f.receiver_direct = lights.empty()  ? std::vector<glm::vec3>(rc.size(), glm::vec3(0.0f))
                        : direct_cpu_   ? direct_at_samples(rc.sample_point, rc.sample_normal, rc.samples, rays_, lights)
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
    f.image.width = width, f.image.height = height;
    f.image.rgb = cpu_image_->render(&data_.receivers, f.receiver, lights, camera, width, height, io);
  } else {
    f.image = runtime().render(camera, width, height, f.receiver, settings_.sky, settings_.supersample);
  }
  f.parts.image = since(t4);
  return f;
}

}  // namespace radiosity
