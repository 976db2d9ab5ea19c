// patch.cpp - the patch methods' rows (methods/table.hpp): the paper's method (radiosity: the
// compressed multi-bounce S) and its two uncompressed baselines on the same patches (dense: the
// float S; classic: K Jacobi bounces of the float F per frame). FrameRenderer draws their frames.
#include <algorithm>
#include "methods/table.hpp"
#include "stages/receivers.hpp"
#include "stages/transport.hpp"

#include <chrono>

namespace radiosity {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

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
      : stages_(std::move(stages)), method_(std::move(method)), renderer_(in.gl ? in.gl->renderer() : "") {
    auto t0 = Clock::now();
    fr_ = std::make_unique<FrameRenderer>(in.scene, *stages_.data, in.gl, in.rays, s.frame);
    setup_seconds.push_back({"frame_setup", since(t0)});
    // The receivers part by part (Receivers::part_bytes): records, sample points, lookup, neighbours, rows.
    const Receivers::Bytes rb = stages_.data->receivers.part_bytes();
    bytes.insert(bytes.end(), {{"receivers_records", double(rb.records)}, {"receivers_samples", double(rb.samples)},
                               {"receivers_lookup", double(rb.lookup)}, {"receivers_neighbours", double(rb.neighbours)},
                               {"receivers_rows", double(rb.rows)}});
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    Frame f = fr_->render(lights, camera, width, height, indirect_);
    // What the image keeps for the next frame of this view (--frames), when anything: its surface
    // samples and the per-pixel gather's paths.
    const ViewCache& kept = fr_->view_cache();
    // (A pair, not a structured binding: clang 14, which builds the fuzz targets, cannot capture one in a lambda.)
    for (const std::pair<const char*, size_t>& part : {std::pair<const char*, size_t>{"view_surface", kept.surface_bytes()}, {"gather_paths", kept.bytes() - kept.surface_bytes()}}) {
      auto at = std::find_if(bytes.begin(), bytes.end(), [&](const auto& b) { return b.first == part.first; });
      if (at != bytes.end()) at->second = double(part.second);
      else if (part.second > 0) bytes.push_back({part.first, double(part.second)});
    }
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
    // Where the parts ran: the CPU only when the direct light, the final image and the indirect
    // part (--matvec gl puts S x or classic's bounces in the GL pass) all did.
    const bool cpu = fr_->image_on_cpu() && fr_->direct_on_cpu();
    const std::string where = !cpu ? renderer_ : indirect_gl_ ? "the CPU, the indirect light on " + renderer_ : "the CPU";
    return method_ + ", " + std::to_string(r.size()) + " " + transfer_kind_name(r.kind) + " receivers, on " + where;
  }

  PatchStages stages_;
  std::string method_, renderer_, indirect_name_ = "indirect";
  bool indirect_gl_ = false;
  std::unique_ptr<FrameRenderer> fr_;
  IndirectFn indirect_;
};

std::unique_ptr<MethodRun> create_radiosity(const MethodInputs& in, const MethodSettings& s, bool matvec_gl) {
  PatchStages st{in.precomputed, nullptr, nullptr};
  Figures seconds, pre_bytes;
  // One frame from a precompute of its own (MethodSettings::one_frame): its indirect light summed
  // as the series S h1 for that frame's h1, so S is neither formed nor compressed. F is kept for it.
  const bool series = !st.data && s.one_frame && !matvec_gl;
  if (!st.data) {
    PrecomputeHooks hooks;
    hooks.after = [&](const char* stage, double t) { seconds.push_back({stage, t}); };
    std::shared_ptr<FormFactors> f = series ? std::make_shared<FormFactors>() : nullptr;
    if (series) hooks.transport = hooks.compress = false, hooks.keep_form_factors = f.get();
    st.data = std::make_shared<Precomputed>(precompute(in.scene, in.rays, s.pre, hooks));
    st.form_factors = f;
    // The float matrices it held on the way (the compressed S is in the result). The series
    // keeps F for the frame: it is counted with the run's bytes below.
    const double nn = double(st.data->patches.size()) * double(st.data->patches.size());
    if (!series) pre_bytes = {{"form_factors_float", nn * 4}, {"transport_float_3ch", nn * 12}};
  }
  auto run = std::make_unique<PatchRun>(in, st, s, "radiosity");
  run->setup_seconds.insert(run->setup_seconds.begin(), seconds.begin(), seconds.end());
  run->precompute_bytes = pre_bytes;
  if (series) {
    const double n = double(st.data->patches.size());
    run->bytes.insert(run->bytes.begin(), {"form_factors_float", n * n * 4});
    std::shared_ptr<const FormFactors> f = st.form_factors;
    std::shared_ptr<const Precomputed> d = st.data;
    const TransportOptions to = s.pre.to;
    // Where the series would take more products than the sweep's cost (series_term_limit), S is
    // formed after all (dense, uncompressed: it serves this one frame), once, and the frame's
    // times name it (dense_cpu). The run owns the function, so `self` outlives it.
    auto dense = std::make_shared<std::shared_ptr<const Transport>>();
    PatchRun* self = run.get();
    run->indirect_ = [f, d, to, dense, self](std::span<const glm::vec3> x) {
      SeriesSum sum = one_frame_indirect(*f, d->patches, x, to, *dense);
      if (!sum.done) self->indirect_name_ = "dense_cpu";
      return std::move(sum.indirect);
    };
    run->indirect_name_ = "series_cpu";
    return run;
  }
  const CompressedTransport& c = st.data->transport;
  run->bytes.insert(run->bytes.begin(), {"transport_compressed", double(c.block_bytes() + c.outlier_bytes() + c.permutation_bytes() +
                                                                        c.row_scale_bytes())});
  // The compressed product on the CPU (the default) or in the GL pass (--matvec gl).
  run->indirect_ = matvec_gl ? run->fr_->compressed_gl() : run->fr_->compressed_cpu();
  run->indirect_name_ = matvec_gl ? "matvec_gl" : "matvec_cpu";
  run->indirect_gl_ = matvec_gl;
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

std::unique_ptr<MethodRun> create_classic(const MethodInputs& in, const MethodSettings& s, uint32_t k, bool matvec_gl) {
  Figures seconds;
  PatchStages st = patch_stages(in, s.pre, /*need_transport=*/false, seconds);
  auto run = std::make_unique<PatchRun>(in, st, s, "classic");
  run->setup_seconds.insert(run->setup_seconds.begin(), seconds.begin(), seconds.end());
  const double n = double(st.data->patches.size());
  run->bytes.insert(run->bytes.begin(), {"form_factors_float", n * n * 4});
  gl::Runtime* rt = matvec_gl ? &run->fr_->runtime() : nullptr;
  run->indirect_gl_ = matvec_gl;
  std::shared_ptr<const FormFactors> f = st.form_factors;
  std::shared_ptr<const Precomputed> d = st.data;
  run->indirect_ = [f, d, k, rt](std::span<const glm::vec3> x) {
    std::vector<glm::vec3> h = rt ? rt->classic_bounces(*f, x, k) : classic_bounces(*f, d->patches, x, k);
    for (size_t i = 0; i < h.size(); ++i) h[i] -= x[i];  // the indirect part
    return h;
  };
  return run;
}

// The command line's options that apply to every patch method (read by cli/options.cpp and
// main.cpp: the precompute's settings, --bake, --frames, where the frame's parts run).
const std::vector<std::string> kPatchOptions = {"gl",      "bake",  "frames",   "image",       "direct",
                                                "bounces", "patches", "rays",   "transfer",    "gather-rays",
                                                "gather-subdivision", "gather-bounces", "gather-cells"};

bool matvec_gl(const Parameters& p) { return p.choice("matvec", "cpu", {"cpu", "gl"}) == "gl"; }

}  // namespace

std::vector<Method> patch_methods() {
  Method radiosity;
  radiosity.name = "radiosity";
  radiosity.precomputes = "patches, form factors, the compressed multi-bounce S and the final gather's receivers (a .radz file); "
                          "a one-shot of one frame that keeps nothing sums S h1 as its series instead of forming S";
  radiosity.options = {{"matvec", "cpu|gl"}};
  radiosity.accepts = kPatchOptions;
  radiosity.accepts.push_back("radz");
  radiosity.accepts.insert(radiosity.accepts.end(), kCompressionOptions.begin(), kCompressionOptions.end());
  radiosity.help = {"(the paper's method: S x compressed, on the CPU or in the GL pass; the precompute options below)"};
  radiosity.gl = radiosity.render_command = radiosity.radz = true;
  radiosity.shares = Shares::kCompressed;
  radiosity.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    const bool gl = matvec_gl(p);
    return [s, gl](const MethodInputs& in) { return create_radiosity(in, s, gl); };
  };
  // Per patch count: the compressed S as reordered (the default) and not, and the paper's transfer
  // (the patches as receivers) of the same S.
  radiosity.sweep = [](const SweepContext& c) {
    const std::string n = "n=" + std::to_string(c.patches);
    return std::vector<SweepRun>{{"", "compressed (default)", n, "", {{"order", "similarity"}}},
                                 {"", "compressed (patch transfer)", n, "", {{"order", "similarity"}, {"transfer", "patches"}}},
                                 {"", "compressed (no reordering)", n, "", {{"order", "none"}}}};
  };
  // Fig. 7: the compressed method (default transfer) at the most patches.
  radiosity.fig7 = [](std::span<const Outcome> all, std::span<const Outcome>) {
    std::vector<size_t> best;
    for (size_t k = 0; k < all.size(); ++k)
      if (all[k].method == "radiosity" && all[k].series == "compressed (default)" && (best.empty() || all[k].patches > all[best[0]].patches))
        best = {k};
    return best;
  };

  Method dense;
  dense.name = "dense";
  dense.precomputes = "patches, form factors, the float multi-bounce S (n^2 x 3 floats) and the receivers";
  dense.accepts = kPatchOptions;
  dense.help = {"(the float S, uncompressed: the compression's baseline)"};
  dense.gl = true;
  dense.shares = Shares::kTransport;
  dense.configure = [](const Parameters&, const MethodSettings& s) -> CreateRun {
    return [s](const MethodInputs& in) { return create_dense(in, s); };
  };
  dense.sweep = [](const SweepContext& c) { return std::vector<SweepRun>{{"", "dense float S", "n=" + std::to_string(c.patches), "", {}}}; };

  Method classic;
  classic.name = "classic";
  classic.precomputes = "patches, form factors (n^2 floats) and the receivers; K Jacobi bounces per frame";
  classic.options = {{"bounces", "K"}, {"matvec", "cpu|gl"}};
  classic.accepts = kPatchOptions;
  std::erase(classic.accepts, "bounces");  // its own option (K), listed above
  classic.help = {"(K Jacobi bounces after the direct light, K required; --matvec gl runs them in the GL pass)"};
  classic.gl = true;
  classic.shares = Shares::kFormFactors;
  classic.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    if (!p.has("bounces")) throw Error("--method classic needs --bounces K");
    // Classic radiosity is K Jacobi bounces of the float F: it has no exact solve for inf to mean.
    if (p.text("bounces") == "inf")
      throw Error("--method classic takes a finite --bounces K (K Jacobi bounces after the direct light); inf is the precomputed methods' exact solve");
    const uint32_t k = uint32_t(p.integer("bounces", 0, 1, 1u << 16));
    const bool gl = matvec_gl(p);
    return [s, k, gl](const MethodInputs& in) { return create_classic(in, s, k, gl); };
  };
  // Per patch count: K = 1..8 bounces, error against time as K grows.
  classic.sweep = [](const SweepContext& c) {
    std::vector<SweepRun> runs;
    for (uint32_t k = 1; k <= 8; ++k)
      runs.push_back({"", "classic n=" + std::to_string(c.patches), "K=" + std::to_string(k), "", {{"bounces", std::to_string(k)}}});
    return runs;
  };
  return {radiosity, dense, classic};
}

}  // namespace radiosity
