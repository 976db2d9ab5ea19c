// table.cpp - the table of rendering methods (table.hpp): one row per method, each with the
// object that lights its frames. The rows call the stages of radiosity.hpp; nothing here parses
// options or writes files.
#include "methods/table.hpp"
#include "stages/lights.hpp"
#include "stages/receivers.hpp"
#include "methods/prt.hpp"
#include "methods/vct.hpp"
#include "stages/final_image.hpp"
#include "stages/transport.hpp"
#include "methods/pathtrace.hpp"
#include "methods/vpl.hpp"

#include <cassert>
#include <chrono>
#include <cstdio>

namespace radiosity {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// ---- the patch methods (radiosity, dense, classic): FrameRenderer draws their frames ----

// What the patch methods light a frame from: the patches and receivers (with the emitters' and the
// sky's fixed light), the form factors (classic) and the dense S (dense), each made unless given.
struct PatchStages {
  std::shared_ptr<const Precomputed> data;
  std::shared_ptr<const FormFactors> form_factors;
  std::shared_ptr<const Transport> transport;
};

PatchStages patch_stages(const MethodInputs& in, const PrecomputeSettings& ps, bool need_transport, Figures& seconds) {
  PatchStages st{in.precomputed, in.form_factors, in.transport};
  const bool given = st.data && (st.form_factors || (need_transport && st.transport));
  if (!given) {
    // A precompute given without form factors (a .radz) serves the radiosity row only; the
    // baselines need F (or S), so they make everything from the scene, less the compression.
    auto f = std::make_shared<FormFactors>();
    auto t = std::make_shared<Transport>();
    PrecomputeHooks hooks;
    hooks.transport = need_transport, hooks.compress = false;
    hooks.keep_form_factors = f.get(), hooks.keep_transport = need_transport ? t.get() : nullptr;
    hooks.after = [&](const char* stage, double s) { seconds.push_back({stage, s}); };
    st.data = std::make_shared<Precomputed>(precompute(in.scene, in.rays, ps, hooks));
    st.form_factors = f, st.transport = need_transport ? t : nullptr;
  }
  if (need_transport && !st.transport) {
    auto t3 = Clock::now();
    st.transport = std::make_shared<Transport>(transport(*st.form_factors, st.data->patches, ps.to));
    seconds.push_back({"transport", since(t3)});
  }
  return st;
}

class PatchRun : public MethodRun {
 public:
  PatchRun(const MethodInputs& in, PatchStages stages, const MethodSettings& s, std::string method)
      : stages_(std::move(stages)), method_(std::move(method)) {
    auto t0 = Clock::now();
    fr_ = std::make_unique<FrameRenderer>(in.scene, *stages_.data, in.gl, in.rays, s.frame);
    setup_seconds.push_back({"frame_setup", since(t0)});
    device_ = fr_->image_on_cpu() && fr_->direct_on_cpu() ? "the CPU" : in.gl->renderer();
    bytes.push_back({"receivers", double(stages_.data->receivers.bytes())});
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    Frame f = fr_->render(lights, camera, width, height, indirect_);
    const FrameParts& p = f.parts;
    f.times = {{"shadow_maps", p.shadow_maps},
               {fr_->direct_on_cpu() ? "direct_light_cpu" : "direct_light_gl", p.direct},
               {indirect_name_, p.indirect},
               {"receiver_light", p.receivers},
               {fr_->image_on_cpu() ? "final_image_cpu" : "final_image_gl", p.image},
               {"frame", p.total()}};
    return f;
  }
  const Precomputed* data() const override { return stages_.data.get(); }
  std::string summary() const override {
    const Receivers& r = stages_.data->receivers;
    return method_ + ", " + std::to_string(r.size()) + " " + transfer_kind_name(r.kind) + " receivers, on " + device_;
  }

  PatchStages stages_;
  std::string method_, device_, indirect_name_ = "indirect";
  std::unique_ptr<FrameRenderer> fr_;
  IndirectFn indirect_;
};

std::unique_ptr<MethodRun> create_radiosity(const MethodInputs& in, const MethodSettings& s) {
  PatchStages st{in.precomputed, nullptr, nullptr};
  Figures seconds, pre_bytes;
  if (!st.data) {
    PrecomputeHooks hooks;
    hooks.after = [&](const char* stage, double t) { seconds.push_back({stage, t}); };
    st.data = std::make_shared<Precomputed>(precompute(in.scene, in.rays, s.pre, hooks));
    // The float matrices it held on the way (the compressed S is in the result).
    const double nn = double(st.data->patches.size()) * double(st.data->patches.size());
    pre_bytes = {{"form_factors_float", nn * 4}, {"transport_float_3ch", nn * 12}};
  }
  auto run = std::make_unique<PatchRun>(in, st, s, "radiosity");
  run->setup_seconds.insert(run->setup_seconds.begin(), seconds.begin(), seconds.end());
  run->precompute_bytes = pre_bytes;
  const CompressedTransport& c = st.data->transport;
  run->bytes.insert(run->bytes.begin(), {"transport_compressed", double(c.block_bytes() + c.outlier_bytes() + c.permutation_bytes() +
                                                                        c.row_scale_bytes())});
  // The compressed product on the CPU (the default) or in the GL pass (--matvec gl).
  run->indirect_ = s.matvec_gl ? run->fr_->compressed_gl() : run->fr_->compressed_cpu();
  run->indirect_name_ = s.matvec_gl ? "matvec_gl" : "matvec_cpu";
  return run;
}

// The uncompressed baselines: the same patches, form factors and direct light, the indirect light
// from the float S (dense) or from K Jacobi bounces with the float F (classic).
std::unique_ptr<MethodRun> create_dense(const MethodInputs& in, const MethodSettings& s) {
  Figures seconds;
  PatchStages st = patch_stages(in, s.pre, /*need_transport=*/true, seconds);
  auto run = std::make_unique<PatchRun>(in, st, s, "dense");
  run->setup_seconds.insert(run->setup_seconds.begin(), seconds.begin(), seconds.end());
  const double n = double(st.data->patches.size());
  run->bytes.insert(run->bytes.begin(), {"transport_float_3ch", n * n * 12});
  std::shared_ptr<const Transport> t = st.transport;
  run->indirect_ = [t](std::span<const glm::vec3> x) {
    std::vector<glm::vec3> y(x.size());
    multiply_dense(*t, x, y);
    return y;
  };
  return run;
}

std::unique_ptr<MethodRun> create_classic(const MethodInputs& in, const MethodSettings& s) {
  if (!s.bounces_given) throw Error("--method classic needs --bounces K");
  // Classic radiosity is K Jacobi bounces of the float F: it has no exact solve for inf to mean.
  if (s.pre.to.bounces == 0)
    throw Error("--method classic takes a finite --bounces K (K Jacobi bounces after the direct light); inf is the precomputed methods' exact solve");
  Figures seconds;
  PatchStages st = patch_stages(in, s.pre, /*need_transport=*/false, seconds);
  auto run = std::make_unique<PatchRun>(in, st, s, "classic");
  run->setup_seconds.insert(run->setup_seconds.begin(), seconds.begin(), seconds.end());
  const double n = double(st.data->patches.size());
  run->bytes.insert(run->bytes.begin(), {"form_factors_float", n * n * 4});
  const uint32_t k = s.pre.to.bounces;
  gl::Runtime* rt = s.matvec_gl ? &run->fr_->runtime() : nullptr;
  std::shared_ptr<const FormFactors> f = st.form_factors;
  std::shared_ptr<const Precomputed> d = st.data;
  run->indirect_ = [f, d, k, rt](std::span<const glm::vec3> x) {
    std::vector<glm::vec3> h = rt ? rt->classic_bounces(*f, x, k) : classic_bounces(*f, d->patches, x, k);
    for (size_t i = 0; i < h.size(); ++i) h[i] -= x[i];  // the indirect part
    return h;
  };
  return run;
}

// ---- the per-frame methods: nothing precomputed ----

class PathTraceRun : public MethodRun {
 public:
  PathTraceRun(const MethodInputs& in, const MethodSettings& s) : scene_(in.scene), rays_(in.rays) {
    o_.spp = s.spp;
    o_.seed = s.seed;
    o_.progress = s.progress;
    o_.sky = s.frame.sky;
    if (s.pt_bounces) o_.max_depth = s.pt_bounces + 1;  // the camera's hit and K bounces
    bounces_ = s.pt_bounces;
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    Frame f;
    auto t0 = Clock::now();
    f.image.width = width, f.image.height = height;
    f.image.rgb = path_trace(scene_, rays_, lights, camera, width, height, o_);
    const double t = since(t0);
    f.times = {{"path_trace", t}, {"frame", t}};
    return f;
  }
  std::string summary() const override {
    return "path tracer, " + std::to_string(o_.spp) + " spp" + (bounces_ ? ", at most " + std::to_string(bounces_) + " bounces" : std::string()) +
           ", on the CPU";
  }

 private:
  const Scene& scene_;
  const RayScene& rays_;
  PathTraceOptions o_;
  uint32_t bounces_ = 0;
};

// Instant radiosity: trace the light paths, then gather from every VPL per pixel (all on the CPU).
class VplRun : public MethodRun {
 public:
  VplRun(const MethodInputs& in, const MethodSettings& s) : scene_(in.scene), rays_(in.rays), o_(s.vpl) {}
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    Frame f;
    auto t0 = Clock::now();
    const Vpls v = trace_vpls(scene_, rays_, lights, o_);
    const double t_trace = since(t0);
    auto t1 = Clock::now();
    f.image.width = width, f.image.height = height;
    f.image.rgb = render_vpl(scene_, rays_, v, camera, width, height, o_);
    const double t_gather = since(t1);
    f.times = {{"trace_vpls", t_trace}, {"gather", t_gather}, {"frame", t_trace + t_gather}};
    direct_ = v.direct.size(), vpls_ = v.size(), clamp_ = v.clamp;
    bytes = {{"vpls", double(v.size() + v.direct.size()) * 36}};  // position, normal, flux
    return f;
  }
  std::string summary() const override {
    char b[160];
    std::snprintf(b, sizeof b, "instant radiosity: %zu direct lights, %zu VPLs (clamp %.3g), %u spp, on the CPU", direct_, vpls_, clamp_, o_.spp);
    return b;
  }

 private:
  const Scene& scene_;
  const RayScene& rays_;
  VplOptions o_;
  size_t direct_ = 0, vpls_ = 0;
  float clamp_ = 0.0f;
};

// Light propagation volumes: per frame, shadow maps and RSMs from the lights (the emitters as
// cosine lights among them), injection, propagation; the final image's lookup in the GL pass.
class LpvRun : public MethodRun {
 public:
  LpvRun(const MethodInputs& in, const MethodSettings& s) : scene_(in.scene), ctx_(*in.gl), s_(s) {
    emitters_ = with_emitter_lights(in.scene, {}, s.emitter_samples, s.seed);
    auto t0 = Clock::now();
    rt_ = std::make_unique<gl::Runtime>(ctx_, scene_);
    rt_->lpv_configure(s.lpv);
    setup_seconds.push_back({"lpv_setup", since(t0)});
    const glm::ivec3 d = rt_->lpv_dims();
    // Three grids (two for the steps, the accumulated one) of 3 x 4 floats per cell, and the
    // geometry volume's 4 floats per corner.
    bytes = {{"lpv", double(d.x) * d.y * d.z * 3 * 48 + double(d.x + 1) * (d.y + 1) * (d.z + 1) * 16}};
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    std::vector<Light> lit(lights.begin(), lights.end());
    lit.insert(lit.end(), emitters_.begin(), emitters_.end());
    if (lit.size() > size_t(gl::Runtime::kMaxLights))
      throw Error("--method lpv: " + std::to_string(lit.size()) + " lights with the emitter samples, at most " +
                  std::to_string(gl::Runtime::kMaxLights) + " (lower --emitter-samples)");
    lights_ = lit.size();
    Frame f;
    auto t0 = Clock::now();
    rt_->set_lights(lit);
    ctx_.api().Finish();
    const double t_shadows = since(t0);
    auto t1 = Clock::now();
    rt_->lpv_update();
    ctx_.api().Finish();
    const double t_lpv = since(t1);
    auto t2 = Clock::now();
    f.image = rt_->render(camera, width, height, {}, s_.frame.sky);
    const double t_image = since(t2);
    f.times = {{"shadow_maps", t_shadows}, {"lpv", t_lpv}, {"final_image", t_image}, {"frame", t_shadows + t_lpv + t_image}};
    return f;
  }
  std::string summary() const override {
    const glm::ivec3 d = rt_->lpv_dims();
    char b[200];
    std::snprintf(b, sizeof b, "LPV %dx%dx%d cells, %d iterations, %zu lights, on %s", d.x, d.y, d.z, s_.lpv.iterations, lights_,
                  ctx_.renderer().c_str());
    return b;
  }

 private:
  const Scene& scene_;
  gl::Context& ctx_;
  MethodSettings s_;
  std::vector<Light> emitters_;
  std::unique_ptr<gl::Runtime> rt_;
  size_t lights_ = 0;
};

// ---- precomputed radiance transfer (prt.cpp): distant light through SH transfer vectors ----

void check_prt_lights(std::span<const Light> lights) {
  for (const Light& l : lights)
    if (l.type != Light::Type::kDirectional)
      throw Error("--method prt carries distant light only (--sky, directional lights); light '" + l.name +
                  "' is not directional (use --method radiosity for point and spot lights)");
}

}  // namespace

void check_prt_scene(const Scene& scene) {
  size_t emissive = 0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t)
    emissive += glm::any(glm::greaterThan(scene.materials[scene.triangle_material[t]].emission, glm::vec3(0.0f)));
  if (emissive > 0)
    throw Error("--method prt carries distant light only (--sky, directional lights); the scene has " + std::to_string(emissive) +
                " emissive triangles (local lights: use --method radiosity, or a scene without emitters)");
}

namespace {

class PrtRun : public MethodRun {
 public:
  PrtRun(const MethodInputs& in, const MethodSettings& s) : scene_(in.scene), s_(s), image_(in.scene, in.rays) {
    // Distant light only (the paper's lighting model): the emitters inside the scene are local
    // light, which the SH of a distant environment cannot carry.
    check_prt_scene(in.scene);
    if (in.prt) {
      // Read from a .radz (`precompute --method prt`): its receivers and their transfer vectors.
      assert(in.precomputed && in.prt->size() == in.precomputed->receivers.size());
      receivers_ = in.precomputed->receivers;
      if (receivers_.pieces.begin.size() != in.scene.triangle_count() + 1)
        throw Error("the receivers' lookup was made for " + std::to_string(receivers_.pieces.begin.size() - 1) + " triangles, the scene has " +
                    std::to_string(in.scene.triangle_count()));
      transfer_ = *in.prt;
      bytes = {{"prt_transfer", double(transfer_.total.size() + transfer_.direct.size()) * 4}, {"receivers", double(receivers_.bytes())}};
      return;
    }
    // The receivers are the final gather's (make_receivers): the same lookup to the pixels as the
    // radiosity method, and their gather rows carry the interreflections. Their cell follows the
    // patches', so the patches are made first (no form factors: PRT needs none).
    auto t0 = Clock::now();
    const Patches patches = simplify(in.scene, s.pre.so);
    setup_seconds.push_back({"simplify", since(t0)});
    TransferOptions to = s.pre.tr;
    to.kind = TransferKind::kGather;
    const std::vector<glm::vec3> none(patches.size(), glm::vec3(0.0f));  // no emitters
    const std::vector<float> no_sky(patches.size(), 0.0f);              // the sky goes through SH
    auto t1 = Clock::now();
    receivers_ = make_receivers(in.scene, patches, in.rays, none, no_sky, to);
    setup_seconds.push_back({"receivers", since(t1)});
    auto t2 = Clock::now();
    PrtOptions po = s.prt;
    po.rays = to.rays;
    po.seed = s.pre.tr.seed;
    transfer_ = prt_transfer(receivers_, in.rays, po);
    setup_seconds.push_back({"prt_transfer", since(t2)});
    bytes = {{"prt_transfer", double(transfer_.total.size() + transfer_.direct.size()) * 4}, {"receivers", double(receivers_.bytes())}};
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    check_prt_lights(lights);
    Frame f;
    // The lighting's projection: the sky and every directional light (windowed), and in the hybrid
    // form the directional lights alone, whose direct part comes from the per-pixel shadow rays.
    auto t0 = Clock::now();
    const ShLight total = sh_light(transfer_.order, s_.frame.sky, lights);
    const ShLight direct = sh_light(transfer_.order, glm::vec3(0.0f), lights);
    const double t_project = since(t0);
    auto t1 = Clock::now();
    f.receiver = prt_irradiance(transfer_, total, s_.prt_direct_sh ? nullptr : &direct);
    const double t_dot = since(t1);
    auto t2 = Clock::now();
    ImageOptions io;
    io.supersample = s_.frame.supersample;
    io.sky = s_.frame.sky;
    io.adaptive = s_.frame.adaptive;
    f.image.width = width, f.image.height = height;
    f.image.rgb = image_.render(&receivers_, f.receiver, s_.prt_direct_sh ? std::span<const Light>() : lights, camera, width, height, io);
    const double t_image = since(t2);
    f.times = {{"sh_projection", t_project}, {"prt_dot", t_dot}, {"final_image_cpu", t_image}, {"frame", t_project + t_dot + t_image}};
    return f;
  }
  std::string summary() const override {
    return "PRT order " + std::to_string(transfer_.order) + " (" + std::to_string(transfer_.order * transfer_.order) + " coefficients), " +
           std::to_string(transfer_.bounces) + " bounces, " + (s_.prt_direct_sh ? "pure (direct light through SH)" : "hybrid (direct light per pixel)") +
           ", " + std::to_string(receivers_.size()) + " receivers, on the CPU";
  }

 private:
  const Scene& scene_;
  MethodSettings s_;
  Receivers receivers_;
  PrtTransfer transfer_;
  FinalImage image_;
};

// ---- voxel cone tracing (vct.cpp): per frame, the direct light injected and cone-traced ----

class VctRun : public MethodRun {
 public:
  VctRun(const MethodInputs& in, const MethodSettings& s) : scene_(in.scene), rays_(in.rays), s_(s) {
    // The emitters as cosine lights (as LPV takes them): their light on the voxels and, per pixel,
    // the direct light with shadow rays.
    emitters_ = emitter_lights(in.scene, s.emitter_samples, s.seed);
    auto t0 = Clock::now();
    VctOptions o = s.vct;
    o.seed = s.seed;
    volume_ = vct_voxelize(in.scene, o);
    setup_seconds.push_back({"voxelize", since(t0)});
    bytes = {{"vct_volume", double(volume_.bytes())}};
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    std::vector<Light> lit(lights.begin(), lights.end());
    lit.insert(lit.end(), emitters_.begin(), emitters_.end());
    lights_ = lit.size();
    Frame f;
    auto t0 = Clock::now();
    vct_inject(volume_, rays_, lit);
    const double t_inject = since(t0);
    auto t1 = Clock::now();
    f.image.width = width, f.image.height = height;
    f.image.rgb = vct_render(scene_, rays_, volume_, lit, camera, width, height, s_.frame.sky, s_.frame.supersample);
    const double t_image = since(t1);
    f.times = {{"vct_inject", t_inject}, {"vct_cones_image", t_image}, {"frame", t_inject + t_image}};
    return f;
  }
  std::string summary() const override {
    return "VCT " + std::to_string(volume_.size) + "^3 voxels (cell " + std::to_string(volume_.cell) + "), 6 cones, " + std::to_string(lights_) +
           " lights, on the CPU";
  }

 private:
  const Scene& scene_;
  const RayScene& rays_;
  MethodSettings s_;
  std::vector<Light> emitters_;
  VctVolume volume_;
  size_t lights_ = 0;
};

const std::vector<std::string> kPatchOptions = {"bake",  "frames",  "image",    "direct",      "bounces",
                                                "patches", "rays",  "transfer", "gather-rays", "gather-subdivision",
                                                "gather-bounces", "gather-cells"};

std::vector<std::string> joined(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

}  // namespace

const std::vector<Method>& methods() {
  static const std::vector<Method> table = {
      {"radiosity", "patches, form factors, the compressed multi-bounce S and the final gather's receivers (a .radz file)",
       joined({"gl", "matvec", "radz", "preset", "shift", "outliers", "order", "encoder"}, kPatchOptions), true, true, true, create_radiosity},
      {"dense", "patches, form factors, the float multi-bounce S (n^2 x 3 floats) and the receivers", joined({"gl"}, kPatchOptions), true,
       false, false, create_dense},
      {"classic", "patches, form factors (n^2 floats) and the receivers; K Jacobi bounces per frame", joined({"gl", "matvec"}, kPatchOptions),
       true, false, false, create_classic},
      {"pathtrace", "nothing (the reference: paths traced per frame)", {"spp", "pt-bounces"}, false, true, false,
       [](const MethodInputs& in, const MethodSettings& s) -> std::unique_ptr<MethodRun> { return std::make_unique<PathTraceRun>(in, s); }},
      {"lpv", "nothing but the geometry volume (light propagation volumes per frame)",
       {"lpv-grid", "lpv-iterations", "lpv-rsm", "lpv-occlusion", "emitter-samples", "gl"}, true, false, false,
       [](const MethodInputs& in, const MethodSettings& s) -> std::unique_ptr<MethodRun> {
         if (!in.gl) throw Error("--method lpv needs a GL context");
         return std::make_unique<LpvRun>(in, s);
       }},
      {"vpl", "nothing (instant radiosity: light paths traced per frame)", {"spp", "vpls", "vpl-clamp"}, false, false, false,
       [](const MethodInputs& in, const MethodSettings& s) -> std::unique_ptr<MethodRun> { return std::make_unique<VplRun>(in, s); }},
      {"prt", "the final gather's receivers and their SH transfer vectors, shadowed and interreflected (Sloan et al. 2002)",
       {"sh-order", "prt-direct", "prt-bounces", "frames", "patches", "gather-rays", "gather-subdivision", "gather-cells"}, false, true, false,
       [](const MethodInputs& in, const MethodSettings& s) -> std::unique_ptr<MethodRun> { return std::make_unique<PrtRun>(in, s); },
       check_prt_lights, /*radz_prt=*/true},
      // render SCENE FILE.radz: VCT takes nothing from the file (it voxelises the scene), as the path tracer.
      {"vct", "the voxelised scene: surface samples and each voxel's opacity (Crassin et al. 2011; light injected per frame)",
       {"vct-grid", "emitter-samples"}, false, true, false,
       [](const MethodInputs& in, const MethodSettings& s) -> std::unique_ptr<MethodRun> { return std::make_unique<VctRun>(in, s); }},
  };
  return table;
}

const Method& method_named(const std::string& name) {
  const std::vector<Method>& t = methods();
  for (const Method& m : t)
    if (m.name == name) return m;
  std::string names;
  for (size_t k = 0; k < t.size(); ++k) names += (k ? (k + 1 == t.size() ? " or " : ", ") : "") + t[k].name;
  throw Error("--method must be " + names + ", got '" + name + "'");
}

std::vector<Light> with_emitter_lights(const Scene& scene, std::span<const Light> lights, uint32_t count, uint64_t seed) {
  std::vector<Light> out(lights.begin(), lights.end());
  if (count > 0) {
    const std::vector<Light> samples = emitter_lights(scene, count, seed);
    out.insert(out.end(), samples.begin(), samples.end());
  }
  if (out.size() > size_t(gl::Runtime::kMaxLights))
    throw Error("--method lpv: " + std::to_string(out.size()) + " lights with the emitter samples, at most " +
                std::to_string(gl::Runtime::kMaxLights) + " (lower --emitter-samples)");
  return out;
}

}  // namespace radiosity
